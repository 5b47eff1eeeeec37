// SurfaceProjection: the closest point of a triangle mesh to a query point, as a face and
// barycentric coordinates, through a bounding-volume hierarchy over the faces (Eigen's KdBVH), so
// a query costs about log #F triangle tests. Built once per surface and reused for many queries,
// as a re-mesher projecting every vertex at every iteration does.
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

 private:
  struct Tree;
  const geometry::SurfaceMesh& surface_;
  std::unique_ptr<Tree> tree_;
};

}  // namespace meshattn::train
