// Mesh parsers: the bytes of one OBJ, PLY (ASCII, binary little- or big-endian), OFF (also COFF,
// NOFF, headerless and binary OFF) or STL (ASCII or binary) file in, a checked polygon soup out.
//
// They are written for hostile input (uploads from any client):
// - every count and list length is checked against the limits and against the bytes actually
//   present before anything is allocated, so a 45-byte file cannot ask for 4 GiB;
// - time is linear in the input: one pass, no backtracking, no per-element allocation;
// - they never touch the file system (OBJ's `mtllib` and every other reference is ignored);
// - they keep no global state and take no lock, so uploads parse concurrently;
// - every error is an absl::Status (INVALID_ARGUMENT, or what the check point returns) whose
//   message names the element, is at most a few hundred bytes and is printable ASCII; nothing is
//   printed.
// Polygons are fan-triangulated. Indices are checked against the vertex count.
#pragma once

#include <cstdint>
#include <functional>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"

namespace meshattn::geometry {

// Limits that protect the service from oversized uploads; exceeding one is INVALID_ARGUMENT
// (RESOURCE_EXHAUSTED for bytes).
struct MeshLimits {
  int64_t max_vertices = 5'000'000;      // vertices in the file, before welding
  int64_t max_faces = 10'000'000;        // triangles after fan triangulation
  int64_t max_bytes = int64_t{1} << 30;  // size of the file or byte buffer
};

// Called every few tens of thousands of elements; a non-OK status stops the parse and is returned
// as it is (an upload passes one that reports cancellation and the deadline). May be empty.
using CheckPoint = std::function<absl::Status()>;

// Skinning weights of a glTF upload: up to four joints per vertex of the file.
struct VertexSkin {
  std::vector<std::string> joint_names;  // the skins' joint nodes (their names, or "node <k>")
  std::vector<int32_t> joints;           // #V*4 indices into joint_names, -1 for an unused slot
  std::vector<float> weights;            // #V*4, each vertex's summing to 1 (0 for a vertex without skin)
  bool empty() const { return joint_names.empty(); }
};

// A polygon soup as the file has it, polygons fan-triangulated.
struct MeshSoup {
  std::vector<double> positions;       // #V*3: x0 y0 z0 x1 ...
  std::vector<int64_t> triangles;      // #F*3, each index in [0, #V)
  std::vector<int64_t> triangle_face;  // #F: the face of the file each triangle comes from
  int64_t file_faces = 0;              // faces in the file (polygons count once)
  int64_t polygons_triangulated = 0;   // faces with more than 3 corners
  VertexSkin skin;                     // glTF with keep_skin only
};

absl::StatusOr<MeshSoup> parseObj(std::string_view bytes, const MeshLimits& limits, const CheckPoint& check = {});
absl::StatusOr<MeshSoup> parsePly(std::string_view bytes, const MeshLimits& limits, const CheckPoint& check = {});
absl::StatusOr<MeshSoup> parseOff(std::string_view bytes, const MeshLimits& limits, const CheckPoint& check = {});
absl::StatusOr<MeshSoup> parseStl(std::string_view bytes, const MeshLimits& limits, const CheckPoint& check = {});
// glTF 2.0, as JSON (`binary` false; buffers as data URIs) or GLB (`binary` true): every triangle
// primitive of the default scene with its node transforms applied; no external URI is read and no
// image decoded (worker/geometry/gltf_parser.cpp). Each triangle is a face of the file. With
// `keep_skin`, the JOINTS_0 / WEIGHTS_0 of skinned primitives go to MeshSoup::skin.
absl::StatusOr<MeshSoup> parseGltf(std::string_view bytes, bool binary, const MeshLimits& limits,
                                   const CheckPoint& check = {}, bool keep_skin = false);

// At most `max_chars` of `text` as printable ASCII, in double quotes, for quoting input in an
// error message: other bytes become '?', a longer text ends in "...".
std::string quoteInput(std::string_view text, size_t max_chars = 60);

}  // namespace meshattn::geometry
