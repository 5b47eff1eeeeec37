#include "worker/geometry/heat_geodesics.h"

#include <string>

#include "worker/geometry/face_gradient.h"
#include "worker/geometry/geometry_error.h"

namespace meshattn::geometry {

HeatGeodesicSolver::HeatGeodesicSolver(const SparseMatrix& L, const Eigen::VectorXd& M, const SparseMatrix& G,
                                       const Eigen::VectorXd& areas, double mean_edge_length,
                                       const HeatGeodesicOptions& options)
    : G_(G), D_(divergence(G, areas)), M_(M) {
  const double t = options.time_factor * mean_edge_length * mean_edge_length;
  SparseMatrix heat = t * L;
  heat.diagonal() += M;
  heat_ = std::make_unique<SparseCholesky>(heat);
  poisson_ = std::make_unique<PoissonSolver>(L, M);
}

Eigen::VectorXd HeatGeodesicSolver::distance(int64_t source) const { return distances({source}).col(0); }

Eigen::MatrixXd HeatGeodesicSolver::distances(const std::vector<int64_t>& sources) const {
  const int64_t n = M_.size();
  Eigen::MatrixXd delta = Eigen::MatrixXd::Zero(n, static_cast<Eigen::Index>(sources.size()));
  for (size_t s = 0; s < sources.size(); ++s) {
    if (sources[s] < 0 || sources[s] >= n) {
      throw GeometryError(GeometryErrorKind::kInvalidArgument, "geodesic source " + std::to_string(sources[s]) +
                                                                   " is not a vertex (the mesh has " +
                                                                   std::to_string(n) + ")");
    }
    delta(sources[s], static_cast<Eigen::Index>(s)) = 1.0;
  }
  const Eigen::MatrixXd u = heat_->solve(delta);
  Eigen::MatrixXd X = G_ * u;  // 2#F x S
  for (Eigen::Index f = 0; f < X.rows() / 2; ++f) {
    for (Eigen::Index s = 0; s < X.cols(); ++s) {
      const double gx = X(2 * f, s), gy = X(2 * f + 1, s);
      const double norm = std::sqrt(gx * gx + gy * gy);
      X(2 * f, s) = norm > 0 ? -gx / norm : 0.0;
      X(2 * f + 1, s) = norm > 0 ? -gy / norm : 0.0;
    }
  }
  Eigen::MatrixXd phi = poisson_->solve(D_ * X);
  const auto& component = poisson_->components();
  for (size_t s = 0; s < sources.size(); ++s) {
    const auto col = static_cast<Eigen::Index>(s);
    const double at_source = phi(sources[s], col);
    const int32_t c = component[sources[s]];
    for (int64_t v = 0; v < n; ++v) {
      phi(v, col) = component[v] == c ? std::max(0.0, phi(v, col) - at_source) : -1.0;
    }
  }
  requireFinite(phi, "heat geodesic distance");
  return phi;
}

}  // namespace meshattn::geometry
