#include "worker/geometry/mesh_validation.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <sstream>
#include <tuple>

#include "absl/strings/str_cat.h"
#include "worker/geometry/connected_components.h"

namespace meshattn::geometry {
namespace {

void note(std::vector<int64_t>& list, int64_t element, const ValidationOptions& options) {
  if (static_cast<int>(list.size()) < options.max_listed) list.push_back(element);
}

std::string listed(const std::vector<int64_t>& list, int64_t count) {
  std::string s;
  for (size_t i = 0; i < list.size(); ++i) absl::StrAppend(&s, i ? ", " : "", list[i]);
  if (count > static_cast<int64_t>(list.size())) absl::StrAppend(&s, ", ...");
  return s;
}

// Half-edges (min, max, face, corner, forward) sorted by edge: groups give edge face counts.
struct HalfEdge {
  int32_t lo, hi;
  int64_t face;
  int8_t corner;  // corner of `face` at which the half-edge starts
  bool forward;   // traversed lo -> hi
};

void checkVertices(const SurfaceMesh& mesh, const ValidationOptions& options, ValidationReport& r) {
  for (int64_t v = 0; v < mesh.numVertices(); ++v) {
    if (!mesh.V.row(v).allFinite()) {
      ++r.non_finite_vertices;
      note(r.non_finite_vertex_list, v, options);
    }
  }
  r.bounding_box = boundingBox(mesh.V);
}

// Index, area and shape checks per face. Returns which faces can enter the topology pass (indices
// in range and distinct) and marks the vertices they reference.
std::vector<char> checkFaces(const SurfaceMesh& mesh, const ValidationOptions& options, ValidationReport& r,
                             std::vector<char>& referenced) {
  const int64_t nv = mesh.numVertices(), nf = mesh.numFaces();
  const double diag = r.non_finite_vertices ? 0.0 : r.bounding_box.diagonal();
  std::vector<char> valid(nf, 1);
  for (int64_t f = 0; f < nf; ++f) {
    const int32_t a = mesh.F(f, 0), b = mesh.F(f, 1), c = mesh.F(f, 2);
    for (int k = 0; k < 3; ++k) {
      const int32_t idx = mesh.F(f, k);
      if (idx < 0 || idx >= nv) {
        if (r.out_of_range_faces == 0) {
          r.first_out_of_range =
              absl::StrCat("face ", f, " references vertex ", idx, " but the mesh has ", nv, " vertices");
        }
        ++r.out_of_range_faces;
        note(r.out_of_range_face_list, f, options);
        valid[f] = 0;
        break;
      }
    }
    if (!valid[f]) continue;
    if (a == b || b == c || a == c) {
      ++r.repeated_index_faces;
      note(r.repeated_index_face_list, f, options);
      valid[f] = 0;
      continue;
    }
    for (int k = 0; k < 3; ++k) referenced[mesh.F(f, k)] = 1;
    if (r.non_finite_vertices) continue;
    const Eigen::RowVector3d p0 = mesh.V.row(a), p1 = mesh.V.row(b), p2 = mesh.V.row(c);
    const double area = 0.5 * (p1 - p0).cross(p2 - p0).norm();
    const double sq = (p1 - p0).squaredNorm() + (p2 - p1).squaredNorm() + (p0 - p2).squaredNorm();
    r.total_area += area;
    const double quality = sq > 0 ? 4.0 * std::sqrt(3.0) * area / sq : 0.0;
    r.min_face_quality = std::min(r.min_face_quality, quality);
    if (area <= options.zero_area_relative * diag * diag) {
      ++r.zero_area_faces;
      note(r.zero_area_face_list, f, options);
    } else if (quality < options.needle_quality) {
      ++r.needle_faces;
      note(r.needle_face_list, f, options);
    }
  }
  if (nf == 0) r.min_face_quality = 0.0;
  for (int64_t v = 0; v < nv; ++v) r.unreferenced_vertices += referenced[v] ? 0 : 1;
  return valid;
}

std::vector<HalfEdge> sortedHalfEdges(const SurfaceMesh& mesh, const std::vector<char>& valid) {
  std::vector<HalfEdge> half;
  half.reserve(static_cast<size_t>(3 * mesh.numFaces()));
  for (int64_t f = 0; f < mesh.numFaces(); ++f) {
    if (!valid[f]) continue;
    for (int k = 0; k < 3; ++k) {
      const int32_t u = mesh.F(f, k), w = mesh.F(f, (k + 1) % 3);
      half.push_back({std::min(u, w), std::max(u, w), f, static_cast<int8_t>(k), u < w});
    }
  }
  std::sort(half.begin(), half.end(), [](const HalfEdge& x, const HalfEdge& y) {
    return std::tie(x.lo, x.hi, x.face) < std::tie(y.lo, y.hi, y.face);
  });
  return half;
}

// Edges, boundary edges and loops, orientation, non-manifold edges and vertices. Corner sets: two
// corners at one vertex are joined when their faces share a manifold edge through it; a vertex
// whose corners form more than one set is a non-manifold (bow-tie) vertex.
void checkEdges(const SurfaceMesh& mesh, const std::vector<char>& valid, const ValidationOptions& options,
                ValidationReport& r) {
  const int64_t nv = mesh.numVertices(), nf = mesh.numFaces();
  const std::vector<HalfEdge> half = sortedHalfEdges(mesh, valid);
  DisjointSets corners(3 * nf);
  DisjointSets boundary(nv);
  std::vector<char> on_boundary(nv, 0);
  auto corner_at = [&](const HalfEdge& h, int32_t vertex) {  // the corner of h's face at `vertex`
    for (int k = 0; k < 3; ++k)
      if (mesh.F(h.face, k) == vertex) return 3 * h.face + k;
    return int64_t{-1};
  };
  for (size_t i = 0; i < half.size();) {
    size_t j = i;
    while (j < half.size() && half[j].lo == half[i].lo && half[j].hi == half[i].hi) ++j;
    const size_t count = j - i;
    ++r.num_edges;
    if (count == 1) {
      ++r.boundary_edges;
      boundary.unite(half[i].lo, half[i].hi);
      on_boundary[half[i].lo] = on_boundary[half[i].hi] = 1;
    } else if (count == 2) {
      const HalfEdge& x = half[i];
      const HalfEdge& y = half[i + 1];
      if (x.forward == y.forward) ++r.inconsistently_oriented_edges;
      corners.unite(corner_at(x, x.lo), corner_at(y, x.lo));
      corners.unite(corner_at(x, x.hi), corner_at(y, x.hi));
    } else {
      ++r.non_manifold_edges;
      if (static_cast<int>(r.non_manifold_edge_list.size()) < options.max_listed) {
        r.non_manifold_edge_list.emplace_back(half[i].lo, half[i].hi);
      }
    }
    i = j;
  }
  std::vector<int64_t> first_root(nv, -1);
  std::vector<char> flagged(nv, 0);
  for (int64_t f = 0; f < nf; ++f) {
    if (!valid[f]) continue;
    for (int k = 0; k < 3; ++k) {
      const int32_t v = mesh.F(f, k);
      const int64_t root = corners.find(3 * f + k);
      if (first_root[v] < 0) {
        first_root[v] = root;
      } else if (first_root[v] != root && !flagged[v]) {
        flagged[v] = 1;
        ++r.non_manifold_vertices;
        note(r.non_manifold_vertex_list, v, options);
      }
    }
  }
  std::vector<char> seen_root(nv, 0);
  for (int64_t v = 0; v < nv; ++v) {
    if (!on_boundary[v]) continue;
    const int64_t root = boundary.find(v);
    if (!seen_root[root]) {
      seen_root[root] = 1;
      ++r.boundary_loops;
    }
  }
}

// Faces with the same sorted vertex triple.
int64_t duplicateFaces(const SurfaceMesh& mesh, const std::vector<char>& valid) {
  std::vector<std::array<int32_t, 3>> keys;
  keys.reserve(static_cast<size_t>(mesh.numFaces()));
  for (int64_t f = 0; f < mesh.numFaces(); ++f) {
    if (!valid[f]) continue;
    std::array<int32_t, 3> t{mesh.F(f, 0), mesh.F(f, 1), mesh.F(f, 2)};
    std::sort(t.begin(), t.end());
    keys.push_back(t);
  }
  std::sort(keys.begin(), keys.end());
  int64_t duplicates = 0;
  for (size_t i = 1; i < keys.size(); ++i) duplicates += keys[i] == keys[i - 1] ? 1 : 0;
  return duplicates;
}

// Components of the valid faces, the Euler characteristic and, for a closed or bounded oriented
// manifold, the genus.
void checkTopology(const SurfaceMesh& mesh, const std::vector<char>& valid, const std::vector<char>& referenced,
                   ValidationReport& r) {
  const int64_t nv = mesh.numVertices();
  DisjointSets comps(nv);
  int64_t valid_faces = 0;
  for (int64_t f = 0; f < mesh.numFaces(); ++f) {
    if (!valid[f]) continue;
    ++valid_faces;
    comps.unite(mesh.F(f, 0), mesh.F(f, 1));
    comps.unite(mesh.F(f, 0), mesh.F(f, 2));
  }
  int64_t referenced_count = 0;
  std::vector<char> seen(nv, 0);
  for (int64_t v = 0; v < nv; ++v) {
    if (!referenced[v]) continue;
    ++referenced_count;
    const int64_t root = comps.find(v);
    if (!seen[root]) {
      seen[root] = 1;
      ++r.connected_components;
    }
  }
  r.euler_characteristic = referenced_count - r.num_edges + valid_faces;
  if (r.isManifold() && r.isOriented() && r.repeated_index_faces == 0 && r.out_of_range_faces == 0 &&
      r.connected_components > 0) {
    // chi = sum over components (2 - 2 g_c - b_c)  =>  sum g_c = (2C - b - chi) / 2
    const int64_t twice = 2 * r.connected_components - r.boundary_loops - r.euler_characteristic;
    if (twice >= 0 && twice % 2 == 0) r.genus = twice / 2;
  }
}

}  // namespace

ValidationReport validateMesh(const SurfaceMesh& mesh, const ValidationOptions& options) {
  ValidationReport r;
  r.num_vertices = mesh.numVertices();
  r.num_faces = mesh.numFaces();
  checkVertices(mesh, options, r);
  std::vector<char> referenced(mesh.numVertices(), 0);
  const std::vector<char> valid = checkFaces(mesh, options, r, referenced);
  checkEdges(mesh, valid, options, r);
  r.duplicate_faces = duplicateFaces(mesh, valid);
  checkTopology(mesh, valid, referenced, r);
  return r;
}

std::string ValidationReport::summary() const {
  std::ostringstream s;
  s << num_vertices << " vertices, " << num_faces << " faces, " << num_edges << " edges, " << connected_components
    << " component(s), genus " << genus << ", area " << total_area;
  if (non_finite_vertices)
    s << "; " << non_finite_vertices << " non-finite vertices (" << listed(non_finite_vertex_list, non_finite_vertices)
      << ")";
  if (out_of_range_faces)
    s << "; " << out_of_range_faces << " faces with out-of-range indices (" << first_out_of_range << ")";
  if (repeated_index_faces)
    s << "; " << repeated_index_faces << " faces with a repeated index ("
      << listed(repeated_index_face_list, repeated_index_faces) << ")";
  if (zero_area_faces)
    s << "; " << zero_area_faces << " zero-area faces (" << listed(zero_area_face_list, zero_area_faces) << ")";
  if (needle_faces) s << "; " << needle_faces << " needle faces (" << listed(needle_face_list, needle_faces) << ")";
  if (boundary_edges) s << "; " << boundary_edges << " boundary edges in " << boundary_loops << " loop(s)";
  if (non_manifold_edges) s << "; " << non_manifold_edges << " non-manifold edges";
  if (non_manifold_vertices)
    s << "; " << non_manifold_vertices << " non-manifold vertices ("
      << listed(non_manifold_vertex_list, non_manifold_vertices) << ")";
  if (inconsistently_oriented_edges) s << "; " << inconsistently_oriented_edges << " inconsistently oriented edges";
  if (duplicate_faces) s << "; " << duplicate_faces << " duplicate faces";
  if (unreferenced_vertices) s << "; " << unreferenced_vertices << " unreferenced vertices";
  return s.str();
}

absl::Status checkForOperators(const ValidationReport& r, OperatorMode mode) {
  if (r.num_vertices == 0) return absl::InvalidArgumentError("the mesh has no vertices");
  if (r.num_faces == 0) return absl::InvalidArgumentError("the mesh has no faces");
  if (r.non_finite_vertices) {
    return absl::InvalidArgumentError(absl::StrCat("vertex ", r.non_finite_vertex_list[0],
                                                   " has a non-finite coordinate (", r.non_finite_vertices,
                                                   " such vertices)"));
  }
  if (r.out_of_range_faces) {
    return absl::InvalidArgumentError(absl::StrCat(r.first_out_of_range, " (", r.out_of_range_faces, " such faces)"));
  }
  if (r.repeated_index_faces && mode == OperatorMode::kStrict) {
    return absl::InvalidArgumentError(absl::StrCat("face ", r.repeated_index_face_list[0], " repeats a vertex index (",
                                                   r.repeated_index_faces, " such faces); robust mode drops them"));
  }
  if (r.repeated_index_faces == r.num_faces) {
    return absl::InvalidArgumentError("every face repeats a vertex index: no triangle is left");
  }
  if (r.zero_area_faces && mode == OperatorMode::kStrict) {
    return absl::InvalidArgumentError(absl::StrCat("face ", r.zero_area_face_list[0], " has zero area (",
                                                   r.zero_area_faces, " such faces); robust mode mollifies them"));
  }
  return absl::OkStatus();
}

}  // namespace meshattn::geometry
