#include "worker/geometry/poisson_solver.h"

#include <gtest/gtest.h>

#include "tests/test_meshes.h"
#include "worker/geometry/geometry_error.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::geometry {
namespace {

OperatorSet basic(const SurfaceMesh& m) { return testing::basicOperators(m); }

TEST(PoissonSolver, ResidualBelow1e10AndZeroMassMean) {
  for (const auto& [name, mesh, closed] : testing::testMeshes()) {
    SCOPED_TRACE(name);
    const OperatorSet ops = basic(mesh);
    const PoissonSolver solver(ops.L, ops.M);
    // A compatible right-hand side: L u0 for random u0.
    const Eigen::MatrixXd u0 = Eigen::MatrixXd::Random(mesh.numVertices(), 128);
    const Eigen::MatrixXd b = ops.L * u0;
    const Eigen::MatrixXd u = solver.solve(b);
    EXPECT_LT((ops.L * u - b).cwiseAbs().maxCoeff(), 1e-10 * std::max(1.0, b.cwiseAbs().maxCoeff()));
    for (int c = 0; c < solver.numComponents(); ++c) {
      Eigen::RowVectorXd mean = Eigen::RowVectorXd::Zero(128);
      for (int64_t v = 0; v < mesh.numVertices(); ++v)
        if (solver.components()[v] == c) mean += ops.M[v] * u.row(v);
      EXPECT_LT(mean.cwiseAbs().maxCoeff(), 1e-12);
    }
  }
}

TEST(PoissonSolver, WellPosedOnSeveralComponents) {
  const OperatorSet ops = basic(testing::testMeshes()[2].mesh);  // two octahedra
  const PoissonSolver solver(ops.L, ops.M);
  EXPECT_EQ(solver.numComponents(), 2);
  // An incompatible right-hand side is projected: the result solves L u = P b.
  Eigen::VectorXd b = Eigen::VectorXd::Random(12);
  const Eigen::VectorXd u = solver.solve(b);
  Eigen::VectorXd pb = b;
  for (int c = 0; c < 2; ++c) {
    double mean = 0;
    for (int v = 0; v < 12; ++v) mean += solver.components()[v] == c ? b[v] / 6.0 : 0.0;
    for (int v = 0; v < 12; ++v) pb[v] -= solver.components()[v] == c ? mean : 0.0;
  }
  EXPECT_LT((ops.L * u - pb).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(PoissonSolver, AdjointIsTheExactTranspose) {
  for (const auto& [name, mesh, closed] : testing::testMeshes()) {
    SCOPED_TRACE(name);
    const OperatorSet ops = basic(mesh);
    const PoissonSolver solver(ops.L, ops.M);
    const Eigen::MatrixXd a = Eigen::MatrixXd::Random(mesh.numVertices(), 3);
    const Eigen::MatrixXd b = Eigen::MatrixXd::Random(mesh.numVertices(), 3);
    const double lhs = (solver.solve(a).array() * b.array()).sum();
    const double rhs = (a.array() * solver.solveAdjoint(b).array()).sum();
    EXPECT_NEAR(lhs, rhs, 1e-10 * std::abs(lhs));
  }
}

TEST(PoissonSolver, RefusesMismatchedShapes) {
  const OperatorSet ops = basic(testing::testMeshes()[0].mesh);
  const PoissonSolver solver(ops.L, ops.M);
  EXPECT_THROW(solver.solve(Eigen::MatrixXd::Zero(3, 1)), GeometryError);
  EXPECT_THROW(PoissonSolver(ops.L, Eigen::VectorXd::Ones(3)), GeometryError);
}

}  // namespace
}  // namespace meshattn::geometry
