#include "worker/geometry/heat_geodesics.h"

#include <gtest/gtest.h>

#include <cmath>

#include "tests/test_meshes.h"
#include "worker/geometry/geometry_error.h"
#include "worker/geometry/icosphere.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::geometry {
namespace {

HeatGeodesicSolver solverFor(const OperatorSet& ops) {
  return HeatGeodesicSolver(ops.L, ops.M, ops.G, ops.face_areas, ops.meanEdgeLength());
}

OperatorSet basic(const SurfaceMesh& m) { return testing::basicOperators(m); }

// Stated tolerance: on a 10,242-vertex unit icosphere the heat method (t = h^2) is within 2% of
// pi in mean relative error over all vertices, and within 0.05 absolute everywhere.
TEST(HeatGeodesics, MatchGreatCircleDistanceOnTheSphere) {
  const SurfaceMesh s = icosphere(5);
  const OperatorSet ops = basic(s);
  const HeatGeodesicSolver solver = solverFor(ops);
  const std::vector<int64_t> sources = {0, 17, 4000};
  const Eigen::MatrixXd d = solver.distances(sources);
  for (size_t k = 0; k < sources.size(); ++k) {
    const Eigen::RowVector3d p = s.V.row(sources[k]);
    double max_abs = 0, sum_rel = 0;
    int counted = 0;
    for (int64_t v = 0; v < s.numVertices(); ++v) {
      const double exact = std::acos(std::clamp(p.dot(s.V.row(v)), -1.0, 1.0));
      max_abs = std::max(max_abs, std::abs(d(v, k) - exact));
      if (exact > 0.1) {
        sum_rel += std::abs(d(v, k) - exact) / exact;
        ++counted;
      }
    }
    EXPECT_LT(max_abs, 0.05);
    EXPECT_LT(sum_rel / counted, 0.02);
    EXPECT_EQ(d(sources[k], k), 0.0);
  }
}

TEST(HeatGeodesics, OtherComponentsAreMarkedAndSourcesChecked) {
  const OperatorSet ops = basic(testing::testMeshes()[2].mesh);  // two octahedra
  const HeatGeodesicSolver solver = solverFor(ops);
  const Eigen::VectorXd d = solver.distance(0);
  for (int v = 0; v < 6; ++v) EXPECT_GE(d[v], 0.0);
  for (int v = 6; v < 12; ++v) EXPECT_EQ(d[v], -1.0);
  EXPECT_THROW(solver.distance(12), GeometryError);
}

TEST(HeatGeodesics, RigidMotionInvariance) {
  const SurfaceMesh t = testing::testMeshes()[0].mesh;
  SurfaceMesh moved = t;
  moved.V = testing::rigidMotion(t.V, 5);
  const Eigen::VectorXd a = solverFor(basic(t)).distance(10), b = solverFor(basic(moved)).distance(10);
  EXPECT_LT((a - b).cwiseAbs().maxCoeff(), 1e-8);
}

}  // namespace
}  // namespace meshattn::geometry
