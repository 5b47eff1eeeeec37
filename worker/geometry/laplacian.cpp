#include "worker/geometry/laplacian.h"

#include <vector>

namespace meshattn::geometry {

SparseMatrix cotanLaplacian(const Faces& F, const EdgeLengths& cot, int64_t num_vertices) {
  std::vector<Eigen::Triplet<double>> triplets;
  triplets.reserve(static_cast<size_t>(12 * F.rows()));
  for (int64_t f = 0; f < F.rows(); ++f) {
    for (int c = 0; c < 3; ++c) {
      const int i = F(f, (c + 1) % 3), j = F(f, (c + 2) % 3);
      const double w = 0.5 * cot(f, c);
      triplets.emplace_back(i, j, -w);
      triplets.emplace_back(j, i, -w);
      triplets.emplace_back(i, i, w);
      triplets.emplace_back(j, j, w);
    }
  }
  SparseMatrix L(num_vertices, num_vertices);
  L.setFromTriplets(triplets.begin(), triplets.end());
  L.makeCompressed();
  requireFinite(L, "cotan Laplacian");
  return L;
}

SparseMatrix cotanLaplacian(const Vertices& V, const Faces& F) {
  const EdgeLengths l = faceEdgeLengths(V, F);
  return cotanLaplacian(F, cornerCotangents(l, faceAreas(l)), V.rows());
}

}  // namespace meshattn::geometry
