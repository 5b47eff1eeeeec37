#include "worker/cache/operator_cache.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <future>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "worker/cache/operator_serialization.h"
#include "worker/geometry/icosphere.h"

namespace meshattn::cache {
namespace {

namespace fs = std::filesystem;

class OperatorCacheTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = (fs::temp_directory_path() / ("meshattn_cache_test_" + std::to_string(::getpid()) + "_" +
                                         ::testing::UnitTest::GetInstance()->current_test_info()->name()))
               .string();
    fs::remove_all(dir_);
    mesh_ = geometry::icosphere(3);
    options_.eigen.k = 16;
    intrinsic_.vertex_operators = false;
    intrinsic_.eigen.k = 0;
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string dir_;
  geometry::SurfaceMesh mesh_;
  geometry::OperatorOptions options_;    // every tier
  geometry::OperatorOptions intrinsic_;  // the intrinsic tier only: one file per mesh
};

using geometry::OperatorTier;

// Bytes of the tiers of (mesh, options) on disk.
int64_t diskBytes(const OperatorCache& cache, const geometry::SurfaceMesh& mesh,
                  const geometry::OperatorOptions& options) {
  int64_t bytes = 0;
  for (OperatorTier tier : geometry::operatorTiers(options)) {
    bytes += static_cast<int64_t>(fs::file_size(cache.pathFor(mesh, options, tier)));
  }
  return bytes;
}

void expectIdentical(const geometry::OperatorSet& a, const geometry::OperatorSet& b) {
  EXPECT_EQ(a.num_vertices, b.num_vertices);
  EXPECT_EQ(a.faces, b.faces);
  EXPECT_EQ(a.edge_lengths, b.edge_lengths);
  EXPECT_EQ((a.L - b.L).norm(), 0.0);
  EXPECT_EQ((a.G - b.G).norm(), 0.0);
  EXPECT_EQ(a.M, b.M);
  EXPECT_EQ(a.frames.basis_x, b.frames.basis_x);
  EXPECT_EQ((a.vertex_gradient.grad_y - b.vertex_gradient.grad_y).norm(), 0.0);
  EXPECT_EQ(a.eigenbasis.values, b.eigenbasis.values);
  EXPECT_EQ(a.eigenbasis.vectors, b.eigenbasis.vectors);
}

TEST_F(OperatorCacheTest, HitReturnsIdenticalOperatorsFromMemoryAndDisk) {
  OperatorCache cache({dir_, int64_t{1} << 30});
  absl::StatusOr<OperatorSetPtr> first = cache.get(mesh_, options_);
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_EQ(cache.stats().misses, 1);
  absl::StatusOr<OperatorSetPtr> again = cache.get(mesh_, options_);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->get(), first->get());  // the same object from memory
  EXPECT_EQ(cache.stats().memory_hits, 1);

  // A new cache over the same directory (a restart) reads it back from disk.
  OperatorCache restarted({dir_, int64_t{1} << 30});
  absl::StatusOr<OperatorSetPtr> disk = restarted.get(mesh_, options_);
  ASSERT_TRUE(disk.ok());
  EXPECT_EQ(restarted.stats().disk_hits, 1);
  EXPECT_EQ(restarted.stats().misses, 0);
  expectIdentical(**first, **disk);
}

