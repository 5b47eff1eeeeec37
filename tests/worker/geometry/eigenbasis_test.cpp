#include "worker/geometry/geometry_error.h"
#include "worker/geometry/eigenbasis.h"

#include <gtest/gtest.h>

#include <cmath>

#include "tests/test_meshes.h"
#include "worker/geometry/dense_eigen.h"
#include "worker/geometry/icosphere.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::geometry {
namespace {

OperatorSet operators(const SurfaceMesh& m, int k, int dense_below = 600) {
  OperatorOptions o;
  o.vertex_operators = false;
  o.eigen.k = k;
  o.eigen.dense_below = dense_below;
  return computeOperators(m, o);
}

// Sphere eigenvalues l(l+1) with multiplicity 2l+1: 0, 2 x3, 6 x5, 12 x7.
double sphereEigenvalue(int i) {
  int l = 0;
  while ((l + 1) * (l + 1) <= i) ++l;
  return l * (l + 1.0);
}

TEST(Eigenbasis, ConvergesToSphereSpectrumAtSecondOrder) {
  std::vector<double> errors;
  std::vector<double> h;
  for (int level : {2, 3, 4}) {
    const SurfaceMesh s = icosphere(level);
    const OperatorSet ops = operators(s, 16, /*dense_below=*/0);
    double err = 0;
    for (int i = 0; i < 16; ++i) err = std::max(err, std::abs(ops.eigenbasis.values[i] - sphereEigenvalue(i)));
    errors.push_back(err);
    h.push_back(ops.meanEdgeLength());
  }
  for (size_t i = 1; i < errors.size(); ++i) {
    const double order = std::log(errors[i - 1] / errors[i]) / std::log(h[i - 1] / h[i]);
    EXPECT_GT(order, 1.7) << "level " << i + 2;
    EXPECT_LT(order, 2.5) << "level " << i + 2;
  }
  EXPECT_LT(errors.back(), 0.05);
}

TEST(Eigenbasis, LanczosMatchesDenseSolverAndIsMOrthonormal) {
  const SurfaceMesh s = icosphere(3);  // 642 vertices
  const OperatorSet lanczos = operators(s, 64, /*dense_below=*/0);
  const OperatorSet dense = operators(s, 64, /*dense_below=*/100000);
  EXPECT_GT(lanczos.eigenbasis.basis_size, 0);
  EXPECT_EQ(dense.eigenbasis.basis_size, 0);
  EXPECT_LT((lanczos.eigenbasis.values - dense.eigenbasis.values).cwiseAbs().maxCoeff(), 1e-8);
  const Eigen::MatrixXd& phi = lanczos.eigenbasis.vectors;
  const Eigen::MatrixXd gram = phi.transpose() * lanczos.M.asDiagonal() * phi;
  EXPECT_LT((gram - Eigen::MatrixXd::Identity(64, 64)).cwiseAbs().maxCoeff(), 1e-8);
  const Eigen::MatrixXd residual = lanczos.L * phi - lanczos.M.asDiagonal() * phi * lanczos.eigenbasis.values.asDiagonal();
  EXPECT_LT(residual.cwiseAbs().maxCoeff(), 1e-6 * lanczos.eigenbasis.values.maxCoeff());
}

TEST(Eigenbasis, LargeMeshUsesLanczosWithSmallResiduals) {
  const SurfaceMesh s = icosphere(4);  // 2,562 vertices
  const OperatorSet ops = operators(s, 128);
  EXPECT_GT(ops.eigenbasis.basis_size, 128);
  EXPECT_LT(ops.eigenbasis.max_residual, 1e-9);
  const Eigen::MatrixXd& phi = ops.eigenbasis.vectors;
  const Eigen::MatrixXd gram = phi.transpose() * ops.M.asDiagonal() * phi;
  EXPECT_LT((gram - Eigen::MatrixXd::Identity(128, 128)).cwiseAbs().maxCoeff(), 1e-8);
  for (int i = 1; i < 128; ++i) EXPECT_LE(ops.eigenbasis.values[i - 1], ops.eigenbasis.values[i]);
  EXPECT_NEAR(ops.eigenbasis.values[0], 0.0, 1e-8);
}

TEST(Eigenbasis, OneZeroEigenvaluePerComponent) {
  const SurfaceMesh two = testing::testMeshes()[2].mesh;  // two octahedra
  const OperatorSet ops = operators(two, 4);
  EXPECT_NEAR(ops.eigenbasis.values[0], 0.0, 1e-9);
  EXPECT_NEAR(ops.eigenbasis.values[1], 0.0, 1e-9);
  EXPECT_GT(ops.eigenbasis.values[2], 0.1);
}

TEST(Eigenbasis, RigidMotionAndTriangulationInvariance) {
  const SurfaceMesh ico = icosphere(4);
  SurfaceMesh moved = ico;
  moved.V = testing::rigidMotion(ico.V, 11);
  const OperatorSet a = operators(ico, 16), b = operators(moved, 16);
  EXPECT_LT((a.eigenbasis.values - b.eigenbasis.values).cwiseAbs().maxCoeff(), 1e-8);
  // A latitude-longitude sphere is a very different triangulation of the same surface.
  const OperatorSet uv = operators(testing::uvSphere(48, 96), 16);
  for (int i = 1; i < 16; ++i) {
    EXPECT_NEAR(uv.eigenbasis.values[i], a.eigenbasis.values[i], 0.02 * a.eigenbasis.values[i]);
  }
}

TEST(Eigenbasis, KIsCappedAndBadOptionsAreRefused) {
  const SurfaceMesh tet = testing::testMeshes()[3].mesh;
  EXPECT_EQ(operators(tet, 10).eigenbasis.values.size(), 4);
  const OperatorSet ops = operators(tet, 0);
  EigenbasisOptions bad;
  bad.k = 0;
  EXPECT_THROW(computeEigenbasis(ops.L, ops.M, bad), GeometryError);
}

TEST(Eigenbasis, CancellationStopsTheSolver) {
  const SurfaceMesh s = icosphere(4);
  OperatorOptions o;
  o.eigen.k = 64;
  Progress p;
  int calls = 0;
  p.is_cancelled = [&] { return ++calls > 3; };
  try {
    computeOperators(s, o, p);
    FAIL() << "expected cancellation";
  } catch (const GeometryError& e) {
    EXPECT_EQ(e.kind(), GeometryErrorKind::kCancelled);
  }
}

}  // namespace
}  // namespace meshattn::geometry
