// The maps of one upload onto its stored mesh: which stored vertex and triangle each vertex and
// face of the caller's file (or RAW arrays) became. Meshes are content addressed, so two uploads
// of one surface share the mesh but not necessarily the maps; each upload's maps are kept with
// the mesh under an upload id (the hex SHA-256 of their encoding) and deleted with it. Stored as
// checksummed (checksummed_file.h) bytes
//   "MAUPLD02" | mesh id (64 hex) | vertex_map | face_map | triangle_face |
//   #joint names u64 | each name: length u64, bytes | joints (#uploaded V*4 int32) | weights (#uploaded V*4 float32)
// where each map is: count u64 | form u8 (0: the identity 0..count-1, nothing follows; 1: int32
// values; 2: int64 values), so the common upload that keeps every vertex and face in place costs
// a few bytes. The skin part is empty unless a glTF upload asked to keep its skin. The same bytes
// name the same maps on every machine.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"
#include "worker/geometry/mesh_parsers.h"

namespace meshattn::cache {

struct UploadMap {
  std::string mesh_id;
  std::vector<int64_t> vertex_map;     // uploaded vertex -> stored row, -1 when dropped (welded ones share)
  std::vector<int64_t> face_map;       // uploaded face -> its first stored triangle, -1 when dropped
  std::vector<int64_t> triangle_face;  // stored triangle -> the uploaded face it comes from
  geometry::VertexSkin skin = {};      // per uploaded vertex (glTF uploads that kept it)

  // For each stored vertex, the first uploaded vertex that became it (#stored V = `stored_vertices`).
  std::vector<int64_t> firstUploadedVertex(int64_t stored_vertices) const;
};

std::string encodeUploadMap(const UploadMap& map);
// DATA_LOSS naming `what` for bytes that are damaged or not an upload map.
absl::StatusOr<UploadMap> decodeUploadMap(std::string_view bytes, std::string_view what);
// The id of encoded maps: the hex SHA-256 of the bytes.
std::string uploadId(std::string_view encoded);

}  // namespace meshattn::cache
