// Closest points on a surface: analytic cases of the point-triangle query, and the hierarchy's
// answer equal to a scan of every face on all committed meshes.
#include "train/surface_projection.h"

#include <gtest/gtest.h>

#include <random>

#include "tests/test_meshes.h"
#include "worker/geometry/icosphere.h"

namespace meshattn::train {
namespace {

TEST(ClosestOnTriangle, FindsTheFootTheEdgeOrTheCorner) {
  const Eigen::Vector3d a(0, 0, 0), b(2, 0, 0), c(0, 2, 0);
  // Above the interior: the foot of the perpendicular.
  EXPECT_LT((closestOnTriangle({0.5, 0.5, 3}, a, b, c) - Eigen::Vector3d(0.5, 0.25, 0.25)).norm(), 1e-15);
  // Beyond a corner: the corner.
  EXPECT_EQ(closestOnTriangle({-1, -1, 1}, a, b, c), Eigen::Vector3d(1, 0, 0));
  EXPECT_EQ(closestOnTriangle({3, -0.5, 0}, a, b, c), Eigen::Vector3d(0, 1, 0));
  EXPECT_EQ(closestOnTriangle({-0.5, 3, 0}, a, b, c), Eigen::Vector3d(0, 0, 1));
  // Beyond an edge: the point of the edge.
  EXPECT_LT((closestOnTriangle({1, -1, 0}, a, b, c) - Eigen::Vector3d(0.5, 0.5, 0)).norm(), 1e-15);
  EXPECT_LT((closestOnTriangle({2, 2, 0}, a, b, c) - Eigen::Vector3d(0, 0.5, 0.5)).norm(), 1e-15);
  EXPECT_LT((closestOnTriangle({-1, 0.5, 0}, a, b, c) - Eigen::Vector3d(0.75, 0, 0.25)).norm(), 1e-15);
  // Degenerate (collinear corners): a point of the longest edge.
  const Eigen::Vector3d w = closestOnTriangle({1, 1, 0}, a, b, {1, 0, 0});
  EXPECT_NEAR(w.sum(), 1.0, 1e-15);
  EXPECT_GE(w.minCoeff(), 0.0);
  EXPECT_LT((w[0] * a + w[1] * b + w[2] * Eigen::Vector3d(1, 0, 0) - Eigen::Vector3d(1, 0, 0)).norm(), 1e-15);
}

// The closest point by a scan of every face.
double scanDistance(const geometry::SurfaceMesh& s, const Eigen::Vector3d& q) {
  double best = std::numeric_limits<double>::infinity();
  for (int64_t f = 0; f < s.numFaces(); ++f) {
    const Eigen::Vector3d a = s.V.row(s.F(f, 0)), b = s.V.row(s.F(f, 1)), c = s.V.row(s.F(f, 2));
    const Eigen::Vector3d w = closestOnTriangle(q, a, b, c);
    best = std::min(best, (w[0] * a + w[1] * b + w[2] * c - q).squaredNorm());
  }
  return best;
}

TEST(SurfaceProjection, EqualsAScanOfEveryFaceOnEveryMesh) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> normal(0.0, 1.0);
  for (const auto& m : testing::testMeshes()) {
    const SurfaceProjection projection(m.mesh);
    const Eigen::Vector3d centre = m.mesh.V.colwise().mean().transpose();
    const double radius = (m.mesh.V.rowwise() - centre.transpose()).rowwise().norm().maxCoeff();
    for (int i = 0; i < 200; ++i) {
      const Eigen::Vector3d q = centre + 1.5 * radius * Eigen::Vector3d(normal(rng), normal(rng), normal(rng)) / 2.0;
      const SurfaceProjection::Hit hit = projection.project(q);
      ASSERT_GE(hit.point.face, 0) << m.name;
      EXPECT_NEAR(hit.squared_distance, scanDistance(m.mesh, q), 1e-12 * radius * radius) << m.name;
      EXPECT_NEAR(hit.squared_distance, (hit.position - q).squaredNorm(), 1e-12 * radius * radius) << m.name;
      EXPECT_LT((evaluate(m.mesh, hit.point).transpose() - hit.position).norm(), 1e-12 * radius) << m.name;
      EXPECT_GE(hit.point.barycentric.minCoeff(), 0.0) << m.name;
      EXPECT_NEAR(hit.point.barycentric.sum(), 1.0, 1e-12) << m.name;
    }
    // A point of the surface projects onto itself.
    for (int64_t f = 0; f < m.mesh.numFaces(); f += 7) {
      const SurfacePoint p{int32_t(f), Eigen::Vector3d(0.2, 0.3, 0.5)};
      const Eigen::Vector3d x = evaluate(m.mesh, p).transpose();
      EXPECT_LT(projection.project(x).squared_distance, 1e-24 * radius * radius) << m.name;
    }
  }
}

TEST(SurfaceProjection, ProjectNearFindsTheClosestPointAroundAFaceAndWidensAtItsEdge) {
  const geometry::SurfaceMesh sphere = geometry::icosphere(3);
  const SurfaceProjection projection(sphere);
  std::mt19937_64 rng(3);
  std::normal_distribution<double> normal(0.0, 0.05);
  for (int32_t f = 0; f < sphere.numFaces(); f += 13) {
    // A point a little off the face's centre: the closest point is near it, the global one.
    const Eigen::Vector3d centre = evaluate(sphere, {f, Eigen::Vector3d::Constant(1.0 / 3)}).transpose();
    const Eigen::Vector3d q = 1.01 * centre + Eigen::Vector3d(normal(rng), normal(rng), normal(rng));
    EXPECT_NEAR(projection.projectNear(q, f, 3).squared_distance, projection.project(q).squared_distance, 1e-15);
    // A point three or four edges away: the one-ring region's edge is nearest at first, and the
    // search widens until it holds the point itself.
    for (int32_t g = 0; g < sphere.numFaces(); ++g) {
      const Eigen::Vector3d p = evaluate(sphere, {g, Eigen::Vector3d::Constant(1.0 / 3)}).transpose();
      const double d = (p - centre).norm();
      if (d < 0.45 || d > 0.6) continue;
      EXPECT_LT(projection.projectNear(p, f, 1).squared_distance, 1e-24) << f << " to " << g;
      break;
    }
  }
  EXPECT_THROW(projection.projectNear({0, 0, 1}, -1, 2), std::invalid_argument);
  EXPECT_THROW(projection.projectNear({0, 0, 1}, int32_t(sphere.numFaces()), 2), std::invalid_argument);
}

TEST(SurfaceProjection, RefusesAnEmptySurfaceAndHandlesOneFace) {
  geometry::SurfaceMesh empty;
  empty.V = Eigen::MatrixXd::Zero(3, 3);
  EXPECT_THROW(SurfaceProjection{empty}, std::invalid_argument);
  geometry::SurfaceMesh one;
  one.V = (Eigen::MatrixXd(3, 3) << 0, 0, 0, 1, 0, 0, 0, 1, 0).finished();
  one.F = (geometry::Faces(1, 3) << 0, 1, 2).finished();
  const SurfaceProjection::Hit hit = SurfaceProjection(one).project({0.25, 0.25, 2});
  EXPECT_EQ(hit.point.face, 0);
  EXPECT_NEAR(hit.squared_distance, 4.0, 1e-15);
}

}  // namespace
}  // namespace meshattn::train
