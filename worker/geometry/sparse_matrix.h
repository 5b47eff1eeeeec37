// The sparse matrix type of every operator, and the check that no NaN or Inf leaves one.
#pragma once

#include <Eigen/Core>
#include <Eigen/SparseCore>

namespace meshattn::geometry {

using SparseMatrix = Eigen::SparseMatrix<double>;  // column-major, int storage indices

// Throw GeometryError(kNonFinite) naming `what` and the first offending entry.
void requireFinite(const SparseMatrix& A, const char* what);
void requireFinite(const Eigen::Ref<const Eigen::MatrixXd>& A, const char* what);

}  // namespace meshattn::geometry
