#include "worker/geometry/sparse_matrix.h"

#include <cmath>
#include <string>

#include "worker/geometry/geometry_error.h"

namespace meshattn::geometry {

void requireFinite(const SparseMatrix& A, const char* what) {
  for (int k = 0; k < A.outerSize(); ++k) {
    for (SparseMatrix::InnerIterator it(A, k); it; ++it) {
      if (!std::isfinite(it.value())) {
        throw GeometryError(GeometryErrorKind::kNonFinite, std::string(what) + " has a non-finite entry at (" +
                                                               std::to_string(it.row()) + ", " +
                                                               std::to_string(it.col()) + ")");
      }
    }
  }
}

void requireFinite(const Eigen::Ref<const Eigen::MatrixXd>& A, const char* what) {
  if (A.allFinite()) return;
  for (Eigen::Index j = 0; j < A.cols(); ++j) {
    for (Eigen::Index i = 0; i < A.rows(); ++i) {
      if (!std::isfinite(A(i, j))) {
        throw GeometryError(GeometryErrorKind::kNonFinite, std::string(what) + " has a non-finite entry at (" +
                                                               std::to_string(i) + ", " + std::to_string(j) + ")");
      }
    }
  }
}

}  // namespace meshattn::geometry
