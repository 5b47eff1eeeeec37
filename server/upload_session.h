// UploadSession: one mesh upload, chunk by chunk, with its limits; parsing at the end.
//
// The gRPC handler feeds it the first message's metadata and then each chunk; every limit is
// checked as bytes arrive (never after buffering an oversized upload) and every error names the
// problem: "chunk 3 is 2097152 bytes; chunks are at most 1048576", "the upload exceeds the limit
// of 536870912 bytes", "metadata.format: ...".
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>

#include "absl/status/statusor.h"
#include "server/upload_budget.h"
#include "worker/geometry/mesh_io.h"

namespace meshattn::server {

enum class UploadFormat { kObj, kPly, kOff, kStl, kRaw, kGltf, kGlb };
const char* toString(UploadFormat format);

struct UploadSpec {
  UploadFormat format = UploadFormat::kObj;
  std::string name;
  bool weld = false;
  double weld_tolerance = 0.0;
  int64_t total_bytes = 0;  // 0: unknown
  int64_t raw_vertex_count = 0;
  int64_t raw_face_count = 0;
  bool keep_skin = false;  // glTF: keep the skins' joints and weights
};

struct UploadLimits {
  int64_t max_chunk_bytes = int64_t{1} << 20;     // 1 MiB per chunk
  int64_t max_upload_bytes = int64_t{512} << 20;  // whole upload
  int64_t max_name_bytes = 256;                   // metadata.name (kept with the mesh for good)
  double idle_timeout_seconds = 30.0;             // an open upload that sends nothing this long is cancelled
  geometry::MeshLimits mesh;                      // vertices and faces
};

class UploadSession {
 public:
  // `ticket` (may be null) is this upload's share of the process's UploadBudget: every chunk is
  // reserved in it before it is buffered, and it is released with the session.
  explicit UploadSession(UploadLimits limits = {}, std::unique_ptr<UploadBudget::Ticket> ticket = nullptr);

  // INVALID_ARGUMENT (with the field) for a bad spec; RESOURCE_EXHAUSTED when total_bytes is over
  // the limit.
  absl::Status begin(const UploadSpec& spec);
  absl::Status append(std::string_view chunk);
  // Parses what arrived. INVALID_ARGUMENT for an empty, truncated or malformed mesh; the status of
  // `check_point` (polled while parsing: cancellation, deadline) when it stops the parse.
  absl::StatusOr<geometry::LoadedMesh> finish(const geometry::CheckPoint& check_point = {});

  const UploadSpec& spec() const { return spec_; }
  int64_t bytesReceived() const { return int64_t(bytes_.size()); }
  int64_t chunks() const { return chunks_; }

 private:
  UploadLimits limits_;
  std::unique_ptr<UploadBudget::Ticket> ticket_;
  UploadSpec spec_;
  bool begun_ = false;
  int64_t chunks_ = 0;
  std::string bytes_;
};

}  // namespace meshattn::server
