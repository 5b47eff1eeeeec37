#include "worker/geometry/heat_kernel_signature.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>

#include "worker/geometry/geometry_error.h"
#include "worker/geometry/icosphere.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::geometry {
namespace {

TEST(HeatKernelSignature, EqualsDenseEigendecomposition) {
  const SurfaceMesh s = icosphere(3);
  OperatorOptions o;
  o.vertex_operators = false;
  o.eigen.k = 48;
  o.eigen.dense_below = 0;  // Lanczos
  const OperatorSet ops = computeOperators(s, o);
  const Eigen::VectorXd t = hksTimes(ops.eigenbasis.values, 8);
  const Eigen::MatrixXd hks = heatKernelSignature(ops.eigenbasis, t);

  // Dense reference: all eigenpairs of M^-1/2 L M^-1/2, truncated to the same k.
  const Eigen::VectorXd is = ops.M.array().rsqrt();
  const Eigen::MatrixXd A = is.asDiagonal() * Eigen::MatrixXd(ops.L) * is.asDiagonal();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(A);
  const Eigen::MatrixXd phi = is.asDiagonal() * es.eigenvectors().leftCols(48);
  Eigen::MatrixXd ref = Eigen::MatrixXd::Zero(s.numVertices(), 8);
  for (int j = 0; j < 8; ++j)
    for (int i = 0; i < 48; ++i) ref.col(j) += std::exp(-es.eigenvalues()[i] * t[j]) * phi.col(i).cwiseAbs2();
  EXPECT_LT((hks - ref).cwiseAbs().maxCoeff(), 1e-8 * ref.cwiseAbs().maxCoeff());
}

TEST(HeatKernelSignature, TimesAndScaling) {
  Eigenbasis b;
  b.values = Eigen::Vector3d(0.0, 2.0, 20.0);
  b.vectors = Eigen::MatrixXd::Ones(5, 3);
  const Eigen::VectorXd t = hksTimes(b.values, 3);
  EXPECT_NEAR(t[0], 4 * std::log(10.0) / 20.0, 1e-14);
  EXPECT_NEAR(t[2], 4 * std::log(10.0) / 2.0, 1e-14);
  EXPECT_NEAR(t[1], std::sqrt(t[0] * t[2]), 1e-14);
  HksOptions scaled;
  scaled.scaled = true;
  // With all |phi|^2 = 1 the scaled signature is exactly 1.
  EXPECT_LT((heatKernelSignature(b, t, scaled).array() - 1.0).abs().maxCoeff(), 1e-14);
  Eigenbasis zero;
  zero.values = Eigen::Vector2d(0, 0);
  EXPECT_THROW(hksTimes(zero.values, 4), GeometryError);
}

TEST(HeatKernelSignature, ConstantOnTheSphereAndIsometryInvariant) {
  // On a sphere every point is alike: HKS varies little across vertices.
  const SurfaceMesh s = icosphere(4);
  OperatorOptions o;
  o.vertex_operators = false;
  o.eigen.k = 64;
  const OperatorSet ops = computeOperators(s, o);
  const Eigen::MatrixXd hks = heatKernelSignature(ops.eigenbasis, hksTimes(ops.eigenbasis.values, 4));
  for (int j = 0; j < 4; ++j) {
    const double mean = hks.col(j).mean();
    EXPECT_LT((hks.col(j).array() - mean).abs().maxCoeff(), 0.05 * mean);
  }
}

}  // namespace
}  // namespace meshattn::geometry
