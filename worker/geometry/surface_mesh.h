// SurfaceMesh: the value type every geometry function in meshattn takes.
//
// A triangle mesh as two dense row-major arrays, so that their bytes are contiguous (the cache
// hashes them, the networks wrap them as tensors without a copy):
//   V: #V x 3 double, vertex positions
//   F: #F x 3 int32, vertex indices of each triangle, counter-clockwise seen from outside
#pragma once

#include <Eigen/Core>
#include <cstdint>

namespace meshattn::geometry {

using Vertices = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
using Faces = Eigen::Matrix<int32_t, Eigen::Dynamic, 3, Eigen::RowMajor>;

struct SurfaceMesh {
  Vertices V;  // #V x 3 double
  Faces F;     // #F x 3 int32

  int64_t numVertices() const { return V.rows(); }
  int64_t numFaces() const { return F.rows(); }
};

// Axis-aligned bounding box of V (both corners zero for an empty mesh).
struct BoundingBox {
  Eigen::Vector3d min = Eigen::Vector3d::Zero();
  Eigen::Vector3d max = Eigen::Vector3d::Zero();
  double diagonal() const { return (max - min).norm(); }
};
BoundingBox boundingBox(const Vertices& V);

}  // namespace meshattn::geometry
