#include "worker/geometry/laplacian.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>

#include "tests/test_meshes.h"
#include "worker/geometry/face_gradient.h"
#include "worker/geometry/geometry_error.h"
#include "worker/geometry/icosphere.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::geometry {
namespace {

TEST(Laplacian, ConstantsAreInTheKernelAndLIsSymmetricPsd) {
  for (const auto& [name, mesh, closed] : testing::testMeshes()) {
    SCOPED_TRACE(name);
    const SparseMatrix L = cotanLaplacian(mesh.V, mesh.F);
    const Eigen::VectorXd ones = Eigen::VectorXd::Ones(mesh.numVertices());
    EXPECT_LT((L * ones).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LT((SparseMatrix(L.transpose()) - L).norm(), 1e-12);
    const Eigen::MatrixXd dense = L;
    const Eigen::VectorXd ev = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(dense).eigenvalues();
    EXPECT_GT(ev.minCoeff(), -1e-10);
  }
}

TEST(Laplacian, EqualsGradientTransposeAreaGradient) {
  for (const auto& [name, mesh, closed] : testing::testMeshes()) {
    SCOPED_TRACE(name);
    const EdgeLengths l = faceEdgeLengths(mesh.V, mesh.F);
    const Eigen::VectorXd A = faceAreas(l);
    const SparseMatrix G = faceGradient(mesh.F, l, A, mesh.numVertices());
    const SparseMatrix L = cotanLaplacian(mesh.F, cornerCotangents(l, A), mesh.numVertices());
    const SparseMatrix GtAG = divergence(G, A) * G;
    EXPECT_LT((GtAG - L).norm(), 1e-10 * L.norm());
  }
}

TEST(Laplacian, KnownWeightsOnARightTriangle) {
  // Right angle at vertex 0: cot = 0 there, cot 45 deg = 1 at the others.
  Vertices V(3, 3);
  V << 0, 0, 0, 1, 0, 0, 0, 1, 0;
  Faces F(1, 3);
  F << 0, 1, 2;
  const Eigen::MatrixXd L = cotanLaplacian(V, F);
  EXPECT_NEAR(L(1, 2), 0.0, 1e-15);   // edge opposite the right angle
  EXPECT_NEAR(L(0, 1), -0.5, 1e-15);  // opposite a 45-degree corner
  EXPECT_NEAR(L(0, 0), 1.0, 1e-15);
}

TEST(Laplacian, RigidMotionInvariance) {
  for (const auto& [name, mesh, closed] : testing::testMeshes()) {
    SCOPED_TRACE(name);
    const SparseMatrix L = cotanLaplacian(mesh.V, mesh.F);
    const SparseMatrix Lr = cotanLaplacian(testing::rigidMotion(mesh.V, 3), mesh.F);
    EXPECT_LT((L - Lr).norm(), 1e-10 * L.norm());
  }
}

TEST(Laplacian, ZeroAreaFaceIsNamedInStrictMode) {
  Vertices V(4, 3);
  V << 0, 0, 0, 1, 0, 0, 0, 1, 0, 2, 0, 0;
  Faces F(2, 3);
  F << 0, 1, 2, 0, 1, 3;
  try {
    cotanLaplacian(V, F);
    FAIL() << "expected a GeometryError";
  } catch (const GeometryError& e) {
    EXPECT_EQ(e.kind(), GeometryErrorKind::kDegenerate);
    EXPECT_EQ(std::string(e.what()), "face 1 has zero area, so its cotangent weights are undefined; use robust mode");
  }
}

}  // namespace
}  // namespace meshattn::geometry
