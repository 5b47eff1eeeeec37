#include "worker/geometry/mollification.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>

#include "worker/geometry/geometry_error.h"
#include "worker/geometry/laplacian.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::geometry {
namespace {

// A fan around vertex 0 with one collinear (zero-area) face and one needle.
SurfaceMesh dirtyFan() {
  SurfaceMesh m;
  m.V.resize(6, 3);
  m.V << 0, 0, 0, 1, 0, 0, 0, 1, 0, -1, 0, 0, 0, -1, 0, 2, 0, 0;
  m.F.resize(5, 3);
  m.F << 0, 1, 2, 0, 2, 3, 0, 3, 4, 0, 4, 1, 0, 1, 5;  // the last face is collinear
  return m;
}

TEST(Mollification, MakesEveryTriangleStrict) {
  const SurfaceMesh m = dirtyFan();
  const EdgeLengths l = faceEdgeLengths(m.V, m.F);
  const MollifiedLengths ml = mollifyEdgeLengths(l);
  EXPECT_GT(ml.epsilon, 0.0);
  const double delta = 1e-5 * l.mean();
  for (int64_t f = 0; f < ml.lengths.rows(); ++f)
    for (int c = 0; c < 3; ++c)
      EXPECT_GE(ml.lengths(f, (c + 1) % 3) + ml.lengths(f, (c + 2) % 3) - ml.lengths(f, c), delta * (1 - 1e-9));
  EXPECT_GT(faceAreas(ml.lengths).minCoeff(), 0.0);
}

TEST(Mollification, LeavesGoodMeshesAlone) {
  EdgeLengths l(1, 3);
  l << 1, 1, 1;
  EXPECT_EQ(mollifyEdgeLengths(l).epsilon, 0.0);
}

TEST(Mollification, RobustModeGivesFinitePsdOperatorsStrictModeRefuses) {
  const SurfaceMesh m = dirtyFan();
  OperatorOptions strict;
  strict.eigen.k = 0;
  EXPECT_THROW(computeOperators(m, strict), GeometryError);
  OperatorOptions robust = strict;
  robust.mode = OperatorMode::kRobust;
  const OperatorSet ops = computeOperators(m, robust);
  const Eigen::MatrixXd L = ops.L;
  EXPECT_TRUE(L.allFinite());
  EXPECT_GT(Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(L).eigenvalues().minCoeff(), -1e-9);
  EXPECT_LT((ops.L * Eigen::VectorXd::Ones(6)).cwiseAbs().maxCoeff(), 1e-6 * L.cwiseAbs().maxCoeff());
  EXPECT_TRUE(ops.M.allFinite());
  EXPECT_GT(ops.M.minCoeff(), 0.0);
}

TEST(Mollification, RobustModeDropsRepeatedIndexFaces) {
  SurfaceMesh m = dirtyFan();
  m.F.conservativeResize(6, 3);
  m.F.row(5) << 1, 1, 2;
  OperatorOptions robust;
  robust.mode = OperatorMode::kRobust;
  robust.eigen.k = 0;
  EXPECT_EQ(computeOperators(m, robust).faces.rows(), 5);
  OperatorOptions strict = robust;
  strict.mode = OperatorMode::kStrict;
  try {
    computeOperators(m, strict);
    FAIL();
  } catch (const GeometryError& e) {
    EXPECT_EQ(std::string(e.what()), "face 5 repeats a vertex index; robust mode drops such faces");
  }
}

}  // namespace
}  // namespace meshattn::geometry
