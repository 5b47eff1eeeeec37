// Re-triangulations of a source surface with exact ground truth: every vertex of the new mesh
// carries the point of the source surface it lies on (a face and barycentric coordinates), so
// signals and correspondences transfer exactly.
//
// - subdivide: 1-to-4 midpoint subdivision (new vertices at edge midpoints, on the surface);
// - splitFaces: 1-to-3 splits at face barycentres of chosen faces (no T-junctions);
// - coarsen: quadric decimation by halfedge collapses (OpenMesh's decimater), so every kept
//   vertex is a source vertex;
// - variableDensity: one half (by the first principal axis) coarsened, the other split;
// - randomRemesh: random interior edge flips (vertices stay source vertices) plus random splits;
// - isotropicRemesh: an independent re-meshing (Botsch and Kobbelt's incremental isotropic
//   remeshing: split, collapse, flip to even valences, tangential smoothing, projection onto the
//   source), so that interior vertices are not source vertices and no face is a source face;
//   ground truth by the closest point of the source surface near each vertex's own source face
//   (SurfaceProjection::projectNear), never on another part that passes closer;
// - removePatches: random geodesic-ball patches removed up to a fraction of the faces, the
//   largest remaining component kept (partial shapes with whole regions missing);
// - removeRandomFaces: a uniform random sample of the faces removed, the largest remaining
//   component (by shared vertices) kept (the paper's partial shapes: many small holes).
// All are deterministic from their seed. Inputs must be edge-manifold (coarsen, flips).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "absl/status/statusor.h"
#include "worker/geometry/surface_mesh.h"

namespace meshattn::train {

// A point of the source surface.
struct SurfacePoint {
  int32_t face = -1;
  Eigen::Vector3d barycentric = Eigen::Vector3d::Zero();  // sums to 1, non-negative
};

struct Retriangulation {
  geometry::SurfaceMesh mesh;
  std::vector<SurfacePoint> source;  // one per vertex of `mesh`
};

// The faces around each vertex of `mesh` (#V lists, faces in increasing order).
std::vector<std::vector<int32_t>> vertexFaces(const geometry::SurfaceMesh& mesh);
// The position of a surface point on `source`.
Eigen::RowVector3d evaluate(const geometry::SurfaceMesh& source, const SurfacePoint& p);
// The vertex of `source` nearest to p in its face (the corner of largest barycentric weight): the
// source vertex itself for the points of vertices that kept their place (coarsen, removePatches).
int32_t nearestSourceVertex(const geometry::SurfaceMesh& source, const SurfacePoint& p);
// Interpolates per-vertex values (#V_source x C) at the new vertices (#V_new x C).
Eigen::MatrixXd transfer(const geometry::SurfaceMesh& source, const Retriangulation& r, const Eigen::MatrixXd& values);

// The identity re-triangulation (each vertex on one of its faces), the start of every chain.
Retriangulation identity(const geometry::SurfaceMesh& source);

Retriangulation subdivide(const geometry::SurfaceMesh& source, const Retriangulation& current);
Retriangulation splitFaces(const geometry::SurfaceMesh& source, const Retriangulation& current,
                           const std::vector<char>& split_face);
// Keeps about `keep_fraction` of the vertices; `locked` (optional, #V) vertices are never removed.
absl::StatusOr<Retriangulation> coarsen(const geometry::SurfaceMesh& source, const Retriangulation& current,
                                        double keep_fraction, const std::vector<char>& locked = {});

absl::StatusOr<Retriangulation> coarsened(const geometry::SurfaceMesh& source, double keep_fraction = 0.5);
Retriangulation subdivided(const geometry::SurfaceMesh& source);
absl::StatusOr<Retriangulation> variableDensity(const geometry::SurfaceMesh& source);
Retriangulation randomRemesh(const geometry::SurfaceMesh& source, uint64_t seed, double flip_fraction = 0.3,
                             double split_fraction = 0.2);
struct IsotropicRemeshOptions {
  double edge_length_factor = 1.0;  // target edge length over the source's mean edge length
  int iterations = 5;               // rounds of split, collapse, flip, smooth and project
};
// Boundary vertices do not move and are never collapsed (the source's stay source vertices);
// long boundary edges are split at their midpoints. INVALID_ARGUMENT on a mesh that is not
// edge-manifold or an options value out of range.
absl::StatusOr<Retriangulation> isotropicRemesh(const geometry::SurfaceMesh& source,
                                                const IsotropicRemeshOptions& options = {});
Retriangulation removePatches(const geometry::SurfaceMesh& source, double remove_fraction, uint64_t seed);
// Removes round(remove_fraction * #F) faces drawn uniformly without replacement, then keeps the
// largest component of the rest. Faces that only share a vertex stay connected, so the result
// may have non-manifold vertices (as a scan with dropouts does), but no non-manifold edges.
// Throws std::invalid_argument unless remove_fraction is in [0, 1).
Retriangulation removeRandomFaces(const geometry::SurfaceMesh& source, double remove_fraction, uint64_t seed);

}  // namespace meshattn::train
