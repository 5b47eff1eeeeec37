// Dense symmetric eigendecomposition through LAPACK (OpenBLAS's dsyevr): the Rayleigh-Ritz step of
// the eigensolver and the dense reference in tests.
#pragma once

#include <Eigen/Core>

namespace meshattn::geometry {

struct DenseEigenpairs {
  Eigen::VectorXd values;   // ascending
  Eigen::MatrixXd vectors;  // columns orthonormal, matching `values`
};

// A: n x n symmetric (the lower triangle is read). Returns the eigenpairs with indices
// [first, last] in ascending order (0-based, inclusive); all of them by default.
DenseEigenpairs symmetricEigen(const Eigen::Ref<const Eigen::MatrixXd>& A, int64_t first = 0, int64_t last = -1);

}  // namespace meshattn::geometry
