// OperatorCache: per-mesh operators computed once, kept in memory and on disk.
//
// An operator set is assembled from its tiers (geometry::OperatorTier: intrinsic; vertex;
// eigenpairs of k), each cached on its own: a PoissonNet request computes the intrinsic tier only,
// and a later DiffusionNet request on the same mesh adds the vertex and eigenpair tiers to it
// instead of computing everything again; requests for k = 64 and k = 128 share their first two.
// Keys: SHA-256 of (format version, vertex bytes, face bytes, the options the tier depends on) for
// a tier, of every option for an assembled set. An in-memory LRU of assembled sets with a byte
// budget (a tier held by one of them is reused by the next assembly) sits in front of an on-disk
// store with one file per tier, in a folder per mesh (named by the mesh's content digest, which is
// also its id in the mesh store, so a deleted mesh's operators are found on disk by any process),
// written atomically (worker/storage/atomic_file.h), carrying a checksum: a corrupt or truncated
// entry is detected, deleted and recomputed, never returned. The disk store has a byte budget too,
// evicting the least recently used tiers (last use is the file's modification time, set on every
// read, so it survives restarts; with a shared index, last use and the budget are the
// deployment's); temporaries a killed process left are swept when the cache opens. Concurrent
// requests for one set compute once (single flight); the others wait for that result, see the
// leader's progress reports and stop waiting when their own request is cancelled. Thread safe.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>
#include <vector>

#include "absl/status/statusor.h"
#include "worker/cache/content_hash.h"
#include "worker/cache/operator_disk_index.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::cache {

struct OperatorCacheOptions {
  std::string directory;                           // on-disk store; empty: memory only
  int64_t memory_budget_bytes = int64_t{2} << 30;  // LRU budget (an entry larger than it is not kept)
  int64_t disk_budget_bytes = 0;                   // on-disk store's budget, least recently used evicted; 0: none
  // Processes sharing the on-disk store (a shared volume) compute a key once: a miss takes this
  // lock of the key (hex) first and reads the disk again once it holds it. It returns the guard,
  // or nullptr to compute without it (cancelled, or the lock service is away). Empty: no lock.
  std::function<std::shared_ptr<void>(const std::string& key, const std::function<bool()>& cancelled)>
      cross_process_lock = {};
  // Processes sharing the on-disk store: the index every one records its entries and their last
  // use in; `disk_budget_bytes` is then the budget of the whole store, and eviction takes the
  // least recently used entries whoever wrote them (operator_disk_index.h). Null: this process's
  // view of the folder. Must outlive the cache.
  OperatorDiskIndex* shared_index = nullptr;
};

// Counters, ready to be exported as metrics.
struct OperatorCacheStats {
  std::atomic<int64_t> memory_hits{0};
  std::atomic<int64_t> disk_hits{0};
  std::atomic<int64_t> misses{0};           // assemblies that computed at least one tier
  std::atomic<int64_t> tiers_computed{0};   // tiers computed (a miss computes one to three)
  std::atomic<int64_t> tiers_reused{0};     // tiers a miss took from memory or disk instead
  std::atomic<int64_t> shared_waits{0};     // served by another request's computation (single flight)
  std::atomic<int64_t> remote_hits{0};      // written by another process while this one waited for its lock
  std::atomic<int64_t> corrupt_entries{0};  // disk entries that failed verification
  std::atomic<int64_t> evictions{0};
  std::atomic<int64_t> memory_bytes{0};  // bytes held by the LRU now
  std::atomic<int64_t> disk_bytes_written{0};
  std::atomic<int64_t> disk_bytes_read{0};
  std::atomic<int64_t> disk_bytes{0};      // bytes in the on-disk store now
  std::atomic<int64_t> disk_evictions{0};  // entries removed for the disk budget
};

using OperatorSetPtr = std::shared_ptr<const geometry::OperatorSet>;

// The cache key of a mesh's assembled set under options.
Digest operatorKey(const geometry::SurfaceMesh& mesh, const geometry::OperatorOptions& options);
// The cache key of one tier: the mesh and only the options the tier depends on (the intrinsic
// tier's are the mode, the mollification and the mass; the vertex tier adds the normals and the
// gradient's regularisation; the eigenpair tier adds the eigensolver's options).
Digest operatorTierKey(const geometry::SurfaceMesh& mesh, const geometry::OperatorOptions& options,
                       geometry::OperatorTier tier);
// The content digest of a mesh (its vertex and face counts and bytes): the mesh store's id of it
// and, in hex, the folder of its operators on disk.
Digest meshDigest(const geometry::SurfaceMesh& mesh);

class OperatorCache {
 public:
  explicit OperatorCache(OperatorCacheOptions options);

