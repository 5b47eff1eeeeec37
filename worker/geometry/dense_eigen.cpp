#include "worker/geometry/dense_eigen.h"

#include <string>
#include <vector>

#include "worker/geometry/geometry_error.h"

extern "C" void dsyevr_(const char* jobz, const char* range, const char* uplo, const int* n, double* a, const int* lda,
                        const double* vl, const double* vu, const int* il, const int* iu, const double* abstol, int* m,
                        double* w, double* z, const int* ldz, int* isuppz, double* work, const int* lwork, int* iwork,
                        const int* liwork, int* info);

namespace meshattn::geometry {

DenseEigenpairs symmetricEigen(const Eigen::Ref<const Eigen::MatrixXd>& A, int64_t first, int64_t last) {
  const int n = static_cast<int>(A.rows());
  if (last < 0) last = n - 1;
  if (A.cols() != n || first < 0 || last >= n || first > last) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument,
                        "symmetricEigen: bad range [" + std::to_string(first) + ", " + std::to_string(last) +
                            "] for a " + std::to_string(n) + " x " + std::to_string(A.cols()) + " matrix");
  }
  Eigen::MatrixXd a = A;
  const int il = static_cast<int>(first) + 1, iu = static_cast<int>(last) + 1;
  const char jobz = 'V', range = (first == 0 && last == n - 1) ? 'A' : 'I', uplo = 'L';
  const double vl = 0, vu = 0, abstol = 0;
  int m = 0, info = 0;
  const int count = iu - il + 1;
  DenseEigenpairs out;
  out.values.resize(n);
  out.vectors.resize(n, count);
  std::vector<int> isuppz(2 * static_cast<size_t>(std::max(1, count)));
  int lwork = -1, liwork = -1, iwork_query = 0;
  double work_query = 0;
  dsyevr_(&jobz, &range, &uplo, &n, a.data(), &n, &vl, &vu, &il, &iu, &abstol, &m, out.values.data(),
          out.vectors.data(), &n, isuppz.data(), &work_query, &lwork, &iwork_query, &liwork, &info);
  lwork = static_cast<int>(work_query);
  liwork = iwork_query;
  std::vector<double> work(lwork);
  std::vector<int> iwork(liwork);
  dsyevr_(&jobz, &range, &uplo, &n, a.data(), &n, &vl, &vu, &il, &iu, &abstol, &m, out.values.data(),
          out.vectors.data(), &n, isuppz.data(), work.data(), &lwork, iwork.data(), &liwork, &info);
  if (info != 0 || m != count) {
    throw GeometryError(GeometryErrorKind::kNumerical, "LAPACK dsyevr failed (info " + std::to_string(info) + ")");
  }
  out.values.conservativeResize(count);
  return out;
}

}  // namespace meshattn::geometry
