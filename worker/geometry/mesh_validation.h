// Mesh validation: one pass over a triangle soup that reports everything the operators care about.
//
// The report is a plain struct: counts of each defect plus the first few offending elements, so a
// message can name them ("face 1203 references vertex 99999 but the mesh has 5000 vertices").
// `checkForOperators` turns a report into the error the operators would otherwise hit later.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "worker/geometry/surface_mesh.h"

namespace meshattn::geometry {

struct ValidationOptions {
  // A face is zero-area when its area is at most this times the squared bounding-box diagonal.
  double zero_area_relative = 1e-14;
  // A face is a needle when its quality 4*sqrt(3)*A / (l0^2 + l1^2 + l2^2) (1 for equilateral, 0
  // for degenerate) is below this and it is not zero-area.
  double needle_quality = 1e-3;
  // How many offending elements of each kind are listed (all are counted).
  int max_listed = 10;
};

struct ValidationReport {
  int64_t num_vertices = 0;
  int64_t num_faces = 0;
  int64_t num_edges = 0;  // distinct undirected edges of valid faces

  // Elements that make a mesh unusable.
  int64_t non_finite_vertices = 0;
  std::vector<int64_t> non_finite_vertex_list;
  int64_t out_of_range_faces = 0;  // faces with an index < 0 or >= #V
  std::vector<int64_t> out_of_range_face_list;
  std::string first_out_of_range;    // "face 1203 references vertex 99999 but the mesh has 5000 vertices"
  int64_t repeated_index_faces = 0;  // faces like (4, 4, 7)
  std::vector<int64_t> repeated_index_face_list;

  // Geometric quality.
  int64_t zero_area_faces = 0;
  std::vector<int64_t> zero_area_face_list;
  int64_t needle_faces = 0;
  std::vector<int64_t> needle_face_list;
  double min_face_quality = 1.0;

  // Topology.
  int64_t boundary_edges = 0;
  int64_t boundary_loops = 0;
  int64_t non_manifold_edges = 0;  // edges with more than two faces
  std::vector<std::pair<int32_t, int32_t>> non_manifold_edge_list;
  int64_t non_manifold_vertices = 0;  // vertices whose faces form more than one fan
  std::vector<int64_t> non_manifold_vertex_list;
  int64_t inconsistently_oriented_edges = 0;  // interior edges traversed twice in one direction
  int64_t duplicate_faces = 0;                // same vertex set as an earlier face
  int64_t unreferenced_vertices = 0;
  int64_t connected_components = 0;  // of the faces (unreferenced vertices not counted)
  int64_t euler_characteristic = 0;  // V - E + F over referenced vertices
  // Genus of an orientable edge-manifold mesh, summed over components; -1 when not defined.
  int64_t genus = -1;

  BoundingBox bounding_box;
  double total_area = 0.0;

  bool isManifold() const { return non_manifold_edges == 0 && non_manifold_vertices == 0; }
  bool isOriented() const { return inconsistently_oriented_edges == 0; }
  bool isClosed() const { return boundary_edges == 0; }
  // Usable at all: finite coordinates, indices in range, at least one face.
  bool isUsable() const { return num_faces > 0 && non_finite_vertices == 0 && out_of_range_faces == 0; }
  // One line per finding, for logs and CLIs.
  std::string summary() const;
};

ValidationReport validateMesh(const SurfaceMesh& mesh, const ValidationOptions& options = {});

enum class OperatorMode {
  kStrict,  // refuse degenerate faces, name the first one
  kRobust,  // intrinsic mollification; degenerate and needle faces give finite PSD operators
};

// OK if operators can be computed from this mesh in `mode`; otherwise INVALID_ARGUMENT naming the
// first offending element and, where robust mode would help, saying so.
absl::Status checkForOperators(const ValidationReport& report, OperatorMode mode);

}  // namespace meshattn::geometry
