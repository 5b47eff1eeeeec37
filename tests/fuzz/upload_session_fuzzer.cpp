// libFuzzer target for an upload session as the gRPC handler drives it: the first bytes choose
// the format, welding, the declared total and (for RAW) the counts; the rest arrives in chunks
// whose sizes the input also chooses. Every outcome must be a status; a finished mesh must be
// consistent.
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string_view>

#include "server/upload_session.h"

namespace {

// Reads a little-endian value from the front of the input, or zero when it is exhausted.
template <typename T>
T take(const uint8_t*& data, size_t& size) {
  T v{};
  const size_t n = std::min(sizeof(T), size);
  std::memcpy(&v, data, n);
  data += n;
  size -= n;
  return v;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace meshattn::server;
  UploadLimits limits;
  limits.max_chunk_bytes = 4096;
  limits.max_upload_bytes = 1 << 20;
  limits.mesh.max_vertices = 100'000;
  limits.mesh.max_faces = 200'000;
  UploadSession session(limits);
  UploadSpec spec;
  const uint8_t flags = take<uint8_t>(data, size);
  spec.format = static_cast<UploadFormat>(flags % 5);
  spec.weld = (flags & 8) != 0;
  spec.weld_tolerance = (flags & 16) ? 1e-4 : 0.0;
  spec.total_bytes = (flags & 32) ? take<uint16_t>(data, size) : 0;
  spec.raw_vertex_count = take<uint16_t>(data, size);
  spec.raw_face_count = take<uint16_t>(data, size);
  spec.name = "fuzz";
  if (!session.begin(spec).ok()) return 0;
  while (size > 0) {
    const size_t n = std::min<size_t>(size, 1 + take<uint8_t>(data, size) * 32);
    if (!session.append(std::string_view(reinterpret_cast<const char*>(data), n)).ok()) return 0;
    data += n;
    size -= n;
  }
  absl::StatusOr<meshattn::geometry::LoadedMesh> mesh = session.finish();
  if (mesh.ok() && static_cast<int64_t>(mesh->source_vertex.size()) != mesh->mesh.numVertices()) std::abort();
  return 0;
}
