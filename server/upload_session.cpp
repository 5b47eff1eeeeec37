#include "server/upload_session.h"

#include <cstring>
#include <vector>

#include "absl/strings/str_cat.h"
#include "worker/runtime/status_details.h"

namespace meshattn::server {

const char* toString(UploadFormat format) {
  switch (format) {
    case UploadFormat::kObj:
      return "obj";
    case UploadFormat::kPly:
      return "ply";
    case UploadFormat::kOff:
      return "off";
    case UploadFormat::kStl:
      return "stl";
    case UploadFormat::kRaw:
      return "raw";
    case UploadFormat::kGltf:
      return "gltf";
    case UploadFormat::kGlb:
      return "glb";
  }
  return "?";
}

UploadSession::UploadSession(UploadLimits limits, std::unique_ptr<UploadBudget::Ticket> ticket)
    : limits_(limits), ticket_(std::move(ticket)) {}

absl::Status UploadSession::begin(const UploadSpec& spec) {
  if (begun_) return absl::FailedPreconditionError("the upload already has its metadata");
  if (spec.total_bytes < 0) return runtime::invalidField("metadata.total_bytes", "must not be negative");
  if (spec.total_bytes > limits_.max_upload_bytes) {
    return runtime::withField(
        absl::ResourceExhaustedError(
            absl::StrCat("the upload declares ", spec.total_bytes, " bytes; the limit is ", limits_.max_upload_bytes)),
        "metadata.total_bytes");
  }
  if (int64_t(spec.name.size()) > limits_.max_name_bytes) {
    return runtime::invalidField(
        "metadata.name", absl::StrCat("is ", spec.name.size(), " bytes; names are at most ", limits_.max_name_bytes));
  }
  if (!(spec.weld_tolerance >= 0.0) || spec.weld_tolerance > 0.1) {
    return runtime::invalidField("metadata.weld_tolerance",
                                 "must be in [0, 0.1] (relative to the bounding-box diagonal)");
  }
  if (spec.format == UploadFormat::kRaw) {
    if (spec.raw_vertex_count <= 0 || spec.raw_face_count <= 0) {
      return runtime::invalidField("metadata.raw_vertex_count",
                                   "raw uploads need positive raw_vertex_count and raw_face_count");
    }
    if (spec.raw_vertex_count > limits_.mesh.max_vertices) {
      return runtime::invalidField(
          "metadata.raw_vertex_count",
          absl::StrCat(spec.raw_vertex_count, " vertices exceed the limit of ", limits_.mesh.max_vertices));
    }
    if (spec.raw_face_count > limits_.mesh.max_faces) {
      return runtime::invalidField(
          "metadata.raw_face_count",
          absl::StrCat(spec.raw_face_count, " faces exceed the limit of ", limits_.mesh.max_faces));
    }
    const int64_t need = spec.raw_vertex_count * 24 + spec.raw_face_count * 12;
    if (need > limits_.max_upload_bytes) {
      return absl::ResourceExhaustedError(
          absl::StrCat("a raw mesh of that size is ", need, " bytes; the limit is ", limits_.max_upload_bytes));
    }
  }
  spec_ = spec;
  begun_ = true;
  return absl::OkStatus();
}

absl::Status UploadSession::append(std::string_view chunk) {
  if (!begun_) {
    return runtime::invalidField("metadata", "the first message of an upload must be its metadata, not a chunk");
  }
  ++chunks_;
  if (int64_t(chunk.size()) > limits_.max_chunk_bytes) {
    return runtime::invalidField("chunk", absl::StrCat("chunk ", chunks_, " is ", chunk.size(),
                                                       " bytes; chunks are at most ", limits_.max_chunk_bytes));
  }
  if (bytesReceived() + int64_t(chunk.size()) > limits_.max_upload_bytes) {
    return absl::ResourceExhaustedError(
        absl::StrCat("the upload exceeds the limit of ", limits_.max_upload_bytes, " bytes"));
  }
  if (spec_.total_bytes > 0 && bytesReceived() + int64_t(chunk.size()) > spec_.total_bytes) {
    return runtime::invalidField("chunk",
                                 absl::StrCat("more bytes arrived than the declared total_bytes ", spec_.total_bytes));
  }
  if (ticket_) {
    if (absl::Status s = ticket_->reserve(int64_t(chunk.size())); !s.ok()) return s;
  }
  bytes_.append(chunk);
  return absl::OkStatus();
}

absl::StatusOr<geometry::LoadedMesh> UploadSession::finish(const geometry::CheckPoint& check_point) {
  if (!begun_) return runtime::invalidField("metadata", "the upload sent no metadata");
  if (bytes_.empty()) return runtime::invalidField("chunk", "the upload sent no bytes");
  if (spec_.total_bytes > 0 && bytesReceived() != spec_.total_bytes) {
    return runtime::invalidField("chunk", absl::StrCat("the upload is truncated: ", bytesReceived(),
                                                       " of the declared ", spec_.total_bytes, " bytes arrived"));
  }
  geometry::MeshReadOptions o;
  o.weld = spec_.weld;
  o.weld_tolerance = spec_.weld_tolerance;
  o.keep_skin = spec_.keep_skin;
  o.limits = limits_.mesh;
  o.limits.max_bytes = limits_.max_upload_bytes;
  o.check_point = check_point;
  absl::StatusOr<geometry::LoadedMesh> m;
  if (spec_.format == UploadFormat::kRaw) {
    const int64_t nv = spec_.raw_vertex_count, nf = spec_.raw_face_count;
    const int64_t need = nv * 24 + nf * 12;
    if (bytesReceived() != need) {
      return runtime::invalidField(
          "chunk", absl::StrCat("a raw mesh of ", nv, " vertices and ", nf, " faces is ", need,
                                " bytes (float64 positions, int32 indices); ", bytesReceived(), " arrived"));
    }
    std::vector<double> positions(size_t(nv) * 3);
    std::memcpy(positions.data(), bytes_.data(), positions.size() * 8);
    std::vector<int64_t> triangles(size_t(nf) * 3);
    const char* p = bytes_.data() + nv * 24;
    for (size_t i = 0; i < triangles.size(); ++i) {
      int32_t v;
      std::memcpy(&v, p + 4 * i, 4);
      triangles[i] = v;
    }
    m = geometry::meshFromArrays(positions, triangles, o);
  } else {
    o.format = spec_.format == UploadFormat::kObj    ? geometry::MeshFormat::kObj
               : spec_.format == UploadFormat::kPly  ? geometry::MeshFormat::kPly
               : spec_.format == UploadFormat::kOff  ? geometry::MeshFormat::kOff
               : spec_.format == UploadFormat::kGltf ? geometry::MeshFormat::kGltf
               : spec_.format == UploadFormat::kGlb  ? geometry::MeshFormat::kGlb
                                                     : geometry::MeshFormat::kStl;
    m = geometry::readMeshFromBytes(bytes_, o);
  }
  std::string().swap(bytes_);  // the bytes are not needed any more
  return m;
}

}  // namespace meshattn::server
