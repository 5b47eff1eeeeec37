// OperatorDiskIndex: the entries of operator caches that share one on-disk folder (the shared
// volume of a deployment), their sizes and last use recorded where every process sees them, so
// the disk budget and its least-recently-used eviction are the deployment's rather than each
// process's. worker/cluster/shared_operator_index.h keeps it in PostgreSQL.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"

namespace meshattn::cache {

class OperatorDiskIndex {
 public:
  virtual ~OperatorDiskIndex() = default;
  // An entry of `bytes` was written (or written again) for cache key `key` (hex) of mesh `mesh`
  // (hex content digest, its folder); its last use is now.
  virtual absl::Status stored(const std::string& key, const std::string& mesh, int64_t bytes) = 0;
  // An entry found on disk when a cache opened: added (last use now) unless the index knows it.
  virtual absl::Status found(const std::string& key, const std::string& mesh, int64_t bytes) = 0;
  // An entry was read: its last use is now.
  virtual absl::Status used(const std::string& key) = 0;
  // An entry's file was removed (damaged, or its mesh deleted).
  virtual absl::Status removed(const std::string& key) = 0;
  // The entries to delete, least recently used first, so the stored bytes fit `budget_bytes`
  // (never `keep`); they leave the index as they are returned, and the caller removes their files.
  // Each: (key, mesh).
  virtual absl::StatusOr<std::vector<std::pair<std::string, std::string>>> evict(int64_t budget_bytes,
                                                                                 const std::string& keep) = 0;
  // Bytes of every entry in the index.
  virtual absl::StatusOr<int64_t> storedBytes() = 0;
};

}  // namespace meshattn::cache
