#include "train/skinning_weights.h"

#include <limits>

namespace meshattn::train {

Eigen::SparseMatrix<double, Eigen::RowMajor> normalizedWeights(
    const geometry::Vertices& V, const std::vector<std::vector<std::pair<int, double>>>& influences,
    const std::vector<Joint>& joints) {
  std::vector<Eigen::Triplet<double>> t;
  for (size_t i = 0; i < influences.size(); ++i) {
    double sum = 0;
    for (const auto& [q, w] : influences[i]) sum += w;
    if (sum > 0) {
      for (const auto& [q, w] : influences[i]) t.emplace_back(int(i), q, w / sum);
      continue;
    }
    int nearest = 0;
    double best = std::numeric_limits<double>::infinity();
    for (size_t q = 0; q < joints.size(); ++q) {
      const double d = (joints[q].bind_global.block<3, 1>(0, 3).transpose() - V.row(Eigen::Index(i))).squaredNorm();
      if (d < best) best = d, nearest = int(q);
    }
    t.emplace_back(int(i), nearest, 1.0);
  }
  Eigen::SparseMatrix<double, Eigen::RowMajor> W(Eigen::Index(influences.size()), Eigen::Index(joints.size()));
  W.setFromTriplets(t.begin(), t.end());  // duplicates (same joint twice) are summed
  return W;
}

}  // namespace meshattn::train
