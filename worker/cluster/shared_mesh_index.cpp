#include "worker/cluster/shared_mesh_index.h"

#include <pqxx/pqxx>

#include "absl/strings/str_cat.h"
#include "worker/cache/stored_mesh.h"

namespace meshattn::cluster {
namespace {

constexpr int64_t kMeshBudgetLock = 0x6d65736861747433;  // "meshatt3": serialises budget checks

// Bytes of the stored meshes and their upload maps: what the store's budget counts.
int64_t storedBytes(pqxx::transaction_base& tx) {
  return tx
      .exec(
          "SELECT (SELECT coalesce(sum(bytes), 0) FROM meshattn_meshes) + (SELECT coalesce(sum(bytes), 0) FROM "
          "meshattn_uploads)")[0][0]
      .as<int64_t>();
}

SharedMeshEntry entryOf(const pqxx::row& row) {
  return SharedMeshEntry{row[0].as<std::string>(), row[1].as<std::string>(), row[2].as<std::string>(),
                         row[3].as<int64_t>()};
}

}  // namespace

absl::StatusOr<bool> SharedMeshIndex::put(const SharedMeshEntry& e, int64_t budget_bytes) {
  return pool_.fetch<bool>([&](pqxx::connection& c) -> absl::StatusOr<bool> {
    pqxx::work tx(c);
    if (budget_bytes > 0) {
      tx.exec_params("SELECT pg_advisory_xact_lock($1)", kMeshBudgetLock);
      if (!tx.exec_params("SELECT 1 FROM meshattn_meshes WHERE id = $1", e.id).empty()) return false;
      const int64_t stored = storedBytes(tx);
      if (stored + e.bytes > budget_bytes) {
        return absl::ResourceExhaustedError(
            absl::StrCat("the mesh store holds ", stored, " bytes of its budget of ", budget_bytes,
                         "; this mesh needs ", e.bytes, " more: delete meshes (DeleteMesh) or raise mesh_store_bytes"));
      }
    }
    pqxx::result r = tx.exec_params(
        "INSERT INTO meshattn_meshes (id, record, blob, bytes) VALUES ($1, $2, $3, $4) ON CONFLICT (id) DO NOTHING",
        e.id, e.record, e.blob, e.bytes);
    tx.commit();
    return r.affected_rows() == 1;
  });
}

absl::StatusOr<SharedMeshEntry> SharedMeshIndex::get(const std::string& id) {
  return pool_.fetch<SharedMeshEntry>([&](pqxx::connection& c) -> absl::StatusOr<SharedMeshEntry> {
    pqxx::nontransaction tx(c);
    pqxx::result r = tx.exec_params("SELECT id, record, blob, bytes FROM meshattn_meshes WHERE id = $1", id);
    if (r.empty()) return absl::NotFoundError(absl::StrCat("no mesh with id ", id));
    return entryOf(r[0]);
  });
}

absl::StatusOr<std::vector<SharedMeshEntry>> SharedMeshIndex::list(int64_t limit) {
  using Entries = std::vector<SharedMeshEntry>;
  return pool_.fetch<Entries>([&](pqxx::connection& c) -> absl::StatusOr<Entries> {
    pqxx::nontransaction tx(c);
    Entries out;
    for (const pqxx::row& row :
         tx.exec_params("SELECT id, record, blob, bytes FROM meshattn_meshes ORDER BY seq DESC LIMIT $1", limit)) {
      out.push_back(entryOf(row));
    }
    return out;
  });
}

absl::StatusOr<SharedMeshEntry> SharedMeshIndex::remove(const std::string& id) {
  return pool_.fetch<SharedMeshEntry>([&](pqxx::connection& c) -> absl::StatusOr<SharedMeshEntry> {
    pqxx::work tx(c);
    pqxx::result r = tx.exec_params("DELETE FROM meshattn_meshes WHERE id = $1 RETURNING id, record, blob, bytes", id);
    if (r.empty()) return absl::NotFoundError(absl::StrCat("no mesh with id ", id));
    tx.exec_params("DELETE FROM meshattn_operators WHERE mesh_id = $1", id);
    SharedMeshEntry e = entryOf(r[0]);
    for (const pqxx::row& u : tx.exec_params("DELETE FROM meshattn_uploads WHERE mesh_id = $1 RETURNING blob", id)) {
      e.upload_blobs.push_back(u[0].as<std::string>());
    }
    tx.commit();
    return e;
  });
}

absl::Status SharedMeshIndex::putUpload(const std::string& mesh_id, const std::string& upload_id,
                                        const std::string& blob, int64_t bytes, int64_t budget_bytes) {
  return pool_.run([&](pqxx::connection& c) -> absl::Status {
    pqxx::work tx(c);
    if (budget_bytes > 0) {
      tx.exec_params("SELECT pg_advisory_xact_lock($1)", kMeshBudgetLock);
      if (!tx.exec_params("SELECT 1 FROM meshattn_uploads WHERE id = $1", upload_id).empty()) return absl::OkStatus();
      const int64_t stored = storedBytes(tx);
      if (stored + bytes > budget_bytes) {
        return absl::ResourceExhaustedError(
            absl::StrCat("the mesh store holds ", stored, " bytes of its budget of ", budget_bytes,
                         "; this upload's vertex and face ", "maps need ", bytes,
                         " more: delete meshes (DeleteMesh) or raise mesh_store_bytes"));
      }
    }
    tx.exec_params(
        "INSERT INTO meshattn_uploads (id, mesh_id, blob, bytes) VALUES ($1, $2, $3, $4) ON CONFLICT (id) DO NOTHING",
        upload_id, mesh_id, blob, bytes);
    tx.commit();
    return absl::OkStatus();
  });
}

absl::StatusOr<std::pair<int64_t, int64_t>> SharedMeshIndex::totals() {
  using Totals = std::pair<int64_t, int64_t>;
  return pool_.fetch<Totals>([&](pqxx::connection& c) -> absl::StatusOr<Totals> {
    pqxx::nontransaction tx(c);
    const int64_t meshes = tx.exec("SELECT count(*) FROM meshattn_meshes")[0][0].as<int64_t>();
    return Totals{meshes, storedBytes(tx)};
  });
}

absl::StatusOr<geometry::SurfaceMesh> SharedMeshIndex::load(const std::string& id, BlobStore& blobs) {
  absl::StatusOr<SharedMeshEntry> e = get(id);
  if (!e.ok()) return e.status();
  absl::StatusOr<std::shared_ptr<const std::string>> bytes = blobs.get(e->blob);
  if (!bytes.ok()) {
    return absl::DataLossError(absl::StrCat("mesh ", id, " lost its data: ", bytes.status().message()));
  }
  return cache::decodeStoredMesh(**bytes, "mesh " + id);
}

}  // namespace meshattn::cluster
