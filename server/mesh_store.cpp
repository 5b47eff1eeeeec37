#include "server/mesh_store.h"

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "worker/cache/checksummed_file.h"
#include "worker/cache/content_hash.h"
#include "worker/cache/operator_cache.h"
#include "worker/cache/stored_mesh.h"
#include "worker/cluster/blob_store.h"
#include "worker/cluster/shared_mesh_index.h"
#include "worker/storage/atomic_file.h"

namespace meshattn::server {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// Every integer count of the report, by name, for the JSON record.
// clang-format off
#define MESHATTN_REPORT_COUNTS(X) \
  X(num_vertices) X(num_faces) X(num_edges) X(non_finite_vertices) \
  X(out_of_range_faces) X(repeated_index_faces) X(zero_area_faces) X(needle_faces) \
  X(boundary_edges) X(boundary_loops) X(non_manifold_edges) X(non_manifold_vertices) \
  X(inconsistently_oriented_edges) X(duplicate_faces) X(unreferenced_vertices) X(connected_components) \
  X(euler_characteristic) X(genus)
// clang-format on

json reportToJson(const geometry::ValidationReport& r) {
  json j;
#define X(name) j[#name] = r.name;
  MESHATTN_REPORT_COUNTS(X)
#undef X
  j["min_face_quality"] = r.min_face_quality;
  j["total_area"] = r.total_area;
  j["bounding_box_min"] = {r.bounding_box.min.x(), r.bounding_box.min.y(), r.bounding_box.min.z()};
  j["bounding_box_max"] = {r.bounding_box.max.x(), r.bounding_box.max.y(), r.bounding_box.max.z()};
  return j;
}

geometry::ValidationReport reportFromJson(const json& j) {
  geometry::ValidationReport r;
#define X(name) r.name = j.at(#name).get<int64_t>();
  MESHATTN_REPORT_COUNTS(X)
#undef X
  r.min_face_quality = j.at("min_face_quality").get<double>();
  r.total_area = j.at("total_area").get<double>();
  for (int i = 0; i < 3; ++i) {
    r.bounding_box.min[i] = j.at("bounding_box_min").at(i).get<double>();
    r.bounding_box.max[i] = j.at("bounding_box_max").at(i).get<double>();
  }
  return r;
}
#undef MESHATTN_REPORT_COUNTS

absl::StatusOr<std::string> readFile(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open ", path.string()));
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// Records a listing of the shared store returns at most (ListMeshes pages through them).
constexpr int64_t kSharedListLimit = 100000;

int64_t meshBytesInMemory(const geometry::SurfaceMesh& m) { return m.V.size() * 8 + m.F.size() * 4; }

}  // namespace

std::string meshRecordToJson(const MeshRecord& r) {
  json j = {
      {"id", r.id},
      {"name", r.name},
      {"format", r.format},
      {"num_vertices", r.num_vertices},
      {"num_faces", r.num_faces},
      {"uploaded_bytes", r.uploaded_bytes},
      {"report", reportToJson(r.report)},
      {"operator_problem", r.operator_problem},
      {"created_at_ms", std::chrono::duration_cast<std::chrono::milliseconds>(r.created_at.time_since_epoch()).count()},
      {"vertices_welded", r.vertices_welded},
      {"polygons_triangulated", r.polygons_triangulated},
      {"vertices_unreferenced", r.vertices_unreferenced}};
  return j.dump(2);
}

absl::StatusOr<MeshRecord> meshRecordFromJson(const std::string& text) {
  json j = json::parse(text, nullptr, false);
  if (j.is_discarded()) return absl::DataLossError("mesh record is not JSON");
  try {
    MeshRecord r;
    r.id = j.at("id").get<std::string>();
    r.name = j.at("name").get<std::string>();
    r.format = j.at("format").get<std::string>();
    r.num_vertices = j.at("num_vertices").get<int64_t>();
    r.num_faces = j.at("num_faces").get<int64_t>();
    r.uploaded_bytes = j.at("uploaded_bytes").get<int64_t>();
    r.report = reportFromJson(j.at("report"));
    r.operator_problem = j.at("operator_problem").get<std::string>();
    r.created_at =
        std::chrono::system_clock::time_point(std::chrono::milliseconds(j.at("created_at_ms").get<int64_t>()));
    r.vertices_welded = j.at("vertices_welded").get<int64_t>();
    r.polygons_triangulated = j.at("polygons_triangulated").get<int64_t>();
    r.vertices_unreferenced = j.at("vertices_unreferenced").get<int64_t>();
    return r;
  } catch (const json::exception& e) {
    return absl::DataLossError(absl::StrCat("mesh record: ", e.what()));
  }
}

MeshStore::MeshStore(MeshStoreOptions options) : options_(std::move(options)) {}

absl::StatusOr<std::unique_ptr<MeshStore>> MeshStore::open(MeshStoreOptions options) {
  if ((options.shared_index == nullptr) != (options.blobs == nullptr)) {
    return absl::InvalidArgumentError("mesh store: a shared index needs a blob store and the other way round");
  }
  if (options.shared_index) return std::unique_ptr<MeshStore>(new MeshStore(std::move(options)));
  if (options.directory.empty()) return absl::InvalidArgumentError("mesh store: no directory");
  std::error_code ec;
  fs::create_directories(options.directory, ec);
  if (ec) return absl::InternalError(absl::StrCat("mesh store: cannot create ", options.directory, ": ", ec.message()));
  std::unique_ptr<MeshStore> store(new MeshStore(std::move(options)));
  storage::sweepAtomicTemporaries(store->options_.directory);  // writes a killed process never finished
  for (const auto& e : fs::directory_iterator(store->options_.directory)) {
    const fs::path& p = e.path();
    if (p.extension() != ".json") continue;
    absl::StatusOr<std::string> text = readFile(p);
    absl::StatusOr<MeshRecord> r = text.ok() ? meshRecordFromJson(*text) : absl::StatusOr<MeshRecord>(text.status());
    const std::string stem = p.stem().string();
    if (!r.ok()) {
      store->quarantine(stem, std::string(r.status().message()));
    } else if (r->id != stem) {
      store->quarantine(stem, absl::StrCat("the record names id ", r->id.substr(0, 64)));
    } else if (!fs::exists(store->pathFor(r->id, ".mesh"))) {
      store->quarantine(stem, "its .mesh file is missing");
    } else {
      int64_t bytes = static_cast<int64_t>(fs::file_size(store->pathFor(r->id, ".mesh"), ec) + fs::file_size(p, ec));
      if (fs::is_directory(store->pathFor(r->id, ".uploads"), ec)) {
        storage::sweepAtomicTemporaries(store->pathFor(r->id, ".uploads"));
        for (const auto& u : fs::directory_iterator(store->pathFor(r->id, ".uploads"), ec)) {
          bytes += static_cast<int64_t>(u.file_size(ec));
        }
      }
      store->entry_bytes_[r->id] = bytes;
      store->stored_bytes_ += bytes;
      store->records_.emplace(r->id, *std::move(r));
    }
  }
  return store;
}

std::string MeshStore::meshId(const geometry::SurfaceMesh& mesh) { return cache::toHex(cache::meshDigest(mesh)); }

absl::Status MeshStore::checkId(const std::string& id) {
  if (id.empty()) return absl::InvalidArgumentError("mesh id is empty");
  if (id.size() != 64 || id.find_first_not_of("0123456789abcdef") != std::string::npos) {
    return absl::InvalidArgumentError(absl::StrCat("\"", id.substr(0, 80), "\" is not a mesh id (64 hex digits)"));
  }
  return absl::OkStatus();
}

std::string MeshStore::pathFor(const std::string& id, const char* extension) const {
  return (fs::path(options_.directory) / (id + extension)).string();
}

absl::StatusOr<MeshStore::PutResult> MeshStore::put(const geometry::LoadedMesh& loaded, const std::string& name,
                                                    const std::string& format, int64_t uploaded_bytes) {
  absl::StatusOr<PutResult> put = putMesh(loaded, name, format, uploaded_bytes);
  if (!put.ok()) return put;
  put->upload = cache::UploadMap{put->record.id, loaded.vertex_map, loaded.face_map, loaded.triangle_face, loaded.skin};
  absl::StatusOr<std::string> upload_id = putUpload(put->upload);
  if (!upload_id.ok()) return upload_id.status();
  put->upload_id = *std::move(upload_id);
  return put;
}

std::string MeshStore::uploadPath(const std::string& mesh_id, const std::string& upload_id) const {
  return (fs::path(pathFor(mesh_id, ".uploads")) / (upload_id + ".map")).string();
}

absl::StatusOr<std::string> MeshStore::putUpload(const cache::UploadMap& map) {
  const std::string encoded = cache::encodeUploadMap(map);
  const std::string id = cache::uploadId(encoded);
  if (shared()) {
    absl::StatusOr<std::string> key = options_.blobs->put("upload", encoded);
    if (!key.ok()) return key.status();
    if (absl::Status s = options_.shared_index->putUpload(map.mesh_id, id, *key, int64_t(encoded.size()),
                                                          options_.disk_budget_bytes);
        !s.ok()) {
      return s;
    }
    return id;
  }
  const std::string path = uploadPath(map.mesh_id, id);
  std::error_code ec;
  if (fs::exists(path, ec)) return id;
  // The maps count against the store's budget like the meshes: uploads of one small surface with
  // ever other unreferenced vertices must not fill the disk.
  const int64_t bytes = int64_t(encoded.size());
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (options_.disk_budget_bytes > 0 && stored_bytes_ + bytes > options_.disk_budget_bytes) {
      return absl::ResourceExhaustedError(absl::StrCat("the mesh store holds ", stored_bytes_,
                                                       " bytes of its budget of ", options_.disk_budget_bytes,
                                                       "; this upload's vertex and face maps need ", bytes,
                                                       " more: delete meshes (DeleteMesh) or raise mesh_store_bytes"));
    }
  }
  fs::create_directories(fs::path(path).parent_path(), ec);
  if (absl::Status s = storage::writeFileAtomically(path, encoded); !s.ok()) return s;
  std::lock_guard<std::mutex> lock(mutex_);
  if (auto it = entry_bytes_.find(map.mesh_id); it != entry_bytes_.end()) {
    it->second += bytes;
    stored_bytes_ += bytes;
  }
  return id;
}

