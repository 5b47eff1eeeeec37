// PoissonSolver: a prefactorised solver for L u = b with the PSD cotan Laplacian, for many
// right-hand sides and for backward passes.
//
// L is singular (constants on each connected component). The solver returns the solution with
// zero mass-weighted mean on every component:
//   u = C_M S P b
// where P removes each component's (uniform) mean from b (projection onto range(L)), S solves with
// one vertex per component pinned to 0 (one CHOLMOD factor, built once), and C_M subtracts each
// component's mass-weighted mean. `solveAdjoint` applies the exact transpose P S C_M^T with the
// same factor, which is what a custom autograd function needs for the backward pass.
//
//   B: #V x m, returns #V x m.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "worker/geometry/sparse_cholesky.h"
#include "worker/geometry/sparse_matrix.h"

namespace meshattn::geometry {

class PoissonSolver {
 public:
  // L: #V x #V PSD Laplacian, M: #V lumped mass. Components are read from L's sparsity pattern.
  // Throws GeometryError(kNumerical) if the pinned system is not positive definite.
  PoissonSolver(const SparseMatrix& L, const Eigen::VectorXd& M, const SparseCholeskyOptions& options = {});

  Eigen::MatrixXd solve(const Eigen::Ref<const Eigen::MatrixXd>& B) const;
  Eigen::MatrixXd solveAdjoint(const Eigen::Ref<const Eigen::MatrixXd>& B) const;

  int64_t size() const { return static_cast<int64_t>(component_.size()); }
  int numComponents() const { return num_components_; }
  const std::vector<int32_t>& components() const { return component_; }
  const SparseCholesky& factor() const { return *factor_; }

 private:
  // S with its projections: forward C_M S P B, adjoint P S C_M^T B; checks B's rows and the
  // solution's finiteness.
  Eigen::MatrixXd pinnedSolve(const Eigen::Ref<const Eigen::MatrixXd>& B, bool adjoint) const;
  // The free rows of P B (forward) or C_M^T B (adjoint): the pinned system's right-hand side.
  Eigen::MatrixXd gather(const Eigen::Ref<const Eigen::MatrixXd>& B, bool adjoint) const;
  // The pinned system's solution on every vertex (0 where pinned), then C_M (forward) or P.
  Eigen::MatrixXd scatter(const Eigen::MatrixXd& Xr, bool adjoint) const;
  template <typename Body>
  void forEachColumn(int64_t columns, const Body& body) const;

  std::vector<int32_t> component_;    // #V
  std::vector<int64_t> reduced_;      // #V: index in the pinned system, -1 for pinned vertices
  std::vector<int64_t> free_vertex_;  // rows of the pinned system -> vertex
  std::vector<double> component_count_, component_mass_;
  int num_components_ = 0;
  Eigen::VectorXd mass_;
  std::unique_ptr<SparseCholesky> factor_;
};

}  // namespace meshattn::geometry
