// libFuzzer target for one upload format's whole read path (parser, then welding and clean-up), as
// readMeshFromBytes runs it for an upload. Built by scripts/fuzz with
// -DMESHATTN_FUZZ_FORMAT=kObj|kPly|kOff|kStl|kGltf|kGlb; small limits keep each input fast, so a slow input
// is a finding of -timeout, not of its size.
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "worker/geometry/mesh_io.h"

#ifndef MESHATTN_FUZZ_FORMAT
#error "define MESHATTN_FUZZ_FORMAT (kObj, kPly, kOff, kStl, kGltf or kGlb)"
#endif

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace meshattn::geometry;
  MeshReadOptions options;
  options.format = MeshFormat::MESHATTN_FUZZ_FORMAT;
  options.limits.max_vertices = 100'000;
  options.limits.max_faces = 200'000;
  options.weld = size > 0 && (data[0] & 1) != 0;  // welding too, from one bit of the input
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  absl::StatusOr<LoadedMesh> mesh = readMeshFromBytes(bytes, options);
  if (mesh.ok()) {
    // What a successful read promises: indices in range, maps consistent.
    const int64_t nv = mesh->mesh.numVertices();
    for (int64_t k = 0; k < mesh->mesh.F.size(); ++k) {
      if (mesh->mesh.F.data()[k] < 0 || mesh->mesh.F.data()[k] >= nv) std::abort();
    }
    if (static_cast<int64_t>(mesh->source_vertex.size()) != nv) std::abort();
    // The upload's maps: every kept vertex and triangle points inside the stored mesh and back.
    for (int64_t row : mesh->vertex_map)
      if (row < -1 || row >= nv) std::abort();
    if (static_cast<int64_t>(mesh->triangle_face.size()) != mesh->mesh.numFaces()) std::abort();
    for (size_t t = 0; t < mesh->triangle_face.size(); ++t) {
      const int64_t f = mesh->triangle_face[t];
      if (f < 0 || f >= static_cast<int64_t>(mesh->face_map.size()) || mesh->face_map[f] < 0 ||
          mesh->face_map[f] > static_cast<int64_t>(t))
        std::abort();
    }
  } else if (mesh.status().code() != absl::StatusCode::kInvalidArgument &&
             mesh.status().code() != absl::StatusCode::kResourceExhausted) {
    std::abort();  // parsers report bad input as INVALID_ARGUMENT, nothing else
  }
  return 0;
}