absl::StatusOr<std::shared_ptr<const cache::UploadMap>> MeshStore::uploadMap(const std::string& mesh_id,
                                                                             const std::string& upload_id) {
  if (absl::Status s = checkId(mesh_id); !s.ok()) return s;
  if (upload_id.size() != 64 || upload_id.find_first_not_of("0123456789abcdef") != std::string::npos) {
    return absl::InvalidArgumentError(
        absl::StrCat("\"", upload_id.substr(0, 80), "\" is not an upload id (64 hex digits)"));
  }
  const std::string what = absl::StrCat("upload ", upload_id);
  // The blob store's copy is decoded in place; a file is read into one of its own.
  absl::StatusOr<std::shared_ptr<const std::string>> bytes;
  if (shared()) {
    bytes = options_.blobs->get("upload/" + upload_id);
  } else if (absl::StatusOr<std::string> file = readFile(uploadPath(mesh_id, upload_id)); file.ok()) {
    bytes = std::make_shared<const std::string>(*std::move(file));
  } else {
    bytes = file.status();
  }
  if (!bytes.ok()) {
    if (absl::IsDataLoss(bytes.status())) return bytes.status();
    return absl::NotFoundError(absl::StrCat("no upload ", upload_id, " of mesh ", mesh_id));
  }
  absl::StatusOr<cache::UploadMap> map = cache::decodeUploadMap(**bytes, what);
  if (!map.ok()) return map.status();
  if (map->mesh_id != mesh_id) return absl::NotFoundError(absl::StrCat("no upload ", upload_id, " of mesh ", mesh_id));
  return std::make_shared<const cache::UploadMap>(*std::move(map));
}

