// Heat kernel signature (Sun, Ovsjanikov and Guibas 2009) from an eigenbasis:
//   HKS(x, t) = sum_i exp(-lambda_i t) phi_i(x)^2,
// optionally divided by the heat trace sum_i exp(-lambda_i t) ("scaled", pyFM's default).
#pragma once

#include <Eigen/Core>

#include "worker/geometry/eigenbasis.h"

namespace meshattn::geometry {

// `count` times log-spaced between 4 ln10 / lambda_max and 4 ln10 / lambda_1, where lambda_1 is the
// first eigenvalue above 1e-8 lambda_max and lambda_max the largest computed. Throws if the basis
// has no nonzero eigenvalue.
Eigen::VectorXd hksTimes(const Eigen::VectorXd& eigenvalues, int count);

struct HksOptions {
  bool scaled = false;  // divide each time slice by the heat trace
};

// basis: k eigenpairs; times: T. Returns #V x T.
Eigen::MatrixXd heatKernelSignature(const Eigenbasis& basis, const Eigen::VectorXd& times,
                                    const HksOptions& options = {});

}  // namespace meshattn::geometry
