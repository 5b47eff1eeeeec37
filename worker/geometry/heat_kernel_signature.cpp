#include "worker/geometry/heat_kernel_signature.h"

#include <cmath>
#include <string>

#include "worker/geometry/geometry_error.h"
#include "worker/geometry/sparse_matrix.h"

namespace meshattn::geometry {

Eigen::VectorXd hksTimes(const Eigen::VectorXd& eigenvalues, int count) {
  if (count < 1) throw GeometryError(GeometryErrorKind::kInvalidArgument, "HKS needs at least one time");
  if (eigenvalues.size() == 0) throw GeometryError(GeometryErrorKind::kInvalidArgument, "HKS needs eigenvalues");
  const double lambda_max = eigenvalues.maxCoeff();
  double lambda_1 = 0.0;
  for (Eigen::Index i = 0; i < eigenvalues.size(); ++i) {
    if (eigenvalues[i] > 1e-8 * lambda_max) {
      lambda_1 = eigenvalues[i];
      break;
    }
  }
  if (!(lambda_1 > 0.0)) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument, "HKS times need a nonzero eigenvalue; the basis has " +
                                                                 std::to_string(eigenvalues.size()) +
                                                                 " zero eigenvalues only");
  }
  const double t_min = 4.0 * std::log(10.0) / lambda_max, t_max = 4.0 * std::log(10.0) / lambda_1;
  Eigen::VectorXd t(count);
  for (int i = 0; i < count; ++i) {
    const double s = count == 1 ? 0.0 : static_cast<double>(i) / (count - 1);
    t[i] = std::exp(std::log(t_min) + s * (std::log(t_max) - std::log(t_min)));
  }
  return t;
}

Eigen::MatrixXd heatKernelSignature(const Eigenbasis& basis, const Eigen::VectorXd& times, const HksOptions& options) {
  // HKS = Phi^2 * exp(-lambda t^T): one GEMM, #V x k times k x T.
  const Eigen::MatrixXd decay = (-(basis.values * times.transpose())).array().exp().matrix();  // k x T
  Eigen::MatrixXd hks = basis.vectors.cwiseAbs2() * decay;
  if (options.scaled) {
    const Eigen::RowVectorXd trace = decay.colwise().sum();
    hks = hks.array().rowwise() / trace.array();
  }
  requireFinite(hks, "heat kernel signature");
  return hks;
}

}  // namespace meshattn::geometry
