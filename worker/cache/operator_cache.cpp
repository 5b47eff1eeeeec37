#include "worker/cache/operator_cache.h"

#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "worker/cache/operator_serialization.h"
#include "worker/geometry/geometry_error.h"
#include "worker/storage/atomic_file.h"

namespace meshattn::cache {
namespace fs = std::filesystem;

namespace {

void hashMesh(Sha256& h, const geometry::SurfaceMesh& mesh) {
  h.updateValue<int64_t>(mesh.V.rows());
  h.update(mesh.V.data(), sizeof(double) * static_cast<size_t>(mesh.V.size()));
  h.updateValue<int64_t>(mesh.F.rows());
  h.update(mesh.F.data(), sizeof(int32_t) * static_cast<size_t>(mesh.F.size()));
}

// The options `tier` itself depends on (the vertex and eigenpair tiers also depend on the
// intrinsic tier's).
void hashTierOptions(Sha256& h, const geometry::OperatorOptions& o, geometry::OperatorTier tier) {
  switch (tier) {
    case geometry::OperatorTier::kIntrinsic:
      h.updateValue(static_cast<int32_t>(o.mode));
      h.updateValue(o.mollification.factor);
      h.updateValue(static_cast<int32_t>(o.mass));
      return;
    case geometry::OperatorTier::kVertex:
      h.updateValue(static_cast<int32_t>(o.normals));
      h.updateValue(o.vertex_gradient.regularization);
      return;
    case geometry::OperatorTier::kEigenpairs:
      h.updateValue(o.eigen.k);
      h.updateValue(o.eigen.block_size);
      h.updateValue(o.eigen.tolerance);
      h.updateValue(o.eigen.max_basis);
      h.updateValue(o.eigen.dense_below);
      h.updateValue(o.eigen.seed);
      h.updateValue(o.eigen.semi_orthogonality);
      h.updateValue(static_cast<int32_t>(o.eigen.reorthogonalization));
      return;
  }
}

}  // namespace

Digest operatorKey(const geometry::SurfaceMesh& mesh, const geometry::OperatorOptions& o) {
  Sha256 h;
  h.update("meshattn-operators");
  h.updateValue(kOperatorFormatVersion);
  hashMesh(h, mesh);
  h.updateValue(static_cast<int32_t>(o.vertex_operators));
  for (geometry::OperatorTier tier :
       {geometry::OperatorTier::kIntrinsic, geometry::OperatorTier::kVertex, geometry::OperatorTier::kEigenpairs}) {
    hashTierOptions(h, o, tier);
  }
  return h.finish();
}

namespace {

// A tier's key from the mesh's content digest (hex): the mesh is hashed once for all its tiers.
Digest tierKeyOf(const std::string& mesh_hex, const geometry::OperatorOptions& o, geometry::OperatorTier tier) {
  Sha256 h;
  h.update("meshattn-operator-tier");
  h.updateValue(kOperatorFormatVersion);
  h.updateValue(static_cast<int32_t>(tier));
  h.update(mesh_hex);
  hashTierOptions(h, o, geometry::OperatorTier::kIntrinsic);
  if (tier != geometry::OperatorTier::kIntrinsic) hashTierOptions(h, o, tier);
  return h.finish();
}

}  // namespace

Digest operatorTierKey(const geometry::SurfaceMesh& mesh, const geometry::OperatorOptions& o,
                       geometry::OperatorTier tier) {
  return tierKeyOf(toHex(meshDigest(mesh)), o, tier);
}

Digest meshDigest(const geometry::SurfaceMesh& mesh) {
  Sha256 h;
  // Counts first, then bytes: every stored mesh's id is this digest, so the order is fixed.
  h.updateValue<int64_t>(mesh.V.rows()).updateValue<int64_t>(mesh.F.rows());
  h.update(mesh.V.data(), sizeof(double) * static_cast<size_t>(mesh.V.size()));
  h.update(mesh.F.data(), sizeof(int32_t) * static_cast<size_t>(mesh.F.size()));
  return h.finish();
}

OperatorCache::OperatorCache(OperatorCacheOptions options) : options_(std::move(options)) {
  if (!options_.directory.empty()) {
    std::error_code ec;
    fs::create_directories(options_.directory, ec);
    storage::sweepAtomicTemporaries(options_.directory);  // writes a killed process never finished
    indexDisk();
  }
}

void OperatorCache::indexDisk() {
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(options_.directory, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (!it->is_regular_file(ec) || it->path().extension() != ".ops") continue;
    DiskEntry e;
    e.mesh = it->path().parent_path().filename().string();
    if (e.mesh.size() != 64) {  // an older layout (folders by key prefix): never looked up again
      fs::remove(it->path(), ec);
      continue;
    }
    {
      // An entry of another format version is never looked up again (the keys changed with it).
      char prefix[kOperatorEntryPrefixBytes] = {};
      std::ifstream in(it->path(), std::ios::binary);
      in.read(prefix, sizeof prefix);
      if (operatorEntryVersion(std::string_view(prefix, static_cast<size_t>(in.gcount()))) != kOperatorFormatVersion) {
        in.close();
        fs::remove(it->path(), ec);
        if (options_.shared_index) (void)options_.shared_index->removed(it->path().stem().string());
        continue;
      }
    }
    e.bytes = static_cast<int64_t>(it->file_size(ec));
    e.last_use = it->last_write_time(ec);
    disk_[it->path().stem().string()] = e;
    stats_.disk_bytes += e.bytes;
  }
  if (options_.shared_index) {
    // Entries written before the index knew of them join it; known ones keep their last use.
    for (const auto& [hex, e] : disk_) (void)options_.shared_index->found(hex, e.mesh, e.bytes);
    evictShared("");
    return;
  }
  std::lock_guard<std::mutex> lock(mutex_);
  evictDiskLocked("");
}

void OperatorCache::touchDiskLocked(const std::string& hex) {
  auto it = disk_.find(hex);
  if (it == disk_.end()) return;
  it->second.last_use = fs::file_time_type::clock::now();
  std::error_code ec;
  fs::last_write_time(entryPath(it->second.mesh, hex), it->second.last_use, ec);
}

void OperatorCache::eraseDiskLocked(const std::string& hex) {
  if (options_.shared_index) (void)options_.shared_index->removed(hex);
  auto it = disk_.find(hex);
  if (it == disk_.end()) return;
  std::error_code ec;
  const fs::path path = entryPath(it->second.mesh, hex);
  fs::remove(path, ec);
  fs::remove(path.parent_path(), ec);  // only when it was the mesh's last entry
  stats_.disk_bytes -= it->second.bytes;
  disk_.erase(it);
}

void OperatorCache::evictShared(const std::string& keep) {
  if (!options_.shared_index || options_.disk_budget_bytes <= 0) return;
  absl::StatusOr<std::vector<std::pair<std::string, std::string>>> victims =
      options_.shared_index->evict(options_.disk_budget_bytes, keep);
  if (!victims.ok()) return;  // the index is away: nothing is evicted until it is back
  std::lock_guard<std::mutex> lock(mutex_);
  for (const auto& [hex, mesh] : *victims) {
    std::error_code ec;
    const fs::path path = entryPath(mesh, hex);
    fs::remove(path, ec);
    fs::remove(path.parent_path(), ec);  // only when it was the mesh's last entry
    if (auto it = disk_.find(hex); it != disk_.end()) {
      stats_.disk_bytes -= it->second.bytes;
      disk_.erase(it);
    }
    ++stats_.disk_evictions;
  }
}

void OperatorCache::evictDiskLocked(const std::string& keep) {
  if (options_.disk_budget_bytes <= 0 || options_.shared_index) return;
  while (stats_.disk_bytes > options_.disk_budget_bytes && disk_.size() > (keep.empty() ? 0u : 1u)) {
    auto victim = disk_.end();
    for (auto it = disk_.begin(); it != disk_.end(); ++it) {
      if (it->first != keep && (victim == disk_.end() || it->second.last_use < victim->second.last_use)) victim = it;
    }
    if (victim == disk_.end()) return;
    ++stats_.disk_evictions;
    eraseDiskLocked(victim->first);
  }
}

void OperatorCache::forgetMesh(const std::string& mesh_hex) {
  std::lock_guard<std::mutex> lock(mutex_);
  for (auto it = entries_.begin(); it != entries_.end();) {
    if (it->second.mesh != mesh_hex) {
      ++it;
      continue;
    }
    stats_.memory_bytes -= it->second.bytes;
    lru_.erase(it->second.position);
    it = entries_.erase(it);
  }
  std::vector<std::string> keys;
  for (const auto& [hex, e] : disk_) {
    if (e.mesh == mesh_hex) keys.push_back(hex);
  }
  for (const std::string& hex : keys) eraseDiskLocked(hex);
}

std::string OperatorCache::entryPath(const std::string& mesh, const std::string& hex) const {
  return (fs::path(options_.directory) / mesh / (hex + ".ops")).string();
}

std::string OperatorCache::pathFor(const geometry::SurfaceMesh& mesh, const geometry::OperatorOptions& options,
                                   geometry::OperatorTier tier) const {
  return entryPath(toHex(meshDigest(mesh)), toHex(operatorTierKey(mesh, options, tier)));
}

OperatorSetPtr OperatorCache::memoryLookupLocked(const std::string& hex) {
  auto it = entries_.find(hex);
  if (it == entries_.end()) return nullptr;
  lru_.splice(lru_.begin(), lru_, it->second.position);
  return it->second.ops;
}

OperatorSetPtr OperatorCache::memoryTier(const std::string& tier_hex) {
  std::lock_guard<std::mutex> lock(mutex_);
  for (auto& [hex, entry] : entries_) {
    for (const std::string& t : entry.tiers) {
      if (t != tier_hex) continue;
      lru_.splice(lru_.begin(), lru_, entry.position);
      return entry.ops;
    }
  }
  return nullptr;
}

void OperatorCache::insertLocked(const std::string& hex, const std::string& mesh, std::vector<std::string> tiers,
                                 OperatorSetPtr ops) {
  const int64_t bytes = ops->bytes();
  if (bytes > options_.memory_budget_bytes || entries_.count(hex)) return;
  lru_.push_front(hex);
  entries_[hex] = Entry{std::move(ops), mesh, std::move(tiers), bytes, lru_.begin()};
  stats_.memory_bytes += bytes;
  while (stats_.memory_bytes > options_.memory_budget_bytes && !lru_.empty()) {
    auto victim = entries_.find(lru_.back());
    stats_.memory_bytes -= victim->second.bytes;
    entries_.erase(victim);
    lru_.pop_back();
    ++stats_.evictions;
  }
}

absl::StatusOr<geometry::OperatorSet> OperatorCache::readDisk(const Digest& key, const std::string& mesh) {
  if (options_.directory.empty()) return absl::NotFoundError("no disk store");
  const std::string hex = toHex(key);
  const std::string path = entryPath(mesh, hex);
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("no cache entry at ", path));
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  stats_.disk_bytes_read += static_cast<int64_t>(bytes.size());
  absl::StatusOr<geometry::OperatorSet> ops = decodeOperatorSet(bytes, key);
  if (!ops.ok()) {
    ++stats_.corrupt_entries;
    std::error_code ec;
    fs::remove(path, ec);  // never served; recomputed by the caller
    std::lock_guard<std::mutex> lock(mutex_);
    eraseDiskLocked(hex);
    return ops.status();
  }
  {
    std::lock_guard<std::mutex> lock(mutex_);
    touchDiskLocked(hex);
  }
  if (options_.shared_index) (void)options_.shared_index->used(hex);
  return ops;
}