absl::StatusOr<MeshStore::PutResult> MeshStore::putMesh(const geometry::LoadedMesh& loaded, const std::string& name,
                                                        const std::string& format, int64_t uploaded_bytes) {
  const geometry::SurfaceMesh& m = loaded.mesh;
  const std::string id = meshId(m);
  if (shared()) {
    if (absl::StatusOr<MeshRecord> stored = record(id); stored.ok() || !absl::IsNotFound(stored.status())) {
      if (!stored.ok()) return stored.status();
      return PutResult{*std::move(stored), false, {}, {}};
    }
  } else {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = records_.find(id);
    if (it != records_.end()) return PutResult{it->second, false, {}, {}};
  }
  MeshRecord r;
  r.id = id;
  r.name = name;
  r.format = format;
  r.num_vertices = m.numVertices();
  r.num_faces = m.numFaces();
  r.uploaded_bytes = uploaded_bytes;
  r.report = geometry::validateMesh(m);
  if (!r.report.isUsable()) {
    return absl::InvalidArgumentError(r.report.num_faces == 0 ? "the mesh has no faces"
                                      : r.report.non_finite_vertices > 0
                                          ? absl::StrCat("vertex ", r.report.non_finite_vertex_list.front(),
                                                         " has a non-finite coordinate (", r.report.non_finite_vertices,
                                                         " such vertices)")
                                          : r.report.first_out_of_range);
  }
  // Finite coordinates can still overflow what is derived from them (|x| near 1e308); such a record
  // could not be stored losslessly (JSON has no infinity), so the mesh is refused here.
  if (!std::isfinite(r.report.total_area) || !r.report.bounding_box.min.allFinite() ||
      !r.report.bounding_box.max.allFinite() || !std::isfinite(r.report.bounding_box.diagonal())) {
    return absl::InvalidArgumentError(
        "the mesh's coordinates are too large: its area or bounding box is not finite in double precision "
        "(scale the mesh to a moderate size)");
  }
  const absl::Status strict = geometry::checkForOperators(r.report, geometry::OperatorMode::kStrict);
  if (!strict.ok()) r.operator_problem = std::string(strict.message());
  r.created_at = std::chrono::system_clock::now();
  r.vertices_welded = loaded.vertices_welded;
  r.polygons_triangulated = loaded.polygons_triangulated;
  r.vertices_unreferenced = loaded.vertices_unreferenced;

  const std::string data = cache::encodeStoredMesh(m), record = meshRecordToJson(r);
  const int64_t bytes = static_cast<int64_t>(data.size() + record.size());
  if (shared()) {
    absl::StatusOr<bool> inserted = putShared(r, data, record);
    if (!inserted.ok()) return inserted.status();
    if (!*inserted) return PutResult{*this->record(id), false, {}, {}};  // a concurrent identical upload won
    std::lock_guard<std::mutex> lock(mutex_);
    rememberLocked(id, std::make_shared<const geometry::SurfaceMesh>(m));
    return PutResult{r, true, {}, {}};
  }
  if (options_.disk_budget_bytes > 0) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stored_bytes_ + bytes > options_.disk_budget_bytes) {
      return absl::ResourceExhaustedError(
          absl::StrCat("the mesh store holds ", stored_bytes_, " bytes of its budget of ", options_.disk_budget_bytes,
                       "; this mesh needs ", bytes, " more: delete meshes (DeleteMesh) or raise mesh_store_bytes"));
    }
  }
  if (absl::Status s = storage::writeFileAtomically(pathFor(id, ".mesh"), data); !s.ok()) return s;
  if (absl::Status s = storage::writeFileAtomically(pathFor(id, ".json"), record); !s.ok()) return s;
  std::lock_guard<std::mutex> lock(mutex_);
  auto [it, inserted] = records_.emplace(id, r);  // a concurrent identical upload may have won
  if (inserted) {
    entry_bytes_[id] = bytes;
    stored_bytes_ += bytes;
  }
  rememberLocked(id, std::make_shared<const geometry::SurfaceMesh>(m));
  return PutResult{it->second, inserted, {}, {}};
}

