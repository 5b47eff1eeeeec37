#include "client/cli/colormap.h"

#include <algorithm>
#include <vector>

namespace meshattn::client {

Eigen::MatrixX3d viridis(const Eigen::VectorXd& values) {
  static const double kStops[9][3] = {{0.267, 0.005, 0.329}, {0.283, 0.141, 0.458}, {0.254, 0.265, 0.530},
                                      {0.207, 0.372, 0.553}, {0.164, 0.471, 0.558}, {0.128, 0.567, 0.551},
                                      {0.135, 0.659, 0.518}, {0.478, 0.821, 0.318}, {0.993, 0.906, 0.144}};
  const Eigen::Index n = values.size();
  Eigen::MatrixX3d c(n, 3);
  if (n == 0) return c;
  std::vector<double> sorted(values.data(), values.data() + n);
  std::sort(sorted.begin(), sorted.end());
  const double lo = sorted[size_t(0.02 * double(n - 1))], hi = sorted[size_t(0.98 * double(n - 1))];
  const double range = hi > lo ? hi - lo : 1.0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double t = std::clamp((values[i] - lo) / range, 0.0, 1.0) * 8.0;
    const int k = std::min(7, int(t));
    const double f = t - k;
    for (int j = 0; j < 3; ++j) c(i, j) = (1 - f) * kStops[k][j] + f * kStops[k + 1][j];
  }
  return c;
}

Eigen::MatrixX3d positionColors(const Eigen::MatrixX3d& p) {
  const Eigen::RowVector3d lo = p.colwise().minCoeff(), hi = p.colwise().maxCoeff();
  const Eigen::RowVector3d range = (hi - lo).cwiseMax(1e-30);
  return ((p.rowwise() - lo).array().rowwise() / range.array()).matrix();
}

}  // namespace meshattn::client