void OperatorCache::writeDisk(const Digest& key, const std::string& mesh, const geometry::OperatorSet& ops) {
  if (options_.directory.empty()) return;
  const std::string hex = toHex(key);
  const fs::path path = entryPath(mesh, hex);
  std::error_code ec;
  fs::create_directories(path.parent_path(), ec);
  const std::string bytes = encodeOperatorSet(ops, key);
  if (!storage::writeFileAtomically(path.string(), bytes).ok()) {
    return;  // a cache that cannot write still serves from memory
  }
  stats_.disk_bytes_written += static_cast<int64_t>(bytes.size());
  {
    std::lock_guard<std::mutex> lock(mutex_);
    DiskEntry& e = disk_[hex];
    e.mesh = mesh;
    stats_.disk_bytes += static_cast<int64_t>(bytes.size()) - e.bytes;
    e.bytes = static_cast<int64_t>(bytes.size());
    e.last_use = fs::file_time_type::clock::now();
    evictDiskLocked(hex);
  }
  if (options_.shared_index) {
    (void)options_.shared_index->stored(hex, mesh, static_cast<int64_t>(bytes.size()));
    evictShared(hex);
  }
}

absl::StatusOr<OperatorSetPtr> OperatorCache::assemble(const geometry::SurfaceMesh& mesh,
                                                       const geometry::OperatorOptions& options,
                                                       const std::string& mesh_hex, const geometry::Progress& progress,
                                                       bool compute, std::vector<std::string>* tiers,
                                                       std::vector<geometry::OperatorTier>* computed) {
  const auto cancelled = [&progress] { return progress.is_cancelled && progress.is_cancelled(); };
  geometry::OperatorSet set;
  std::vector<geometry::OperatorTier> made;
  bool read_disk = false;
  try {
    // Each tier's key, and the set in memory that holds it (if one does).
    struct Wanted {
      geometry::OperatorTier tier;
      Digest key;
      std::string hex;
      OperatorSetPtr held;
    };
    std::vector<Wanted> wanted;
    for (geometry::OperatorTier tier : geometry::operatorTiers(options)) {
      Wanted& w = wanted.emplace_back(Wanted{tier, tierKeyOf(mesh_hex, options, tier), "", nullptr});
      w.hex = toHex(w.key);
      w.held = memoryTier(w.hex);
    }
    // Processes that want the same set wait for one another's whole assembly (then find every
    // tier on disk), so one of them computes it; the tiers' own locks below keep sets that share
    // a tier (another k, with or without the vertex tier) from computing it twice.
    std::shared_ptr<void> set_lock;
    if (compute && options_.cross_process_lock && !options_.directory.empty()) {
      bool missing = false;
      for (const Wanted& w : wanted) {
        std::error_code ec;
        if (!w.held && !fs::exists(entryPath(mesh_hex, w.hex), ec)) missing = true;
      }
      if (missing) {
        set_lock = options_.cross_process_lock(toHex(operatorKey(mesh, options)), cancelled);
        if (!set_lock && cancelled()) return absl::CancelledError("cancelled");
      }
    }
    for (const Wanted& w : wanted) {
      const geometry::OperatorTier tier = w.tier;
      const Digest& key = w.key;
      const std::string& hex = w.hex;
      tiers->push_back(hex);
      if (w.held) {
        geometry::moveOperatorTier(tier, geometry::operatorTierOf(tier, *w.held), set);
        continue;
      }
      absl::StatusOr<geometry::OperatorSet> part = readDisk(key, mesh_hex);
      std::shared_ptr<void> held;  // the cross-process lock of the tier, while it is computed
      if (!part.ok() && compute && options_.cross_process_lock) {
        held = options_.cross_process_lock(hex, cancelled);
        if (!held && cancelled()) return absl::CancelledError("cancelled");
        if (held && (part = readDisk(key, mesh_hex)).ok()) ++stats_.remote_hits;
      }
      if (part.ok()) {
        read_disk = true;
        geometry::moveOperatorTier(tier, *std::move(part), set);
        continue;
      }
      if (!compute) return part.status();
      geometry::OperatorSet fresh = geometry::computeOperatorTier(tier, mesh, options, &set, progress);
      writeDisk(key, mesh_hex, fresh);
      ++stats_.tiers_computed;
      made.push_back(tier);
      geometry::moveOperatorTier(tier, std::move(fresh), set);
    }
    if (!made.empty()) {
      progress.check("done", 1.0);
      ++stats_.misses;
      stats_.tiers_reused += static_cast<int64_t>(wanted.size() - made.size());
    } else if (read_disk) {
      ++stats_.disk_hits;
    } else {
      ++stats_.memory_hits;  // every tier held by other sets in memory
    }
  } catch (const std::exception& e) {
    return geometry::toStatus(e);
  }
  if (computed) *computed = std::move(made);
  return std::make_shared<const geometry::OperatorSet>(std::move(set));
}