absl::StatusOr<bool> MeshStore::putShared(const MeshRecord& r, const std::string& data, const std::string& record) {
  absl::StatusOr<std::string> key = options_.blobs->put("mesh", data);
  if (!key.ok()) return key.status();
  return options_.shared_index->put({r.id, record, *key, int64_t(data.size() + record.size())},
                                    options_.disk_budget_bytes);
}

absl::StatusOr<MeshRecord> MeshStore::record(const std::string& id) const {
  if (absl::Status s = checkId(id); !s.ok()) return s;
  if (shared()) {
    absl::StatusOr<cluster::SharedMeshEntry> e = options_.shared_index->get(id);
    if (!e.ok()) return e.status();
    return meshRecordFromJson(e->record);
  }
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = records_.find(id);
  if (it == records_.end()) return absl::NotFoundError(absl::StrCat("no mesh with id ", id));
  return it->second;
}

absl::StatusOr<std::shared_ptr<const geometry::SurfaceMesh>> MeshStore::mesh(const std::string& id) {
  if (absl::Status s = record(id).status(); !s.ok()) return s;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (auto it = loaded_.begin(); it != loaded_.end(); ++it) {
      if (it->first == id) {
        loaded_.splice(loaded_.begin(), loaded_, it);
        return it->second;
      }
    }
  }
  if (shared()) {
    absl::StatusOr<geometry::SurfaceMesh> m = options_.shared_index->load(id, *options_.blobs);
    if (!m.ok()) return m.status();
    auto ptr = std::make_shared<const geometry::SurfaceMesh>(*std::move(m));
    std::lock_guard<std::mutex> lock(mutex_);
    rememberLocked(id, ptr);
    return ptr;
  }
  absl::StatusOr<std::string> bytes = readFile(pathFor(id, ".mesh"));
  if (!bytes.ok()) return absl::DataLossError(absl::StrCat("mesh ", id, " lost its data file"));
  absl::StatusOr<geometry::SurfaceMesh> m = cache::decodeStoredMesh(*bytes, "mesh " + id);
  if (!m.ok()) {
    std::lock_guard<std::mutex> lock(mutex_);
    records_.erase(id);
    forgetBytesLocked(id);
    quarantine(id, std::string(m.status().message()));
    return m.status();
  }
  auto ptr = std::make_shared<const geometry::SurfaceMesh>(*std::move(m));
  std::lock_guard<std::mutex> lock(mutex_);
  rememberLocked(id, ptr);
  return ptr;
}