// A PoissonNet request computes the intrinsic tier; a DiffusionNet request on the same mesh adds
// the vertex and eigenpair tiers to it; another k adds its eigenpairs only. The assembled sets are
// the sets computed at once, and a restart finds every tier on disk, for any combination of them.
TEST_F(OperatorCacheTest, TiersAreComputedOnceAndShared) {
  OperatorCache cache({dir_, int64_t{1} << 30});
  std::vector<OperatorTier> computed;
  absl::StatusOr<OperatorSetPtr> poisson = cache.get(mesh_, intrinsic_, {}, &computed);
  ASSERT_TRUE(poisson.ok()) << poisson.status();
  EXPECT_EQ(computed, std::vector<OperatorTier>{OperatorTier::kIntrinsic});
  EXPECT_EQ((*poisson)->eigenbasis.vectors.size(), 0);
  EXPECT_EQ((*poisson)->vertex_gradient.grad_x.size(), 0);

  absl::StatusOr<OperatorSetPtr> diffusion = cache.get(mesh_, options_, {}, &computed);
  ASSERT_TRUE(diffusion.ok());
  EXPECT_EQ(computed, (std::vector<OperatorTier>{OperatorTier::kVertex, OperatorTier::kEigenpairs}));
  expectIdentical(**diffusion, geometry::computeOperators(mesh_, options_));
  EXPECT_GT((*diffusion)->timings.eigenpairs, 0.0);
  EXPECT_EQ((*diffusion)->timings.laplacian, (*poisson)->timings.laplacian);  // the intrinsic tier's

  geometry::OperatorOptions more = options_;
  more.eigen.k = 24;
  absl::StatusOr<OperatorSetPtr> wider = cache.get(mesh_, more, {}, &computed);
  ASSERT_TRUE(wider.ok());
  EXPECT_EQ(computed, std::vector<OperatorTier>{OperatorTier::kEigenpairs});
  EXPECT_EQ((*wider)->eigenbasis.vectors.cols(), 24);
  expectIdentical(**wider, geometry::computeOperators(mesh_, more));
  EXPECT_EQ(cache.stats().misses, 3);
  EXPECT_EQ(cache.stats().tiers_computed, 4);
  EXPECT_EQ(cache.stats().tiers_reused, 3);

  // A set of tiers all held in memory by other sets is a hit, computing nothing.
  geometry::OperatorOptions hks = more;
  hks.vertex_operators = false;
  absl::StatusOr<OperatorSetPtr> from_memory = cache.get(mesh_, hks, {}, &computed);
  ASSERT_TRUE(from_memory.ok());
  EXPECT_TRUE(computed.empty());
  EXPECT_EQ((*from_memory)->eigenbasis.vectors, (*wider)->eigenbasis.vectors);
  EXPECT_EQ(cache.stats().misses, 3);

  OperatorCache restarted({dir_, int64_t{1} << 30});
  for (const geometry::OperatorOptions& o : {intrinsic_, options_, more, hks}) {
    absl::StatusOr<OperatorSetPtr> disk = restarted.lookup(mesh_, o);
    ASSERT_TRUE(disk.ok()) << disk.status();
  }
  EXPECT_EQ(restarted.stats().misses, 0);
  geometry::OperatorOptions absent = options_;
  absent.eigen.k = 20;  // its eigenpairs were never computed
  EXPECT_EQ(restarted.lookup(mesh_, absent).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(OperatorCacheTest, TierKeysDependOnlyOnTheirOptions) {
  geometry::OperatorOptions other = options_;
  other.eigen.k = 17;
  EXPECT_EQ(operatorTierKey(mesh_, options_, OperatorTier::kIntrinsic),
            operatorTierKey(mesh_, other, OperatorTier::kIntrinsic));
  EXPECT_EQ(operatorTierKey(mesh_, options_, OperatorTier::kVertex),
            operatorTierKey(mesh_, other, OperatorTier::kVertex));
  EXPECT_NE(operatorTierKey(mesh_, options_, OperatorTier::kEigenpairs),
            operatorTierKey(mesh_, other, OperatorTier::kEigenpairs));
  other = options_;
  other.vertex_gradient.regularization *= 2;
  EXPECT_EQ(operatorTierKey(mesh_, options_, OperatorTier::kEigenpairs),
            operatorTierKey(mesh_, other, OperatorTier::kEigenpairs));
  EXPECT_NE(operatorTierKey(mesh_, options_, OperatorTier::kVertex),
            operatorTierKey(mesh_, other, OperatorTier::kVertex));
  other = options_;
  other.mode = geometry::OperatorMode::kRobust;
  for (OperatorTier tier : {OperatorTier::kIntrinsic, OperatorTier::kVertex, OperatorTier::kEigenpairs}) {
    EXPECT_NE(operatorTierKey(mesh_, options_, tier), operatorTierKey(mesh_, other, tier));
  }
  EXPECT_NE(operatorTierKey(mesh_, options_, OperatorTier::kIntrinsic),
            operatorTierKey(mesh_, options_, OperatorTier::kVertex));
}

TEST_F(OperatorCacheTest, KeyDependsOnContentAndOptions) {
  const Digest a = operatorKey(mesh_, options_);
  geometry::OperatorOptions other = options_;
  other.eigen.k = 17;
  EXPECT_NE(a, operatorKey(mesh_, other));
  geometry::SurfaceMesh moved = mesh_;
  moved.V(0, 0) += 1e-12;
  EXPECT_NE(a, operatorKey(moved, options_));
  EXPECT_EQ(a, operatorKey(geometry::icosphere(3), options_));
}

TEST_F(OperatorCacheTest, CorruptAndTruncatedEntriesAreRecomputed) {
  {
    OperatorCache cache({dir_, int64_t{1} << 30});
    ASSERT_TRUE(cache.get(mesh_, options_).ok());
  }
  // The eigenpair tier's file: the other tiers stay good and are reused.
  const std::string path = OperatorCache({dir_, 0}).pathFor(mesh_, options_, OperatorTier::kEigenpairs);
  ASSERT_TRUE(fs::exists(path));
  const auto size = fs::file_size(path);
  {  // flip one payload byte
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(size / 2));
    char c;
    f.read(&c, 1);
    f.seekp(static_cast<std::streamoff>(size / 2));
    c = static_cast<char>(c ^ 0x5a);
    f.write(&c, 1);
  }
  OperatorCache corrupt({dir_, int64_t{1} << 30});
  absl::StatusOr<OperatorSetPtr> recomputed = corrupt.get(mesh_, options_);
  ASSERT_TRUE(recomputed.ok());
  EXPECT_EQ(corrupt.stats().corrupt_entries, 1);
  EXPECT_EQ(corrupt.stats().misses, 1);
  EXPECT_EQ(corrupt.stats().tiers_computed, 1);
  EXPECT_EQ(corrupt.stats().tiers_reused, 2);
  ASSERT_TRUE(fs::exists(path));  // rewritten
  fs::resize_file(path, size - 100);
  OperatorCache truncated({dir_, int64_t{1} << 30});
  ASSERT_TRUE(truncated.get(mesh_, options_).ok());
  EXPECT_EQ(truncated.stats().corrupt_entries, 1);
  EXPECT_EQ(truncated.stats().misses, 1);
  // And the rewritten entry is good again.
  OperatorCache good({dir_, int64_t{1} << 30});
  ASSERT_TRUE(good.get(mesh_, options_).ok());
  EXPECT_EQ(good.stats().disk_hits, 1);
}

TEST_F(OperatorCacheTest, DecoderRejectsEveryKindOfDamage) {
  const geometry::OperatorSet ops = geometry::computeOperators(mesh_, options_);
  const Digest key = operatorKey(mesh_, options_);
  const std::string bytes = encodeOperatorSet(ops, key);
  ASSERT_TRUE(decodeOperatorSet(bytes, key).ok());
  EXPECT_EQ(decodeOperatorSet(bytes.substr(0, 50), key).status().code(), absl::StatusCode::kDataLoss);
  EXPECT_EQ(decodeOperatorSet(bytes.substr(0, bytes.size() - 1), key).status().code(), absl::StatusCode::kDataLoss);
  Digest other = key;
  other[0] ^= 1;
  EXPECT_EQ(decodeOperatorSet(bytes, other).status().message(), "operator cache entry belongs to another key");
  std::string bad_magic = bytes;
  bad_magic[0] = 'X';
  EXPECT_EQ(decodeOperatorSet(bad_magic, key).status().message(), "operator cache entry has a bad magic number");
  std::string bad_version = bytes;
  bad_version[8] = 99;
  EXPECT_EQ(decodeOperatorSet(bad_version, key).status().code(), absl::StatusCode::kDataLoss);
}

// Entries of another format version (a store written before an upgrade) can never be looked up
// again: opening the cache removes them and keeps the current ones.
TEST_F(OperatorCacheTest, EntriesOfAnotherFormatVersionAreRemovedWhenTheCacheOpens) {
  {
    OperatorCache cache({dir_, int64_t{1} << 30});
    ASSERT_TRUE(cache.get(mesh_, intrinsic_).ok());
  }
  const std::string current = OperatorCache({dir_, 0}).pathFor(mesh_, intrinsic_, OperatorTier::kIntrinsic);
  const std::string old = (fs::path(current).parent_path() / (std::string(64, 'a') + ".ops")).string();
  std::string bytes = encodeOperatorSet(geometry::computeOperators(mesh_, intrinsic_), Digest{});
  ASSERT_EQ(operatorEntryVersion(bytes), kOperatorFormatVersion);
  bytes[8] = static_cast<char>(kOperatorFormatVersion - 1);
  EXPECT_EQ(operatorEntryVersion(bytes), kOperatorFormatVersion - 1);
  EXPECT_EQ(operatorEntryVersion(bytes.substr(0, 11)), std::nullopt);
  EXPECT_EQ(operatorEntryVersion("not an operator entry"), std::nullopt);
  std::ofstream(old, std::ios::binary) << bytes;
  OperatorCache reopened({dir_, int64_t{1} << 30});
  EXPECT_FALSE(fs::exists(old));
  EXPECT_TRUE(fs::exists(current));
  EXPECT_EQ(reopened.stats().disk_bytes.load(), static_cast<int64_t>(fs::file_size(current)));
}

TEST_F(OperatorCacheTest, SingleFlightComputesOnceUnderConcurrency) {
  OperatorCache cache({dir_, int64_t{1} << 30});
  geometry::SurfaceMesh big = geometry::icosphere(4);
  std::vector<std::thread> threads;
  std::vector<OperatorSetPtr> results(8);
  for (int t = 0; t < 8; ++t) {
    threads.emplace_back([&, t] {
      absl::StatusOr<OperatorSetPtr> r = cache.get(big, options_);
      if (r.ok()) results[t] = *r;
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(cache.stats().misses, 1);
  for (const auto& r : results) {
    ASSERT_NE(r, nullptr);
    EXPECT_EQ(r.get(), results[0].get());
  }
  EXPECT_EQ(cache.stats().memory_hits + cache.stats().shared_waits, 7);
}

// A request that leads the computation of a mesh's operators and is held inside its first progress
// report ("laplacian") until finish(), so that any other request for that mesh is certain to wait for it.
class HeldLeader {
 public:
  HeldLeader(OperatorCache& cache, const geometry::SurfaceMesh& mesh, const geometry::OperatorOptions& options) {
    geometry::Progress progress;
    progress.report = [this](std::string_view, double) {
      std::unique_lock<std::mutex> lock(mutex_);
      entered_ = true;
      changed_.notify_all();
      changed_.wait(lock, [&] { return released_; });
    };
    thread_ = std::thread([this, &cache, &mesh, options, progress] { result_ = cache.get(mesh, options, progress); });
    std::unique_lock<std::mutex> lock(mutex_);
    changed_.wait(lock, [&] { return entered_; });
  }
  ~HeldLeader() { finish(); }

  // Lets the computation go on and returns its result.
  const absl::StatusOr<OperatorSetPtr>& finish() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      released_ = true;
      changed_.notify_all();
    }
    if (thread_.joinable()) thread_.join();
    return result_;
  }

 private:
  std::mutex mutex_;
  std::condition_variable changed_;
  bool entered_ = false;
  bool released_ = false;
  absl::StatusOr<OperatorSetPtr> result_ = absl::UnknownError("not run");
  std::thread thread_;
};

TEST_F(OperatorCacheTest, ACancelledWaiterStopsWaitingWhileTheLeaderGoesOn) {
  OperatorCache cache({dir_, int64_t{1} << 30});
  HeldLeader leader(cache, mesh_, options_);

  std::atomic<bool> cancel{false};
  geometry::Progress waiter_progress;
  waiter_progress.is_cancelled = [&] { return cancel.load(); };
  absl::StatusOr<OperatorSetPtr> waited = absl::UnknownError("not run");
  std::promise<void> returned;
  std::future<void> waiter_returned = returned.get_future();
  std::thread waiter([&] {
    waited = cache.get(mesh_, options_, waiter_progress);
    returned.set_value();
  });
  while (cache.stats().shared_waits == 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  cancel = true;
  // The leader is still held: only the waiter's own cancellation can let it return. (The bound turns
  // a waiter that ignores it into a failure instead of a hung test.)
  EXPECT_EQ(waiter_returned.wait_for(std::chrono::seconds(30)), std::future_status::ready)
      << "the waiter kept waiting after its request was cancelled";
  const absl::StatusOr<OperatorSetPtr> led = leader.finish();
  waiter.join();
  EXPECT_EQ(waited.status().code(), absl::StatusCode::kCancelled);
  EXPECT_EQ(waited.status().message(), "cancelled while waiting for another request computing the same operators");

  ASSERT_TRUE(led.ok()) << led.status();
  EXPECT_EQ(cache.stats().misses, 1);
  absl::StatusOr<OperatorSetPtr> after = cache.get(mesh_, options_);
  ASSERT_TRUE(after.ok());
  EXPECT_EQ(after->get(), led->get());  // the leader's result was kept for everyone
}

TEST_F(OperatorCacheTest, AWaiterSeesTheLeadersProgress) {
  OperatorCache cache({dir_, int64_t{1} << 30});
  HeldLeader leader(cache, mesh_, options_);

  std::mutex mutex;
  std::condition_variable reported;
  std::vector<std::string> stages;
  geometry::Progress waiter_progress;
  waiter_progress.report = [&](std::string_view stage, double) {
    std::lock_guard<std::mutex> lock(mutex);
    stages.emplace_back(stage);
    reported.notify_all();
  };
  absl::StatusOr<OperatorSetPtr> waited = absl::UnknownError("not run");
  std::thread waiter([&] { waited = cache.get(mesh_, options_, waiter_progress); });
  {
    // The leader is still held in "laplacian": the waiter can only have it from the relay.
    std::unique_lock<std::mutex> lock(mutex);
    const bool seen = reported.wait_for(lock, std::chrono::seconds(30), [&] { return !stages.empty(); });
    EXPECT_TRUE(seen) << "the waiter saw no progress while the leader was computing";
    if (seen) {
      EXPECT_EQ(stages.front(), "laplacian");
    }
  }
  const absl::StatusOr<OperatorSetPtr> led = leader.finish();
  waiter.join();
  ASSERT_TRUE(led.ok());
  ASSERT_TRUE(waited.ok());
  EXPECT_EQ(waited->get(), led->get());
  EXPECT_EQ(cache.stats().misses, 1);
  EXPECT_EQ(cache.stats().shared_waits, 1);
}

TEST_F(OperatorCacheTest, LruRespectsTheByteBudget) {
  const int64_t one = geometry::computeOperators(mesh_, options_).bytes();
  OperatorCache cache({"", one + one / 2});  // memory only, room for one entry
  ASSERT_TRUE(cache.get(mesh_, options_).ok());
  geometry::SurfaceMesh other = mesh_;
  other.V *= 2.0;
  ASSERT_TRUE(cache.get(other, options_).ok());
  EXPECT_EQ(cache.stats().evictions, 1);
  EXPECT_LE(cache.stats().memory_bytes, one + one / 2);
  ASSERT_TRUE(cache.get(mesh_, options_).ok());
  EXPECT_EQ(cache.stats().misses, 3);  // evicted and memory-only: recomputed
}

TEST_F(OperatorCacheTest, TheDiskStoreKeepsItsBudgetByLeastRecentUseAcrossRestarts) {
  // Three meshes of one size (the sphere scaled), so their entries are the same size; one tier
  // each, so an entry is one file.
  geometry::SurfaceMesh a = mesh_, b = mesh_, c = mesh_;
  b.V *= 2.0;
  c.V *= 3.0;
  int64_t entry = 0;
  {
    OperatorCache probe(OperatorCacheOptions{dir_ + "_probe", int64_t{1} << 30});
    ASSERT_TRUE(probe.get(a, intrinsic_).ok());
    entry = probe.stats().disk_bytes.load();
    ASSERT_GT(entry, 0);
  }
  fs::remove_all(dir_ + "_probe");
  // Room for two entries: the third evicts the least recently used.
  OperatorCacheOptions o{dir_, int64_t{1} << 30, 2 * entry + entry / 2};
  {
    OperatorCache cache(o);
    ASSERT_TRUE(cache.get(a, intrinsic_).ok());
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    ASSERT_TRUE(cache.get(b, intrinsic_).ok());
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    cache.clearMemory();
    ASSERT_TRUE(cache.lookup(a, intrinsic_).ok());  // a disk read makes `a` the most recent
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    ASSERT_TRUE(cache.get(c, intrinsic_).ok());
    EXPECT_EQ(cache.stats().disk_evictions.load(), 1);
    EXPECT_LE(cache.stats().disk_bytes.load(), o.disk_budget_bytes);
    EXPECT_TRUE(fs::exists(cache.pathFor(a, intrinsic_, OperatorTier::kIntrinsic)));
    EXPECT_FALSE(fs::exists(cache.pathFor(b, intrinsic_, OperatorTier::kIntrinsic)));
    EXPECT_TRUE(fs::exists(cache.pathFor(c, intrinsic_, OperatorTier::kIntrinsic)));
  }
  // After a restart the index is read back from the folder and the budget applies to it.
  o.disk_budget_bytes = entry + entry / 2;
  OperatorCache reopened(o);
  EXPECT_EQ(reopened.stats().disk_bytes.load(), entry);
  EXPECT_TRUE(fs::exists(reopened.pathFor(c, intrinsic_, OperatorTier::kIntrinsic)));  // the most recent stays
  reopened.forgetMesh(toHex(meshDigest(c)));
  EXPECT_FALSE(fs::exists(reopened.pathFor(c, intrinsic_, OperatorTier::kIntrinsic)));
  EXPECT_EQ(reopened.stats().disk_bytes.load(), 0);
}

// An OperatorDiskIndex kept in memory, standing for the deployment's database
// (worker/cluster/shared_operator_index.h has the PostgreSQL one and its own test): a counter
// orders uses.
class MemoryDiskIndex : public OperatorDiskIndex {
 public:
  absl::Status stored(const std::string& key, const std::string& mesh, int64_t bytes) override {
    std::lock_guard<std::mutex> lock(mutex_);
    rows_[key] = {mesh, bytes, ++clock_};
    return absl::OkStatus();
  }
  absl::Status found(const std::string& key, const std::string& mesh, int64_t bytes) override {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!rows_.count(key)) rows_[key] = {mesh, bytes, ++clock_};
    return absl::OkStatus();
  }
  absl::Status used(const std::string& key) override {
    std::lock_guard<std::mutex> lock(mutex_);
    if (auto it = rows_.find(key); it != rows_.end()) it->second.last = ++clock_;
    return absl::OkStatus();
  }
  absl::Status removed(const std::string& key) override {
    std::lock_guard<std::mutex> lock(mutex_);
    rows_.erase(key);
    return absl::OkStatus();
  }
  absl::StatusOr<std::vector<std::pair<std::string, std::string>>> evict(int64_t budget,
                                                                         const std::string& keep) override {
    std::lock_guard<std::mutex> lock(mutex_);
    std::vector<std::pair<std::string, std::string>> out;
    int64_t total = 0;
    for (const auto& [k, r] : rows_) total += r.bytes;
    while (total > budget) {
      auto victim = rows_.end();
      for (auto it = rows_.begin(); it != rows_.end(); ++it)
        if (it->first != keep && (victim == rows_.end() || it->second.last < victim->second.last)) victim = it;
      if (victim == rows_.end()) break;
      total -= victim->second.bytes;
      out.emplace_back(victim->first, victim->second.mesh);
      rows_.erase(victim);
    }
    return out;
  }
  absl::StatusOr<int64_t> storedBytes() override {
    std::lock_guard<std::mutex> lock(mutex_);
    int64_t total = 0;
    for (const auto& [k, r] : rows_) total += r.bytes;
    return total;
  }
  size_t size() {
    std::lock_guard<std::mutex> lock(mutex_);
    return rows_.size();
  }

 private:
  struct Row {
    std::string mesh;
    int64_t bytes = 0;
    int64_t last = 0;
  };
  std::mutex mutex_;
  std::map<std::string, Row> rows_;
  int64_t clock_ = 0;
};

// Two processes on one folder with a shared index: the budget is the folder's, and eviction takes
// the least recently used entry whoever wrote it (here one the evicting cache never saw); a use
// in either process counts.
TEST_F(OperatorCacheTest, ASharedIndexMakesTheBudgetAndTheOrderTheDeployments) {
  geometry::SurfaceMesh a = mesh_, b = mesh_, c = mesh_;
  b.V *= 2.0;
  c.V *= 3.0;
  MemoryDiskIndex index;
  OperatorCacheOptions first{dir_, int64_t{1} << 30, 0};
  first.shared_index = &index;
  OperatorCache one(first);
  ASSERT_TRUE(one.get(a, intrinsic_).ok());
  const int64_t entry = *index.storedBytes();
  ASSERT_GT(entry, 0);
  OperatorCacheOptions second{dir_, int64_t{1} << 30, 2 * entry + entry / 2};
  second.shared_index = &index;
  OperatorCache two(second);  // opens the folder: finds `a` (already indexed)
  EXPECT_EQ(index.size(), 1u);
  ASSERT_TRUE(two.get(b, intrinsic_).ok());
  ASSERT_TRUE(one.lookup(a, intrinsic_).ok());  // memory hit in `one`: not a disk use
  one.clearMemory();
  ASSERT_TRUE(one.lookup(a, intrinsic_).ok());  // a disk read in `one` makes `a` the most recent
  ASSERT_TRUE(two.get(c, intrinsic_).ok());     // over the budget: `b`, the least recent, goes
  EXPECT_EQ(two.stats().disk_evictions.load(), 1);
  EXPECT_TRUE(fs::exists(two.pathFor(a, intrinsic_, OperatorTier::kIntrinsic)));
  EXPECT_FALSE(fs::exists(two.pathFor(b, intrinsic_, OperatorTier::kIntrinsic)));
  EXPECT_TRUE(fs::exists(two.pathFor(c, intrinsic_, OperatorTier::kIntrinsic)));
  EXPECT_EQ(*index.storedBytes(), 2 * entry);
  // A process with the same folder and no entry of its own evicts what others wrote.
  geometry::SurfaceMesh d = mesh_;
  d.V *= 4.0;
  OperatorCacheOptions third{dir_, int64_t{1} << 30, 2 * entry + entry / 2};
  third.shared_index = &index;
  OperatorCache three(third);
  ASSERT_TRUE(three.get(d, intrinsic_).ok());
  EXPECT_FALSE(fs::exists(
      three.pathFor(a, intrinsic_, OperatorTier::kIntrinsic)));  // `a` (used before `c`) was the least recent
  EXPECT_TRUE(fs::exists(three.pathFor(c, intrinsic_, OperatorTier::kIntrinsic)));
  EXPECT_EQ(index.size(), 2u);
  // Forgetting a mesh leaves the index too.
  three.forgetMesh(toHex(meshDigest(d)));
  EXPECT_EQ(index.size(), 1u);
}

// Locks by key shared by several caches, standing for the deployment's advisory locks
// (worker/cluster/advisory_lock.h): the guard holds the key's mutex until it is dropped.
class MemoryLocks {
 public:
  std::shared_ptr<void> lock(const std::string& key) {
    std::shared_ptr<std::mutex> m;
    {
      std::lock_guard<std::mutex> guard(mutex_);
      std::shared_ptr<std::mutex>& slot = locks_[key];
      if (!slot) slot = std::make_shared<std::mutex>();
      m = slot;
    }
    m->lock();
    return std::shared_ptr<void>(nullptr, [m](void*) { m->unlock(); });
  }

 private:
  std::mutex mutex_;
  std::map<std::string, std::shared_ptr<std::mutex>> locks_;
};

// Three processes (caches on one folder, with shared locks) asking for the same set at once:
// one of them computes every tier, the others read them; no tier is computed twice and no
// request reports a computation it did not make.
TEST_F(OperatorCacheTest, ProcessesAskingForTheSameSetComputeItOnce) {
  MemoryLocks locks;
  std::vector<std::unique_ptr<OperatorCache>> caches;
  for (int i = 0; i < 3; ++i) {
    OperatorCacheOptions o{dir_, int64_t{1} << 30};
    o.cross_process_lock = [&locks](const std::string& key, const std::function<bool()>&) { return locks.lock(key); };
    caches.push_back(std::make_unique<OperatorCache>(o));
  }
  std::vector<std::vector<OperatorTier>> computed(3);
  std::vector<std::thread> threads;
  for (int i = 0; i < 3; ++i) {
    threads.emplace_back([&, i] { ASSERT_TRUE(caches[i]->get(mesh_, options_, {}, &computed[i]).ok()); });
  }
  for (std::thread& t : threads) t.join();
  int computing = 0;
  int64_t tiers = 0;
  for (int i = 0; i < 3; ++i) {
    computing += computed[i].empty() ? 0 : 1;
    tiers += caches[i]->stats().tiers_computed.load();
  }
  EXPECT_EQ(computing, 1);
  EXPECT_EQ(tiers, 3);
}

// A deleted mesh's operators are removed under every option set, by a process that never computed
// them (another replica, or this one after a restart), and other meshes' entries stay.
TEST_F(OperatorCacheTest, ForgetMeshRemovesEveryEntryOfTheMeshOnly) {
  geometry::SurfaceMesh other = mesh_;
  other.V *= 2.0;
  geometry::OperatorOptions more = options_;
  more.eigen.k = options_.eigen.k + 4;
  {
    OperatorCache cache({dir_, int64_t{1} << 30});
    ASSERT_TRUE(cache.get(mesh_, options_).ok());
    ASSERT_TRUE(cache.get(mesh_, more).ok());
    ASSERT_TRUE(cache.get(other, options_).ok());
  }
  OperatorCache fresh({dir_, int64_t{1} << 30});
  ASSERT_TRUE(fresh.lookup(mesh_, options_).ok());  // one of them in memory too
  const int64_t other_bytes = diskBytes(fresh, other, options_);
  fresh.forgetMesh(toHex(meshDigest(mesh_)));
  for (OperatorTier tier : geometry::operatorTiers(more)) {
    EXPECT_FALSE(fs::exists(fresh.pathFor(mesh_, options_, tier)));
    EXPECT_FALSE(fs::exists(fresh.pathFor(mesh_, more, tier)));
  }
  EXPECT_FALSE(fs::exists(fs::path(fresh.pathFor(mesh_, more, OperatorTier::kIntrinsic)).parent_path()));
  EXPECT_TRUE(fs::exists(fresh.pathFor(other, options_, OperatorTier::kEigenpairs)));
  EXPECT_EQ(fresh.stats().disk_bytes.load(), other_bytes);
  EXPECT_EQ(fresh.stats().memory_bytes.load(), 0);
  EXPECT_EQ(fresh.lookup(mesh_, options_).status().code(), absl::StatusCode::kNotFound);
  fresh.forgetMesh("not a digest");  // removes nothing
  EXPECT_EQ(diskBytes(fresh, other, options_), other_bytes);
}

// The mesh folder is the mesh store's id: the digest is the content, not the object.
TEST_F(OperatorCacheTest, MeshDigestDependsOnContentOnly) {
  EXPECT_EQ(meshDigest(mesh_), meshDigest(geometry::SurfaceMesh(mesh_)));
  geometry::SurfaceMesh moved = mesh_;
  moved.V(0, 0) += 1e-12;
  EXPECT_NE(meshDigest(mesh_), meshDigest(moved));
  geometry::SurfaceMesh flipped = mesh_;
  std::swap(flipped.F(0, 1), flipped.F(0, 2));
  EXPECT_NE(meshDigest(mesh_), meshDigest(flipped));
}

TEST_F(OperatorCacheTest, ErrorsAreStatusesAndNotCached) {
  OperatorCache cache({dir_, int64_t{1} << 30});
  geometry::SurfaceMesh bad = mesh_;
  bad.F(0, 0) = 100000;
  absl::StatusOr<OperatorSetPtr> r = cache.get(bad, options_);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(r.status().message(), "face 0 references vertex 100000 but the mesh has 642 vertices");
  EXPECT_EQ(cache.get(bad, options_).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(cache.stats().memory_bytes, 0);
}

}  // namespace
}  // namespace meshattn::cache
