#include "worker/geometry/vertex_normals.h"

#include <Eigen/Geometry>
#include <vector>

namespace meshattn::geometry {

Eigen::MatrixX3d vertexNormals(const Vertices& V, const Faces& F, NormalWeighting weighting) {
  const int64_t nv = V.rows();
  Eigen::MatrixX3d N = Eigen::MatrixX3d::Zero(nv, 3);
  std::vector<double> best_area(nv, 0.0);
  Eigen::MatrixX3d best = Eigen::MatrixX3d::Zero(nv, 3);
  for (int64_t f = 0; f < F.rows(); ++f) {
    const Eigen::Vector3d p0 = V.row(F(f, 0)), p1 = V.row(F(f, 1)), p2 = V.row(F(f, 2));
    const Eigen::Vector3d cross = (p1 - p0).cross(p2 - p0);
    const double norm = cross.norm();
    if (!(norm > 0.0) || !std::isfinite(norm)) continue;
    const Eigen::Vector3d unit = cross / norm;
    const Eigen::Vector3d contribution = weighting == NormalWeighting::kUniform ? unit : Eigen::Vector3d(0.5 * cross);
    for (int c = 0; c < 3; ++c) {
      const int v = F(f, c);
      N.row(v) += contribution.transpose();
      if (norm > best_area[v]) {
        best_area[v] = norm;
        best.row(v) = unit.transpose();
      }
    }
  }
  for (int64_t v = 0; v < nv; ++v) {
    const double norm = N.row(v).norm();
    if (norm > 1e-12 * (best_area[v] > 0 && weighting == NormalWeighting::kArea ? best_area[v] : 1.0)) {
      N.row(v) /= norm;
    } else if (best_area[v] > 0.0) {
      N.row(v) = best.row(v);
    } else {
      N.row(v) << 0.0, 0.0, 1.0;
    }
  }
  return N;
}

}  // namespace meshattn::geometry