absl::StatusOr<OperatorSetPtr> OperatorCache::lookup(const geometry::SurfaceMesh& mesh,
                                                     const geometry::OperatorOptions& options) {
  const std::string hex = toHex(operatorKey(mesh, options)), mesh_hex = toHex(meshDigest(mesh));
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (OperatorSetPtr ops = memoryLookupLocked(hex)) {
      ++stats_.memory_hits;
      return ops;
    }
  }
  std::vector<std::string> tiers;
  absl::StatusOr<OperatorSetPtr> found = assemble(mesh, options, mesh_hex, {}, /*compute=*/false, &tiers, nullptr);
  if (found.ok()) {
    std::lock_guard<std::mutex> lock(mutex_);
    insertLocked(hex, mesh_hex, std::move(tiers), *found);
  }
  return found;
}

absl::StatusOr<OperatorSetPtr> OperatorCache::get(const geometry::SurfaceMesh& mesh,
                                                  const geometry::OperatorOptions& options,
                                                  const geometry::Progress& progress,
                                                  std::vector<geometry::OperatorTier>* computed) {
  if (computed) computed->clear();
  const std::string hex = toHex(operatorKey(mesh, options)), mesh_hex = toHex(meshDigest(mesh));
  for (;;) {
    std::shared_ptr<Flight> flight;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      if (OperatorSetPtr ops = memoryLookupLocked(hex)) {
        ++stats_.memory_hits;
        return ops;
      }
      auto it = flights_.find(hex);
      if (it == flights_.end()) {
        flight = std::make_shared<Flight>();
        flights_.emplace(hex, flight);  // this request leads the computation
      } else {
        flight = it->second;
        ++stats_.shared_waits;
        absl::StatusOr<OperatorSetPtr> shared = waitFor(flight, lock, progress);
        // A leader that was cancelled says nothing about this request: try again.
        if (flight->done && !shared.ok() && shared.status().code() == absl::StatusCode::kCancelled) continue;
        return shared;
      }
    }
    // Leader: the tiers from memory, disk or computed, recording each report for the waiters
    // before passing it on.
    geometry::Progress leader = progress;
    leader.report = [this, &progress, flight](std::string_view stage, double fraction) {
      {
        std::lock_guard<std::mutex> lock(mutex_);
        flight->stage = std::string(stage);
        flight->fraction = fraction;
        ++flight->reports;
      }
      flight_done_.notify_all();
      if (progress.report) progress.report(stage, fraction);
    };
    std::vector<std::string> tiers;
    absl::StatusOr<OperatorSetPtr> result =
        assemble(mesh, options, mesh_hex, leader, /*compute=*/true, &tiers, computed);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (result.ok()) insertLocked(hex, mesh_hex, std::move(tiers), *result);
      flight->result = result;
      flight->done = true;
      flights_.erase(hex);
    }
    flight_done_.notify_all();
    return result;
  }
}

