// SharedMeshIndex: the deployment's mesh records in PostgreSQL; the mesh bytes are blobs
// (blob_store.h, cache/stored_mesh.h). Any front end answers for any mesh, and a worker process
// loads a job's meshes by id. Records are immutable once stored (the id is the content hash), so
// readers may keep what they read; only deletion changes the table.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "worker/cluster/blob_store.h"
#include "worker/cluster/postgres_pool.h"
#include "worker/geometry/surface_mesh.h"

namespace meshattn::cluster {

struct SharedMeshEntry {
  std::string id;
  std::string record;                          // the mesh record as JSON (server/mesh_store.h)
  std::string blob;                            // the key of the stored mesh bytes
  int64_t bytes = 0;                           // of the blob and the record
  std::vector<std::string> upload_blobs = {};  // remove(): the blobs of the mesh's upload maps
};

class SharedMeshIndex {
 public:
  explicit SharedMeshIndex(PostgresPool& pool) : pool_(pool) {}

  // Inserts the entry unless its id is stored; returns whether it inserted. With a budget above 0,
  // RESOURCE_EXHAUSTED (nothing inserted) when the stored bytes would pass it.
  absl::StatusOr<bool> put(const SharedMeshEntry& entry, int64_t budget_bytes);
  // NOT_FOUND for an id not stored.
  absl::StatusOr<SharedMeshEntry> get(const std::string& id);
  // Newest first, at most `limit`.
  absl::StatusOr<std::vector<SharedMeshEntry>> list(int64_t limit);
  // Records an upload's maps (worker/cache/upload_map.h, `bytes` long) of a stored mesh;
  // idempotent. With a budget above 0, RESOURCE_EXHAUSTED when meshes and maps together would
  // pass it.
  absl::Status putUpload(const std::string& mesh_id, const std::string& upload_id, const std::string& blob,
                         int64_t bytes, int64_t budget_bytes);
  // Deletes the record (and the operator index and upload rows of the mesh); returns what it
  // deleted, or NOT_FOUND. The caller removes the blobs.
  absl::StatusOr<SharedMeshEntry> remove(const std::string& id);
  // Meshes stored and their bytes (with their upload maps').
  absl::StatusOr<std::pair<int64_t, int64_t>> totals();

  // The mesh of a stored id: NOT_FOUND, or DATA_LOSS for a damaged or missing blob.
  absl::StatusOr<geometry::SurfaceMesh> load(const std::string& id, BlobStore& blobs);

 private:
  PostgresPool& pool_;
};

}  // namespace meshattn::cluster
