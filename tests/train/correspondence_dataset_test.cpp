#include "train/correspondence_dataset.h"

#include <gtest/gtest.h>

#include <set>

#include "tests/test_meshes.h"
#include "tests/train/test_characters.h"
#include "worker/geometry/connected_components.h"
#include "worker/geometry/mass.h"

namespace meshattn::train {
namespace {

using testing::hand;

CorrespondenceDatasetOptions small(PartialCut partial) {
  CorrespondenceDatasetOptions o;
  o.sampling.train = 2;
  o.sampling.validation = 1;
  o.sampling.test = 3;
  o.partial = partial;
  return o;
}

TEST(CorrespondenceDataset, PointsOfBothMeshesLieOnTheirPosedSurfaces) {
  const CorrespondenceDataset d = *buildCorrespondenceDataset(hand(), small(PartialCut::kNone));
  ASSERT_EQ(d.pairs.size(), 6u);
  for (const CorrespondencePair& p : d.pairs) {
    ASSERT_EQ(p.b_points.size(), size_t(p.b.numVertices()));
    ASSERT_EQ(p.a_points.size(), size_t(p.a.numVertices()));
    const geometry::SurfaceMesh a_full{p.a_surface, d.template_faces};
    for (int64_t v = 0; v < p.a.numVertices(); ++v) {
      EXPECT_LT((evaluate(a_full, p.a_points[size_t(v)]) - p.a.V.row(v)).norm(), 1e-9);
    }
    EXPECT_NE(p.a.F, hand().rest.F);  // re-triangulated
  }
}

TEST(CorrespondenceDataset, PartialPairsKeepTheFullPairsInstancesAndRemoveUpToTheBound) {
  const CorrespondenceDataset full = *buildCorrespondenceDataset(hand(), small(PartialCut::kNone));
  for (const PartialCut cut : {PartialCut::kRandomFaces, PartialCut::kPatches}) {
    SCOPED_TRACE(toString(cut));
    const CorrespondenceDataset partial = *buildCorrespondenceDataset(hand(), small(cut));
    ASSERT_EQ(full.pairs.size(), partial.pairs.size());
    for (size_t i = 0; i < full.pairs.size(); ++i) {
      const CorrespondencePair &f = full.pairs[i], &p = partial.pairs[i];
      EXPECT_EQ(f.a.V, p.a.V);
      EXPECT_EQ(f.a_surface, p.a_surface);
      EXPECT_EQ(f.a.F, p.a.F);
      EXPECT_GE(p.removed_fraction, 0.0);
      EXPECT_LE(p.removed_fraction, 0.3 + 0.05);
      EXPECT_LE(p.b.numVertices(), f.b.numVertices());
      // B's partial vertices are vertices of the full B, with their points.
      std::set<std::pair<int32_t, double>> full_points;
      for (const SurfacePoint& q : f.b_points) full_points.insert({q.face, q.barycentric(0)});
      for (const SurfacePoint& q : p.b_points) EXPECT_TRUE(full_points.count({q.face, q.barycentric(0)}));
      EXPECT_EQ(geometry::vertexComponents(p.b.F, p.b.numVertices()).count, 1);  // one component kept
      EXPECT_LT(p.b.numFaces(), f.b.numFaces());                                 // the draws here all remove some faces
    }
  }
}

TEST(CorrespondenceDataset, IsDeterministic) {
  const CorrespondenceDataset a = *buildCorrespondenceDataset(hand(), small(PartialCut::kPatches));
  const CorrespondenceDataset b = *buildCorrespondenceDataset(hand(), small(PartialCut::kPatches));
  for (size_t i = 0; i < a.pairs.size(); ++i) {
    EXPECT_EQ(a.pairs[i].a.V, b.pairs[i].a.V);
    EXPECT_EQ(a.pairs[i].b.F, b.pairs[i].b.F);
  }
}

TEST(GeodesicErrors, TheTrueMapHasZeroErrorAndAKnownMapOnAPlaneItsEuclideanError) {
  // The true map: every vertex of B matched with its own true point.
  const CorrespondenceDataset d = *buildCorrespondenceDataset(hand(), small(PartialCut::kNone));
  const CorrespondencePair& p = d.pairs[0];
  const geometry::SurfaceMesh a_full{p.a_surface, d.template_faces};
  const Eigen::VectorXd zero = geodesicErrors(a_full, p.b_points, p.b_points);
  EXPECT_LT(zero.maxCoeff(), 1e-12);
  // Matching every vertex of B to vertex 0 of A: errors are A's distances from that point.
  const Eigen::VectorXd far = geodesicErrors(d, p, std::vector<int64_t>(p.b_points.size(), 0));
  EXPECT_GT(far.maxCoeff(), 0.3);  // across the hand, in units of sqrt(area)
  EXPECT_THROW(geodesicErrors(d, p, {0}), std::invalid_argument);

  // A flat 1 x 1 grid: geodesics are straight, so shifting each point by (0.25, 0) costs 0.25
  // (area 1); the heat method's smoothing stays within a few percent.
  const int n = 24;
  geometry::SurfaceMesh grid;
  grid.V.resize((n + 1) * (n + 1), 3);
  grid.F.resize(2 * n * n, 3);
  for (int i = 0; i <= n; ++i)
    for (int j = 0; j <= n; ++j) grid.V.row(i * (n + 1) + j) << double(j) / n, double(i) / n, 0.0;
  for (int i = 0, f = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) {
      const int a = i * (n + 1) + j;
      grid.F.row(f++) << a, a + 1, a + n + 2;
      grid.F.row(f++) << a, a + n + 2, a + n + 1;
    }
  }
  std::vector<SurfacePoint> truth, shifted;
  for (int i = 6; i <= 18; i += 4) {
    for (int j = 4; j <= 12; j += 4) {
      const int v = i * (n + 1) + j, w = i * (n + 1) + j + 6;  // 6 cells = 0.25 to the right
      truth.push_back({2 * (i * n + j), Eigen::Vector3d(1, 0, 0)});
      ASSERT_EQ(grid.F(truth.back().face, 0), v);
      shifted.push_back({2 * (i * n + j + 6), Eigen::Vector3d(1, 0, 0)});
      ASSERT_EQ(grid.F(shifted.back().face, 0), w);
    }
  }
  const Eigen::VectorXd e = geodesicErrors(grid, truth, shifted);
  for (Eigen::Index k = 0; k < e.size(); ++k) EXPECT_NEAR(e(k), 0.25, 0.25 * 0.05) << k;
  EXPECT_THROW(geodesicErrors(grid, truth, {}), std::invalid_argument);
}

}  // namespace
}  // namespace meshattn::train