absl::StatusOr<OperatorSetPtr> OperatorCache::waitFor(const std::shared_ptr<Flight>& flight,
                                                      std::unique_lock<std::mutex>& lock,
                                                      const geometry::Progress& progress) {
  // Woken by each leader report and at the end; the poll bounds how late a cancellation is seen.
  constexpr auto kCancellationPoll = std::chrono::milliseconds(20);
  int64_t relayed = 0;
  while (!flight->done) {
    if (flight->reports != relayed && progress.report) {
      relayed = flight->reports;
      const std::string stage = flight->stage;
      const double fraction = flight->fraction;
      lock.unlock();  // the callback may write to a client stream
      progress.report(stage, fraction);
      lock.lock();
    }
    if (progress.is_cancelled) {
      lock.unlock();
      const bool cancelled = progress.is_cancelled();
      lock.lock();
      if (cancelled)
        return absl::CancelledError("cancelled while waiting for another request computing the same operators");
    }
    if (flight->done) break;
    flight_done_.wait_for(lock, kCancellationPoll);
  }
  return flight->result;
}

void OperatorCache::clearMemory() {
  std::lock_guard<std::mutex> lock(mutex_);
  entries_.clear();
  lru_.clear();
  stats_.memory_bytes = 0;
}

}  // namespace meshattn::cache
