#include "worker/geometry/tangent_frames.h"

#include <Eigen/Geometry>
#include <cmath>

namespace meshattn::geometry {

TangentFrames tangentFrames(const Eigen::MatrixX3d& normals) {
  const int64_t nv = normals.rows();
  TangentFrames frames;
  frames.normal = normals;
  frames.basis_x.resize(nv, 3);
  frames.basis_y.resize(nv, 3);
#pragma omp parallel for schedule(static)
  for (int64_t v = 0; v < nv; ++v) {
    const Eigen::Vector3d n = normals.row(v);
    Eigen::Vector3d axis = std::abs(n.x()) >= 0.9 ? Eigen::Vector3d::UnitY() : Eigen::Vector3d::UnitX();
    Eigen::Vector3d x = axis - axis.dot(n) * n;
    x.normalize();
    frames.basis_x.row(v) = x.transpose();
    frames.basis_y.row(v) = n.cross(x).transpose();
  }
  return frames;
}

}  // namespace meshattn::geometry
