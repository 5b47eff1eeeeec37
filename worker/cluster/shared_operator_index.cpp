#include "worker/cluster/shared_operator_index.h"

#include <pqxx/pqxx>

namespace meshattn::cluster {
namespace {

constexpr int64_t kEvictionLock = 0x6d65736861747434;  // "meshatt4": serialises evictions

}  // namespace

absl::Status SharedOperatorIndex::stored(const std::string& key, const std::string& mesh, int64_t bytes) {
  return pool_.execute(
      "INSERT INTO meshattn_operators (key, mesh_id, blob, bytes, last_used) VALUES ($1, $2, '', $3, "
      "clock_timestamp()) ON CONFLICT (key) DO UPDATE SET bytes = EXCLUDED.bytes, last_used = clock_timestamp()",
      key, mesh, bytes);
}

absl::Status SharedOperatorIndex::found(const std::string& key, const std::string& mesh, int64_t bytes) {
  return pool_.execute(
      "INSERT INTO meshattn_operators (key, mesh_id, blob, bytes) VALUES ($1, $2, '', $3) ON CONFLICT (key) DO "
      "NOTHING",
      key, mesh, bytes);
}

absl::Status SharedOperatorIndex::used(const std::string& key) {
  return pool_.execute("UPDATE meshattn_operators SET last_used = clock_timestamp() WHERE key = $1", key);
}

absl::Status SharedOperatorIndex::removed(const std::string& key) {
  return pool_.execute("DELETE FROM meshattn_operators WHERE key = $1", key);
}

absl::StatusOr<std::vector<std::pair<std::string, std::string>>> SharedOperatorIndex::evict(int64_t budget_bytes,
                                                                                            const std::string& keep) {
  using Victims = std::vector<std::pair<std::string, std::string>>;
  return pool_.fetch<Victims>([&](pqxx::connection& c) -> absl::StatusOr<Victims> {
    pqxx::work tx(c);
    tx.exec_params("SELECT pg_advisory_xact_lock($1)", kEvictionLock);
    // Oldest first, an entry goes while the bytes left before it is removed exceed the budget.
    pqxx::result r = tx.exec_params(
        "WITH total AS (SELECT coalesce(sum(bytes), 0) AS t FROM meshattn_operators), "
        "ranked AS (SELECT key, bytes, sum(bytes) OVER (ORDER BY last_used, key) AS running "
        "FROM meshattn_operators WHERE key <> $2), "
        "gone AS (DELETE FROM meshattn_operators o USING ranked r, total "
        "WHERE o.key = r.key AND total.t - (r.running - r.bytes) > $1 RETURNING o.key, o.mesh_id, o.last_used) "
        "SELECT key, mesh_id FROM gone ORDER BY last_used, key",
        budget_bytes, keep);
    tx.commit();
    Victims out;
    for (const pqxx::row& row : r) out.emplace_back(row[0].as<std::string>(), row[1].as<std::string>());
    return out;
  });
}

absl::StatusOr<int64_t> SharedOperatorIndex::storedBytes() {
  return pool_.fetch<int64_t>([&](pqxx::connection& c) -> absl::StatusOr<int64_t> {
    pqxx::nontransaction tx(c);
    return tx.exec("SELECT coalesce(sum(bytes), 0) FROM meshattn_operators")[0][0].as<int64_t>();
  });
}

}  // namespace meshattn::cluster
