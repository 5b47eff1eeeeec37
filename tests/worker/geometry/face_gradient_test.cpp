#include "worker/geometry/face_gradient.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include "tests/test_meshes.h"

namespace meshattn::geometry {
namespace {

TEST(FaceGradient, ExactOnLinearFunctions) {
  const Eigen::Vector3d a(0.3, -1.2, 0.7);
  for (const auto& [name, mesh, closed] : testing::testMeshes()) {
    SCOPED_TRACE(name);
    const EdgeLengths l = faceEdgeLengths(mesh.V, mesh.F);
    const Eigen::VectorXd A = faceAreas(l);
    const SparseMatrix G = faceGradient(mesh.F, l, A, mesh.numVertices());
    ASSERT_EQ(G.rows(), 2 * mesh.numFaces());
    const Eigen::VectorXd f = mesh.V * a;
    const Eigen::VectorXd g = G * f;
    const auto P = faceFrameCorners(l, A);
    for (int64_t t = 0; t < mesh.numFaces(); ++t) {
      // The gradient of the linear interpolant is the tangential part of a, in the face's frame:
      // its length equals |a_t| and it reproduces every edge difference.
      const Eigen::Vector3d p0 = mesh.V.row(mesh.F(t, 0)), p1 = mesh.V.row(mesh.F(t, 1)), p2 = mesh.V.row(mesh.F(t, 2));
      const Eigen::Vector3d n = (p1 - p0).cross(p2 - p0).normalized();
      const Eigen::Vector3d at = a - a.dot(n) * n;
      const Eigen::Vector2d gt(g[2 * t], g[2 * t + 1]);
      EXPECT_NEAR(gt.norm(), at.norm(), 1e-10);
      for (int c = 1; c < 3; ++c) {
        const Eigen::Vector2d e(P(t, 2 * c), P(t, 2 * c + 1));
        EXPECT_NEAR(gt.dot(e), f[mesh.F(t, c)] - f[mesh.F(t, 0)], 1e-10);
      }
    }
    EXPECT_LT((G * Eigen::VectorXd::Ones(mesh.numVertices())).cwiseAbs().maxCoeff(), 1e-12);
  }
}

TEST(FaceGradient, InterleavedAreasAndDivergenceShape) {
  const auto& mesh = testing::testMeshes()[0].mesh;
  const EdgeLengths l = faceEdgeLengths(mesh.V, mesh.F);
  const Eigen::VectorXd A = faceAreas(l);
  const Eigen::VectorXd A2 = interleavedAreas(A);
  EXPECT_EQ(A2[0], A[0]);
  EXPECT_EQ(A2[1], A[0]);
  EXPECT_EQ(A2[5], A[2]);
  const SparseMatrix D = divergence(faceGradient(mesh.F, l, A, mesh.numVertices()), A);
  EXPECT_EQ(D.rows(), mesh.numVertices());
  EXPECT_EQ(D.cols(), 2 * mesh.numFaces());
  // Divergence theorem on a closed surface: the divergence of any field integrates to zero.
  const Eigen::VectorXd X = Eigen::VectorXd::Random(2 * mesh.numFaces());
  EXPECT_NEAR((D * X).sum(), 0.0, 1e-10);
}

}  // namespace
}  // namespace meshattn::geometry