  // Returns the operators of `mesh`, computing them at most once per key across threads. A request
  // that waits for another's computation gets that computation's reports through `progress.report`
  // and returns CANCELLED as soon as `progress.is_cancelled` says so (the computation goes on for the
  // others). Errors: the geometry error as a Status (INVALID_ARGUMENT for a bad mesh, CANCELLED, ...).
  // `computed`, when given, receives the tiers this call computed (empty: all came from memory,
  // disk, another request's computation or another process's).
  absl::StatusOr<OperatorSetPtr> get(const geometry::SurfaceMesh& mesh, const geometry::OperatorOptions& options,
                                     const geometry::Progress& progress = {},
                                     std::vector<geometry::OperatorTier>* computed = nullptr);

  // Memory or disk lookup only (every tier cached); NOT_FOUND when a tier is absent.
  absl::StatusOr<OperatorSetPtr> lookup(const geometry::SurfaceMesh& mesh, const geometry::OperatorOptions& options);

  // Drops the in-memory copies (the disk store stays); used by tests and on memory pressure.
  void clearMemory();
  // Removes every entry of a mesh from memory and disk, whoever computed it (the operators of a
  // deleted mesh). `mesh_hex`: toHex(meshDigest(mesh)); anything else removes nothing.
  void forgetMesh(const std::string& mesh_hex);

  const OperatorCacheStats& stats() const { return stats_; }
  // Where the entry of (mesh, options)'s `tier` is stored on disk.
  std::string pathFor(const geometry::SurfaceMesh& mesh, const geometry::OperatorOptions& options,
                      geometry::OperatorTier tier) const;

 private:
  struct Flight {
    bool done = false;
    absl::StatusOr<OperatorSetPtr> result = absl::UnknownError("pending");
    // The leader's latest progress report, relayed to the waiters.
    std::string stage;
    double fraction = 0.0;
    int64_t reports = 0;
  };
  struct Entry {
    OperatorSetPtr ops;
    std::string mesh;                // hex content digest of the mesh
    std::vector<std::string> tiers;  // hex keys of the tiers it holds
    int64_t bytes = 0;
    std::list<std::string>::iterator position;
  };

  OperatorSetPtr memoryLookupLocked(const std::string& hex);
  // A set in memory holding the tier `tier_hex`, or null.
  OperatorSetPtr memoryTier(const std::string& tier_hex);
  void insertLocked(const std::string& hex, const std::string& mesh, std::vector<std::string> tiers,
                    OperatorSetPtr ops);
  // Assembles the set of (mesh, options) from its tiers, each from memory, disk or (when
  // `compute`) computed and written; NOT_FOUND without `compute` when a tier is absent. `tiers`
  // receives the tiers' hex keys, `computed` the tiers computed.
  absl::StatusOr<OperatorSetPtr> assemble(const geometry::SurfaceMesh& mesh, const geometry::OperatorOptions& options,
                                          const std::string& mesh_hex, const geometry::Progress& progress, bool compute,
                                          std::vector<std::string>* tiers,
                                          std::vector<geometry::OperatorTier>* computed);
  std::string entryPath(const std::string& mesh, const std::string& hex) const;
  absl::StatusOr<geometry::OperatorSet> readDisk(const Digest& key, const std::string& mesh);
  // Waits (lock held on entry and exit) until `flight` is done or `progress` is cancelled.
  absl::StatusOr<OperatorSetPtr> waitFor(const std::shared_ptr<Flight>& flight, std::unique_lock<std::mutex>& lock,
                                         const geometry::Progress& progress);
  void writeDisk(const Digest& key, const std::string& mesh, const geometry::OperatorSet& ops);
  void eraseDiskLocked(const std::string& hex);  // the entry's file and its index record
  // The disk index: every entry's size and last use, read from the folder when the cache opens.
  void indexDisk();
  void touchDiskLocked(const std::string& hex);
  void evictDiskLocked(const std::string& keep);
  // The shared index's eviction after a write of `keep` (outside the lock: it asks the database).
  void evictShared(const std::string& keep);
  struct DiskEntry {
    std::string mesh;  // the folder: hex content digest of the mesh
    int64_t bytes = 0;
    std::filesystem::file_time_type last_use;
  };
  std::map<std::string, DiskEntry> disk_;

  OperatorCacheOptions options_;
  OperatorCacheStats stats_;
  std::mutex mutex_;
  std::condition_variable flight_done_;
  std::list<std::string> lru_;  // most recent first
  std::unordered_map<std::string, Entry> entries_;
  std::map<std::string, std::shared_ptr<Flight>> flights_;
};

}  // namespace meshattn::cache
