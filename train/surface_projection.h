// SurfaceProjection: the closest point of a triangle mesh to a query point, as a face and
// barycentric coordinates, through a bounding-volume hierarchy over the faces (Eigen's KdBVH), so
// a query costs about log #F triangle tests; or the closest point among the faces near a known
// face, for a point that moved a little along the surface (a re-mesher's vertex), which cannot
// jump to another part of the surface that happens to pass closer (a finger onto its neighbour).
// Built once per surface and reused for many queries.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <memory>
#include <vector>

#include "train/retriangulation.h"
#include "worker/geometry/surface_mesh.h"

namespace meshattn::train {

// The point of triangle (a, b, c) closest to p, as barycentric weights of a, b, c (non-negative,
// summing to 1). Degenerate triangles give the closest point of their longest edge.
Eigen::Vector3d closestOnTriangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                  const Eigen::Vector3d& c);

class SurfaceProjection {
 public:
  // `surface` must outlive the projection. Throws std::invalid_argument on a mesh without faces.
  explicit SurfaceProjection(const geometry::SurfaceMesh& surface);
  ~SurfaceProjection();

  struct Hit {
    SurfacePoint point;           // on `surface`
    Eigen::Vector3d position;     // evaluate(surface, point)
    double squared_distance = 0;  // from the query
  };
  Hit project(const Eigen::Vector3d& query) const;
  // The closest point among the faces within `rings` vertex rings of `face` (rings 0: the face).
  Hit projectNear(const Eigen::Vector3d& query, int32_t face, int rings) const;

 private:
  struct Tree;
  const geometry::SurfaceMesh& surface_;
  std::unique_ptr<Tree> tree_;
  std::vector<std::vector<int32_t>> vertex_faces_;  // #V: the faces around each vertex
};

}  // namespace meshattn::train
