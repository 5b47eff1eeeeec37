// Mesh I/O: OBJ, PLY (ASCII and binary), OFF (also COFF), STL (ASCII and binary), glTF 2.0 (JSON
// with embedded buffers, or GLB) and raw arrays in; OBJ and PLY (optionally with per-vertex
// scalars or colours) out.
//
// Reading goes through the hardened parsers of mesh_parsers.h (bounded, linear time, no file
// access) into a plain triangle soup (no half-edge structure), so non-manifold input is kept as it
// is and reported by mesh_validation.h instead of being dropped silently. Polygons are
// fan-triangulated. Every error is an absl::Status whose message names the file, the format and
// the offending element.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"
#include "worker/geometry/mesh_parsers.h"
#include "worker/geometry/surface_mesh.h"

namespace meshattn::geometry {

enum class MeshFormat { kAuto, kObj, kPly, kOff, kStl, kGltf, kGlb };

const char* toString(MeshFormat format);
// Parses "obj", ".PLY", "off", "stl", "gltf", "glb" (case-insensitive); INVALID_ARGUMENT otherwise.
absl::StatusOr<MeshFormat> parseMeshFormat(std::string_view name);
// The format named by a path's extension; INVALID_ARGUMENT for an unknown extension.
absl::StatusOr<MeshFormat> formatFromPath(std::string_view path);

struct MeshReadOptions {
  MeshFormat format = MeshFormat::kAuto;  // kAuto: from the path's extension
  bool weld = false;                      // merge vertices at the same position (always done for STL)
  double weld_tolerance = 0.0;            // relative to the bounding-box diagonal; 0 merges equal positions
  bool drop_unreferenced = true;          // remove vertices that no face uses
  bool keep_skin = false;                 // glTF: keep the skins' joints and weights (LoadedMesh::skin)
  MeshLimits limits;
  CheckPoint check_point;  // polled while parsing (cancellation, deadline); empty: none
};

// What the reader did on the way from the file to `mesh`.
struct LoadedMesh {
  SurfaceMesh mesh;
  // For each vertex of `mesh`, the index of the vertex in the file it comes from (#V).
  std::vector<int64_t> source_vertex;
  // For each vertex in the file, its index in `mesh`, or -1 if it was dropped (#V in the file).
  std::vector<int64_t> vertex_map;
  // For each triangle of `mesh`, the face of the file it comes from (#F; a polygon's fan shares
  // its face).
  std::vector<int64_t> triangle_face;
  // For each face of the file, the first triangle of `mesh` made from it, or -1 if every one was
  // dropped (#faces in the file; a polygon's triangles follow its first one).
  std::vector<int64_t> face_map;
  // glTF with keep_skin: joints and weights per vertex of the file (empty otherwise).
  VertexSkin skin;
  int64_t file_vertices = 0;
  int64_t polygons_triangulated = 0;    // faces with more than 3 corners, split into fans
  int64_t vertices_welded = 0;          // vertices merged into another
  int64_t faces_collapsed_by_weld = 0;  // faces that lost a corner by welding and were dropped
  int64_t vertices_unreferenced = 0;    // vertices no face uses (dropped if drop_unreferenced)
};

absl::StatusOr<LoadedMesh> readMesh(const std::string& path, const MeshReadOptions& options = {});

// The same from bytes in memory (an upload); `options.format` must not be kAuto.
absl::StatusOr<LoadedMesh> readMeshFromBytes(std::string_view bytes, const MeshReadOptions& options);

// Raw arrays: positions #V*3 (x0 y0 z0 x1 ...), triangles #F*3. Indices are checked here (out of
// range or negative: INVALID_ARGUMENT naming the face); coordinates are checked by validation.
absl::StatusOr<LoadedMesh> meshFromArrays(const std::vector<double>& positions, const std::vector<int64_t>& triangles,
                                          const MeshReadOptions& options = {});

// Applies welding and unreferenced-vertex removal to a soup whose indices are in range. Used by the
// readers; exposed for meshes built in code.
LoadedMesh cleanMesh(SurfaceMesh soup, const MeshReadOptions& options);

enum class PlyEncoding { kAscii, kBinaryLittleEndian };

struct MeshWriteOptions {
  MeshFormat format = MeshFormat::kAuto;  // kAuto: from the path's extension (OBJ or PLY)
  PlyEncoding ply_encoding = PlyEncoding::kBinaryLittleEndian;
  // Optional per-vertex scalar channels (PLY only): each #V values, written as float properties.
  std::vector<std::string> scalar_names;
  std::vector<Eigen::VectorXd> scalars;
  // Optional per-vertex colours (PLY only): #V x 3 in [0, 1], written as uchar red/green/blue.
  Eigen::MatrixX3d colors;
};

absl::Status writeMesh(const std::string& path, const SurfaceMesh& mesh, const MeshWriteOptions& options = {});
// The same into a string (used by clients that stream results).
absl::StatusOr<std::string> writeMeshToString(const SurfaceMesh& mesh, const MeshWriteOptions& options);

}  // namespace meshattn::geometry
