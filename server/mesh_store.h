// MeshStore: uploaded meshes, content addressed, on disk, surviving restarts.
//
// A mesh's id is the hex SHA-256 of its vertex and face arrays after parsing and welding, so the
// same surface uploaded twice (even in another format) is stored once. Per mesh the folder holds
//   <id>.mesh  magic | #V u64 | #F u64 | V (#V x 3 float64) | F (#F x 3 int32) | SHA-256 of all before
//   <id>.json  the record (name, format, counts, validation report, created_at)
//   <id>.uploads/<upload id>.map  the maps of each upload onto the mesh (worker/cache/upload_map.h)
// all written atomically (worker/storage/atomic_file.h), so a crash never leaves a half-written
// entry. An entry whose record does not load at open, or whose checksum fails when it is read, is
// moved to quarantine/ (never deleted: an operator can inspect or restore it), logged and counted;
// reads of it are DATA_LOSS. Loaded meshes are kept in a
// memory LRU. Thread safe.
#pragma once

#include <chrono>
#include <cstdint>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "worker/cache/upload_map.h"
#include "worker/geometry/mesh_io.h"
#include "worker/geometry/mesh_validation.h"

namespace meshattn::cluster {
class SharedMeshIndex;  // worker/cluster/shared_mesh_index.h
class BlobStore;        // worker/cluster/blob_store.h
}  // namespace meshattn::cluster

namespace meshattn::server {

struct MeshRecord {
  std::string id;
  std::string name;
  std::string format;  // "obj", "ply", "off", "stl", "raw"
  int64_t num_vertices = 0;
  int64_t num_faces = 0;
  int64_t uploaded_bytes = 0;
  geometry::ValidationReport report;
  std::string operator_problem;  // empty when strict-mode operators can be computed
  std::chrono::system_clock::time_point created_at;
  int64_t vertices_welded = 0;
  int64_t polygons_triangulated = 0;
  int64_t vertices_unreferenced = 0;
};

struct MeshStoreOptions {
  std::string directory;                           // required without a shared index
  int64_t memory_budget_bytes = int64_t{1} << 30;  // loaded meshes kept in memory
  // Bytes of stored meshes on disk; a new mesh that would pass it is refused (RESOURCE_EXHAUSTED)
  // rather than evicting a stored one. 0: no limit.
  int64_t disk_budget_bytes = 0;
  // The distributed mode: records in the deployment's PostgreSQL, bytes in its blob store (both
  // outlive the store); `directory` is then unused and nothing is kept on local disk but the
  // memory LRU. Damaged bytes are DATA_LOSS (the blob stays for an operator to inspect).
  cluster::SharedMeshIndex* shared_index = nullptr;
  cluster::BlobStore* blobs = nullptr;
};

class MeshStore {
 public:
  // Opens (creating if needed) the folder and reads every record in it.
  static absl::StatusOr<std::unique_ptr<MeshStore>> open(MeshStoreOptions options);

  // The content id of a mesh.
  static std::string meshId(const geometry::SurfaceMesh& mesh);
  // INVALID_ARGUMENT unless `id` looks like one (64 lower-case hex digits).
  static absl::Status checkId(const std::string& id);

  struct PutResult {
    MeshRecord record;
    bool created = false;     // false: already stored (idempotent re-upload)
    cache::UploadMap upload;  // this upload's vertices and faces -> the stored ones
    std::string upload_id;    // names `upload` in uploadMap()
  };
  // Stores a parsed mesh (validating it) and the upload's maps onto it, and returns its record.
  // RESOURCE_EXHAUSTED when the disk budget cannot hold it.
  absl::StatusOr<PutResult> put(const geometry::LoadedMesh& loaded, const std::string& name, const std::string& format,
                                int64_t uploaded_bytes);
  // The maps of an upload of mesh `mesh_id` (PutResult::upload_id). NOT_FOUND when it is not an
  // upload of that mesh, INVALID_ARGUMENT for a malformed id, DATA_LOSS for damaged maps.
  absl::StatusOr<std::shared_ptr<const cache::UploadMap>> uploadMap(const std::string& mesh_id,
                                                                    const std::string& upload_id);

  absl::StatusOr<MeshRecord> record(const std::string& id) const;
  absl::StatusOr<std::shared_ptr<const geometry::SurfaceMesh>> mesh(const std::string& id);
  // Newest first.
  std::vector<MeshRecord> list() const;
  // NOT_FOUND if absent.
  absl::Status remove(const std::string& id);
  int64_t size() const;
  // Entries moved to quarantine/ since the store was opened.
  int64_t quarantined() const;
  // Bytes of the stored entries on disk.
  int64_t storedBytes() const;

 private:
  explicit MeshStore(MeshStoreOptions options);
  std::string pathFor(const std::string& id, const char* extension) const;
  void rememberLocked(const std::string& id, std::shared_ptr<const geometry::SurfaceMesh> mesh);
  void forgetBytesLocked(const std::string& id);
  // Moves the entry's files to quarantine/ and says why on stderr.
  void quarantine(const std::string& stem, const std::string& why);
  bool shared() const { return options_.shared_index != nullptr; }
  absl::StatusOr<bool> putShared(const MeshRecord& r, const std::string& data, const std::string& record);
  absl::StatusOr<PutResult> putMesh(const geometry::LoadedMesh& loaded, const std::string& name,
                                    const std::string& format, int64_t uploaded_bytes);
  // Stores the maps (idempotent) and returns their upload id.
  absl::StatusOr<std::string> putUpload(const cache::UploadMap& map);
  std::string uploadPath(const std::string& mesh_id, const std::string& upload_id) const;

  MeshStoreOptions options_;
  mutable std::mutex mutex_;
  std::map<std::string, MeshRecord> records_;
  std::list<std::pair<std::string, std::shared_ptr<const geometry::SurfaceMesh>>> loaded_;  // most recent first
  int64_t loaded_bytes_ = 0;
  int64_t quarantined_ = 0;
  int64_t stored_bytes_ = 0;
  std::map<std::string, int64_t> entry_bytes_;  // id -> bytes of its .mesh and .json
};

// The record as JSON and back (the .json file; also used by the CLI's --json).
std::string meshRecordToJson(const MeshRecord& record);
absl::StatusOr<MeshRecord> meshRecordFromJson(const std::string& json);

}  // namespace meshattn::server
