// SharedOperatorIndex: the deployment's operator cache entries in PostgreSQL (the
// meshattn_operators table: key, mesh, bytes, last use), so every process's OperatorCache on the
// shared volume evicts by one budget and one least-recently-used order
// (worker/cache/operator_disk_index.h). Deleting a mesh deletes its rows (shared_mesh_index.h).
#pragma once

#include "worker/cache/operator_disk_index.h"
#include "worker/cluster/postgres_pool.h"

namespace meshattn::cluster {

class SharedOperatorIndex : public cache::OperatorDiskIndex {
 public:
  explicit SharedOperatorIndex(PostgresPool& pool) : pool_(pool) {}

  absl::Status stored(const std::string& key, const std::string& mesh, int64_t bytes) override;
  absl::Status found(const std::string& key, const std::string& mesh, int64_t bytes) override;
  absl::Status used(const std::string& key) override;
  absl::Status removed(const std::string& key) override;
  // One statement under an advisory lock (evictions of several processes do not interleave).
  absl::StatusOr<std::vector<std::pair<std::string, std::string>>> evict(int64_t budget_bytes,
                                                                         const std::string& keep) override;
  absl::StatusOr<int64_t> storedBytes() override;

 private:
  PostgresPool& pool_;
};

}  // namespace meshattn::cluster
