#include "worker/geometry/poisson_solver.h"

#include <string>

#include "worker/geometry/connected_components.h"
#include "worker/geometry/geometry_error.h"

namespace meshattn::geometry {

PoissonSolver::PoissonSolver(const SparseMatrix& L, const Eigen::VectorXd& M, const SparseCholeskyOptions& options)
    : mass_(M) {
  const int64_t n = L.rows();
  if (L.cols() != n || M.size() != n) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument, "PoissonSolver: L is " + std::to_string(n) + " x " +
                                                                 std::to_string(L.cols()) + ", M has " +
                                                                 std::to_string(M.size()) + " entries");
  }
  DisjointSets sets(n);
  for (int j = 0; j < L.outerSize(); ++j)
    for (SparseMatrix::InnerIterator it(L, j); it; ++it)
      if (it.row() != it.col()) sets.unite(it.row(), it.col());
  component_.assign(n, -1);
  std::vector<int32_t> root_label(n, -1);
  reduced_.assign(n, -1);
  for (int64_t v = 0; v < n; ++v) {
    const int64_t r = sets.find(v);
    if (root_label[r] < 0) {
      root_label[r] = num_components_++;  // first vertex of a component is pinned
      component_[v] = root_label[r];
      continue;
    }
    component_[v] = root_label[r];
    reduced_[v] = static_cast<int64_t>(free_vertex_.size());
    free_vertex_.push_back(v);
  }
  component_count_.assign(num_components_, 0.0);
  component_mass_.assign(num_components_, 0.0);
  for (int64_t v = 0; v < n; ++v) {
    component_count_[component_[v]] += 1.0;
    component_mass_[component_[v]] += M[v];
  }
  std::vector<Eigen::Triplet<double>> triplets;
  triplets.reserve(static_cast<size_t>(L.nonZeros()));
  for (int j = 0; j < L.outerSize(); ++j) {
    if (reduced_[j] < 0) continue;
    for (SparseMatrix::InnerIterator it(L, j); it; ++it) {
      if (reduced_[it.row()] < 0) continue;
      triplets.emplace_back(static_cast<int>(reduced_[it.row()]), static_cast<int>(reduced_[j]), it.value());
    }
  }
  const int64_t nr = static_cast<int64_t>(free_vertex_.size());
  SparseMatrix Lr(nr, nr);
  Lr.setFromTriplets(triplets.begin(), triplets.end());
  if (nr > 0) factor_ = std::make_unique<SparseCholesky>(Lr, options);
}

void PoissonSolver::removeUniformMean(Eigen::MatrixXd& X) const {
  Eigen::MatrixXd sums = Eigen::MatrixXd::Zero(num_components_, X.cols());
  for (int64_t v = 0; v < X.rows(); ++v) sums.row(component_[v]) += X.row(v);
  for (int c = 0; c < num_components_; ++c) sums.row(c) /= component_count_[c];
  for (int64_t v = 0; v < X.rows(); ++v) X.row(v) -= sums.row(component_[v]);
}

void PoissonSolver::removeMassMean(Eigen::MatrixXd& X) const {
  Eigen::MatrixXd sums = Eigen::MatrixXd::Zero(num_components_, X.cols());
  for (int64_t v = 0; v < X.rows(); ++v) sums.row(component_[v]) += mass_[v] * X.row(v);
  for (int c = 0; c < num_components_; ++c) {
    if (component_mass_[c] > 0.0)
      sums.row(c) /= component_mass_[c];
    else
      sums.row(c).setZero();
  }
  for (int64_t v = 0; v < X.rows(); ++v) X.row(v) -= sums.row(component_[v]);
}

void PoissonSolver::removeMassMeanAdjoint(Eigen::MatrixXd& X) const {
  // (I - 1 m^T / |m|)^T = I - m 1^T / |m|, per component.
  Eigen::MatrixXd sums = Eigen::MatrixXd::Zero(num_components_, X.cols());
  for (int64_t v = 0; v < X.rows(); ++v) sums.row(component_[v]) += X.row(v);
  for (int64_t v = 0; v < X.rows(); ++v) {
    const int c = component_[v];
    if (component_mass_[c] > 0.0) X.row(v) -= (mass_[v] / component_mass_[c]) * sums.row(c);
  }
}

Eigen::MatrixXd PoissonSolver::pinnedSolve(const Eigen::MatrixXd& B) const {
  Eigen::MatrixXd X = Eigen::MatrixXd::Zero(B.rows(), B.cols());
  if (!factor_) return X;
  Eigen::MatrixXd Br(static_cast<Eigen::Index>(free_vertex_.size()), B.cols());
  for (size_t r = 0; r < free_vertex_.size(); ++r) Br.row(r) = B.row(free_vertex_[r]);
  const Eigen::MatrixXd Xr = factor_->solve(Br);
  for (size_t r = 0; r < free_vertex_.size(); ++r) X.row(free_vertex_[r]) = Xr.row(r);
  return X;
}

Eigen::MatrixXd PoissonSolver::solve(const Eigen::Ref<const Eigen::MatrixXd>& B) const {
  if (B.rows() != size()) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument, "Poisson right-hand side has " + std::to_string(B.rows()) +
                                                                 " rows for " + std::to_string(size()) + " vertices");
  }
  Eigen::MatrixXd b = B;
  removeUniformMean(b);
  Eigen::MatrixXd u = pinnedSolve(b);
  removeMassMean(u);
  requireFinite(u, "Poisson solution");
  return u;
}

Eigen::MatrixXd PoissonSolver::solveAdjoint(const Eigen::Ref<const Eigen::MatrixXd>& B) const {
  if (B.rows() != size()) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument, "Poisson adjoint right-hand side has " +
                                                                 std::to_string(B.rows()) + " rows for " +
                                                                 std::to_string(size()) + " vertices");
  }
  Eigen::MatrixXd g = B;
  removeMassMeanAdjoint(g);
  Eigen::MatrixXd u = pinnedSolve(g);
  removeUniformMean(u);
  requireFinite(u, "Poisson adjoint solution");
  return u;
}

}  // namespace meshattn::geometry
