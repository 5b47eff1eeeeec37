#include "worker/geometry/face_gradient.h"

#include <cmath>
#include <vector>

namespace meshattn::geometry {

Eigen::Matrix<double, Eigen::Dynamic, 6, Eigen::RowMajor> faceFrameCorners(const EdgeLengths& l,
                                                                           const Eigen::VectorXd& areas) {
  Eigen::Matrix<double, Eigen::Dynamic, 6, Eigen::RowMajor> P(l.rows(), 6);
#pragma omp parallel for schedule(static)
  for (int64_t f = 0; f < l.rows(); ++f) {
    const double l01 = l(f, 2), l02 = l(f, 1), l12 = l(f, 0);
    const double x2 = (l01 * l01 + l02 * l02 - l12 * l12) / (2.0 * l01);
    const double y2 = 2.0 * areas[f] / l01;
    P.row(f) << 0.0, 0.0, l01, 0.0, x2, y2;
  }
  return P;
}

SparseMatrix faceGradient(const Faces& F, const EdgeLengths& l, const Eigen::VectorXd& areas, int64_t num_vertices) {
  const auto P = faceFrameCorners(l, areas);
  std::vector<Eigen::Triplet<double>> triplets;
  triplets.reserve(static_cast<size_t>(6 * F.rows()));
  for (int64_t f = 0; f < F.rows(); ++f) {
    const double inv2A = 1.0 / (2.0 * areas[f]);
    for (int c = 0; c < 3; ++c) {
      // grad phi_c = perp(p_{c+2} - p_{c+1}) / 2A with perp(x, y) = (-y, x) (counter-clockwise).
      const int a = (c + 1) % 3, b = (c + 2) % 3;
      const double ex = P(f, 2 * b) - P(f, 2 * a), ey = P(f, 2 * b + 1) - P(f, 2 * a + 1);
      triplets.emplace_back(static_cast<int>(2 * f), F(f, c), -ey * inv2A);
      triplets.emplace_back(static_cast<int>(2 * f + 1), F(f, c), ex * inv2A);
    }
  }
  SparseMatrix G(2 * F.rows(), num_vertices);
  G.setFromTriplets(triplets.begin(), triplets.end());
  G.makeCompressed();
  requireFinite(G, "face gradient");
  return G;
}

Eigen::VectorXd interleavedAreas(const Eigen::VectorXd& areas) {
  Eigen::VectorXd A2(2 * areas.size());
  for (Eigen::Index f = 0; f < areas.size(); ++f) A2[2 * f] = A2[2 * f + 1] = areas[f];
  return A2;
}

SparseMatrix divergence(const SparseMatrix& G, const Eigen::VectorXd& areas) {
  SparseMatrix D = SparseMatrix(G.transpose()) * interleavedAreas(areas).asDiagonal();
  D.makeCompressed();
  return D;
}

}  // namespace meshattn::geometry
