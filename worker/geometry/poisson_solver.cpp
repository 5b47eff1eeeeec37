#include "worker/geometry/poisson_solver.h"

#include <omp.h>

#include <algorithm>
#include <string>

#include "worker/geometry/connected_components.h"
#include "worker/geometry/geometry_error.h"
#include "worker/geometry/parallel_exceptions.h"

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

// Every pass below runs column by column (X is column-major: each column is contiguous), the
// columns split over the threads; one pass reads the right-hand side into the pinned system and
// one writes the solution back, each with its projection folded in.

template <typename Body>
void PoissonSolver::forEachColumn(int64_t columns, const Body& body) const {
  const int threads = columns > 1 && size() * columns > 65536 ? std::min<int>(omp_get_max_threads(), columns) : 1;
  ParallelExceptions errors;  // an allocation failure must not escape the parallel region
#pragma omp parallel num_threads(threads)
  {
    std::vector<double> sums(static_cast<size_t>(num_components_));
#pragma omp for schedule(static)
    for (int64_t j = 0; j < columns; ++j) errors.run([&] { body(j, sums); });
  }
  errors.rethrow();
}

Eigen::MatrixXd PoissonSolver::gather(const Eigen::Ref<const Eigen::MatrixXd>& B, bool adjoint) const {
  const int64_t n = size(), nr = static_cast<int64_t>(free_vertex_.size());
  Eigen::MatrixXd Br(nr, B.cols());
  forEachColumn(B.cols(), [&](int64_t j, std::vector<double>& sums) {
    const double* b = B.col(j).data();
    double* br = Br.col(j).data();
    std::fill(sums.begin(), sums.end(), 0.0);
    if (num_components_ == 1) {
      // One component (the common case): a plain, vectorised sum instead of the indexed one,
      // whose every addition waits on the last through memory.
      sums[0] = Eigen::Map<const Eigen::VectorXd>(b, n).sum();
    } else {
      for (int64_t v = 0; v < n; ++v) sums[component_[v]] += b[v];
    }
    if (!adjoint) {
      // P: each component's uniform mean removed (the projection onto range(L)).
      for (int c = 0; c < num_components_; ++c) sums[c] /= component_count_[c];
      for (int64_t r = 0; r < nr; ++r) br[r] = b[free_vertex_[r]] - sums[component_[free_vertex_[r]]];
    } else {
      // C_M^T = I - m 1^T / |m| per component.
      for (int c = 0; c < num_components_; ++c) sums[c] = component_mass_[c] > 0.0 ? sums[c] / component_mass_[c] : 0.0;
      for (int64_t r = 0; r < nr; ++r) {
        const int64_t v = free_vertex_[r];
        br[r] = b[v] - mass_[v] * sums[component_[v]];
      }
    }
  });
  return Br;
}

Eigen::MatrixXd PoissonSolver::scatter(const Eigen::MatrixXd& Xr, bool adjoint) const {
  const int64_t n = size();
  Eigen::MatrixXd X(n, Xr.cols());
  forEachColumn(Xr.cols(), [&](int64_t j, std::vector<double>& sums) {
    const double* xr = Xr.col(j).data();
    double* x = X.col(j).data();
    std::fill(sums.begin(), sums.end(), 0.0);
    for (int64_t v = 0; v < n; ++v) x[v] = reduced_[v] < 0 ? 0.0 : xr[reduced_[v]];  // pinned vertices are 0
    const Eigen::Map<const Eigen::VectorXd> xv(x, n);
    if (num_components_ == 1) {  // as in gather: one vectorised reduction
      sums[0] = adjoint ? xv.sum() : mass_.dot(xv);
    } else {
      for (int64_t v = 0; v < n; ++v) sums[component_[v]] += adjoint ? x[v] : mass_[v] * x[v];
    }
    // Forward: C_M, each component's mass-weighted mean removed; adjoint: P, its uniform mean.
    for (int c = 0; c < num_components_; ++c) {
      const double weight = adjoint ? component_count_[c] : component_mass_[c];
      sums[c] = weight > 0.0 ? sums[c] / weight : 0.0;
    }
    if (num_components_ == 1) {
      Eigen::Map<Eigen::VectorXd>(x, n).array() -= sums[0];
    } else {
      for (int64_t v = 0; v < n; ++v) x[v] -= sums[component_[v]];
    }
  });
  return X;
}

Eigen::MatrixXd PoissonSolver::pinnedSolve(const Eigen::Ref<const Eigen::MatrixXd>& B, bool adjoint) const {
  const std::string what = adjoint ? "Poisson adjoint" : "Poisson";
  if (B.rows() != size()) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument, what + " right-hand side has " + std::to_string(B.rows()) +
                                                                 " rows for " + std::to_string(size()) + " vertices");
  }
  const Eigen::MatrixXd Br = gather(B, adjoint);
  Eigen::MatrixXd u = scatter(factor_ ? factor_->solve(Br) : Br, adjoint);  // no factor: every vertex is pinned
  requireFinite(u, (what + " solution").c_str());
  return u;
}

Eigen::MatrixXd PoissonSolver::solve(const Eigen::Ref<const Eigen::MatrixXd>& B) const {
  return pinnedSolve(B, /*adjoint=*/false);
}

Eigen::MatrixXd PoissonSolver::solveAdjoint(const Eigen::Ref<const Eigen::MatrixXd>& B) const {
  return pinnedSolve(B, /*adjoint=*/true);
}

}  // namespace meshattn::geometry