void MeshStore::rememberLocked(const std::string& id, std::shared_ptr<const geometry::SurfaceMesh> mesh) {
  for (auto it = loaded_.begin(); it != loaded_.end(); ++it) {
    if (it->first == id) return;
  }
  loaded_bytes_ += meshBytesInMemory(*mesh);
  loaded_.emplace_front(id, std::move(mesh));
  while (loaded_bytes_ > options_.memory_budget_bytes && loaded_.size() > 1) {
    loaded_bytes_ -= meshBytesInMemory(*loaded_.back().second);
    loaded_.pop_back();
  }
}

std::vector<MeshRecord> MeshStore::list() const {
  std::vector<MeshRecord> out;
  if (shared()) {
    absl::StatusOr<std::vector<cluster::SharedMeshEntry>> all = options_.shared_index->list(kSharedListLimit);
    if (!all.ok()) return out;
    for (const cluster::SharedMeshEntry& e : *all) {
      if (absl::StatusOr<MeshRecord> r = meshRecordFromJson(e.record); r.ok()) out.push_back(*std::move(r));
    }
    return out;
  }
  std::lock_guard<std::mutex> lock(mutex_);
  for (const auto& [id, r] : records_) out.push_back(r);
  std::stable_sort(out.begin(), out.end(), [](const MeshRecord& a, const MeshRecord& b) {
    return a.created_at != b.created_at ? a.created_at > b.created_at : a.id < b.id;
  });
  return out;
}

absl::Status MeshStore::remove(const std::string& id) {
  if (absl::Status s = checkId(id); !s.ok()) return s;
  if (shared()) {
    absl::StatusOr<cluster::SharedMeshEntry> e = options_.shared_index->remove(id);
    if (!e.ok()) return e.status();
    std::lock_guard<std::mutex> lock(mutex_);
    for (auto it = loaded_.begin(); it != loaded_.end(); ++it) {
      if (it->first == id) {
        loaded_bytes_ -= meshBytesInMemory(*it->second);
        loaded_.erase(it);
        break;
      }
    }
    for (const std::string& upload : e->upload_blobs) options_.blobs->remove(upload).IgnoreError();
    return options_.blobs->remove(e->blob);
  }
  std::lock_guard<std::mutex> lock(mutex_);
  if (records_.erase(id) == 0) return absl::NotFoundError(absl::StrCat("no mesh with id ", id));
  forgetBytesLocked(id);
  for (auto it = loaded_.begin(); it != loaded_.end(); ++it) {
    if (it->first == id) {
      loaded_bytes_ -= meshBytesInMemory(*it->second);
      loaded_.erase(it);
      break;
    }
  }
  std::error_code ec;
  fs::remove(pathFor(id, ".json"), ec);
  fs::remove(pathFor(id, ".mesh"), ec);
  fs::remove_all(pathFor(id, ".uploads"), ec);
  return absl::OkStatus();
}

void MeshStore::quarantine(const std::string& stem, const std::string& why) {
  const fs::path folder = fs::path(options_.directory) / "quarantine";
  std::error_code ec;
  fs::create_directories(folder, ec);
  for (const char* extension : {".json", ".mesh"}) {
    const fs::path from = pathFor(stem, extension);
    if (fs::exists(from, ec)) fs::rename(from, folder / from.filename(), ec);
  }
  ++quarantined_;
  std::cerr << "mesh store: moved " << stem.substr(0, 80) << " to " << folder.string() << ": " << why.substr(0, 300)
            << "\n";
}

void MeshStore::forgetBytesLocked(const std::string& id) {
  auto it = entry_bytes_.find(id);
  if (it == entry_bytes_.end()) return;
  stored_bytes_ -= it->second;
  entry_bytes_.erase(it);
}

int64_t MeshStore::storedBytes() const {
  if (shared()) {
    absl::StatusOr<std::pair<int64_t, int64_t>> t = options_.shared_index->totals();
    return t.ok() ? t->second : 0;
  }
  std::lock_guard<std::mutex> lock(mutex_);
  return stored_bytes_;
}

int64_t MeshStore::quarantined() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return quarantined_;
}

int64_t MeshStore::size() const {
  if (shared()) {
    absl::StatusOr<std::pair<int64_t, int64_t>> t = options_.shared_index->totals();
    return t.ok() ? t->first : 0;
  }
  std::lock_guard<std::mutex> lock(mutex_);
  return int64_t(records_.size());
}

}  // namespace meshattn::server
