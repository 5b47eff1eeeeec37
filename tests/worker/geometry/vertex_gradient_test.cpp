#include "worker/geometry/vertex_gradient.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include "tests/test_meshes.h"
#include "worker/geometry/icosphere.h"
#include "worker/geometry/vertex_normals.h"

namespace meshattn::geometry {
namespace {

TEST(VertexNormals, UnitAndOutwardOnSphere) {
  const SurfaceMesh s = icosphere(3);
  const Eigen::MatrixX3d N = vertexNormals(s.V, s.F);
  for (int64_t v = 0; v < s.numVertices(); ++v) {
    EXPECT_NEAR(N.row(v).norm(), 1.0, 1e-12);
    EXPECT_GT(N.row(v).dot(s.V.row(v)), 0.99);
  }
}

TEST(TangentFrames, OrthonormalRightHanded) {
  for (const auto& [name, mesh, closed] : testing::testMeshes()) {
    SCOPED_TRACE(name);
    const TangentFrames f = tangentFrames(vertexNormals(mesh.V, mesh.F));
    for (int64_t v = 0; v < mesh.numVertices(); ++v) {
      const Eigen::Vector3d x = f.basis_x.row(v), y = f.basis_y.row(v), n = f.normal.row(v);
      EXPECT_NEAR(x.norm(), 1.0, 1e-12);
      EXPECT_NEAR(x.dot(n), 0.0, 1e-12);
      EXPECT_NEAR(x.cross(y).dot(n), 1.0, 1e-12);
    }
  }
}

TEST(VertexGradient, ExactOnLinearFunctionsOfAFlatGrid) {
  // Flat grid: the 1-ring least squares recovers a linear function's gradient up to the 1e-5
  // regularisation.
  const int n = 8;
  SurfaceMesh m;
  m.V.resize(n * n, 3);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) m.V.row(i * n + j) << i * 0.1, j * 0.1, 0.0;
  m.F.resize(2 * (n - 1) * (n - 1), 3);
  int f = 0;
  for (int i = 0; i + 1 < n; ++i)
    for (int j = 0; j + 1 < n; ++j) {
      m.F.row(f++) << i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1;
      m.F.row(f++) << i * n + j, (i + 1) * n + j + 1, i * n + j + 1;
    }
  const TangentFrames frames = tangentFrames(vertexNormals(m.V, m.F));
  const VertexGradient g = vertexGradient(m.V, m.F, frames);
  const Eigen::VectorXd fn = 2.0 * m.V.col(0) - 3.0 * m.V.col(1);
  const Eigen::VectorXd gx = g.grad_x * fn, gy = g.grad_y * fn;
  for (int64_t v = 0; v < m.numVertices(); ++v) {
    const Eigen::Vector3d grad = gx[v] * frames.basis_x.row(v) + gy[v] * frames.basis_y.row(v);
    EXPECT_NEAR(grad.x(), 2.0, 1e-2);
    EXPECT_NEAR(grad.y(), -3.0, 1e-2);
  }
  // Constants have zero gradient.
  EXPECT_LT((g.grad_x * Eigen::VectorXd::Ones(m.numVertices())).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(VertexGradient, ApproximatesTangentialGradientOnSphere) {
  const SurfaceMesh s = icosphere(4);
  const TangentFrames frames = tangentFrames(vertexNormals(s.V, s.F));
  const VertexGradient g = vertexGradient(s.V, s.F, frames);
  const Eigen::VectorXd z = s.V.col(2);
  const Eigen::VectorXd gx = g.grad_x * z, gy = g.grad_y * z;
  double worst = 0;
  for (int64_t v = 0; v < s.numVertices(); ++v) {
    const Eigen::Vector3d n = frames.normal.row(v);
    const Eigen::Vector3d expected = Eigen::Vector3d::UnitZ() - n.z() * n;
    const Eigen::Vector3d got = gx[v] * frames.basis_x.row(v) + gy[v] * frames.basis_y.row(v);
    worst = std::max(worst, (got - expected).norm());
  }
  EXPECT_LT(worst, 0.05);
}

}  // namespace
}  // namespace meshattn::geometry
