#include "train/shape_variation.h"

#include <gtest/gtest.h>

#include "tests/train/test_characters.h"

namespace meshattn::train {
namespace {

using testing::hand;

TEST(ShapeVariation, TheIdentityShapeChangesNothing) {
  const SkinnedCharacter v = applyShape(hand(), identityShape(hand()));
  EXPECT_LT((v.rest.V - hand().rest.V).cwiseAbs().maxCoeff(), 1e-12);
  for (int j = 0; j < v.numJoints(); ++j)
    EXPECT_LT((v.joints[j].bind_global - hand().joints[j].bind_global).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(ShapeVariation, AVariedCharacterStillPosesFromItsOwnRest) {
  std::mt19937_64 rng(7);
  const SkinnedCharacter v = applyShape(hand(), randomShape(hand(), rng));
  EXPECT_TRUE(validateCharacter(v).ok());
  EXPECT_GT((v.rest.V - hand().rest.V).rowwise().norm().maxCoeff(), 1e-4);
  EXPECT_LT((*poseVertices(v, Pose::Zero(v.numJoints(), 3)) - v.rest.V).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_EQ(v.rest.F, hand().rest.F);  // same connectivity: vertex i corresponds to vertex i
}

TEST(ShapeVariation, LongerFingerBoneMovesOnlyItsSubtree) {
  ShapeVariation s = identityShape(hand());
  const int j = hand().jointIndex("index-finger-phalanx-intermediate");
  ASSERT_GE(j, 0);
  s.bone_length[size_t(j)] = 1.3;
  const SkinnedCharacter v = applyShape(hand(), s);
  std::vector<char> below(size_t(hand().numJoints()), 0);
  for (int q = 0; q < hand().numJoints(); ++q) {
    const int p = hand().joints[size_t(q)].parent;
    below[size_t(q)] = q == j || (p >= 0 && below[size_t(p)]);
  }
  for (int64_t i = 0; i < hand().rest.numVertices(); ++i) {
    double w = 0;
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(hand().weights, i); it; ++it)
      if (below[size_t(it.col())]) w += it.value();
    if (w == 0) {
      EXPECT_LT((v.rest.V.row(i) - hand().rest.V.row(i)).norm(), 1e-12) << i;
    }
  }
}

TEST(ShapeVariation, AnisotropicScaleScalesTheBoundingBox) {
  ShapeVariation s = identityShape(hand());
  s.anisotropic = Eigen::Vector3d(1.1, 0.9, 1.0);
  const SkinnedCharacter v = applyShape(hand(), s);
  const auto a = geometry::boundingBox(hand().rest.V), b = geometry::boundingBox(v.rest.V);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(b.max[k] - b.min[k], s.anisotropic[k] * (a.max[k] - a.min[k]), 1e-12);
}

TEST(RandomPose, StaysWithinTheAngleAndIsDeterministic) {
  std::mt19937_64 a(3), b(3);
  const Pose p = randomPose(hand(), a), q = randomPose(hand(), b);
  EXPECT_EQ(p, q);
  for (int j = 0; j < hand().numJoints(); ++j) EXPECT_LE(p.row(j).norm(), 0.5236 + 1e-12);
  EXPECT_EQ(p.row(0).norm(), 0.0);  // the root stays
  EXPECT_GT(p.norm(), 0.1);
  // A band [min, max]: every moved joint's angle inside it (joints limited below min reach their limit).
  PoseSamplerOptions band;
  band.min_angle_radians = 0.5236;
  band.max_angle_radians = 0.7854;
  std::mt19937_64 c(3);
  const Pose r = randomPose(hand(), c, band);
  int in_band = 0;
  for (int j = 1; j < hand().numJoints(); ++j) {
    const double limit = hand().joints[size_t(j)].limit_radians;
    EXPECT_LE(r.row(j).norm(), std::min(0.7854, limit) + 1e-12) << j;
    EXPECT_GE(r.row(j).norm(), std::min(0.5236, limit) - 1e-12) << j;
    in_band += r.row(j).norm() >= 0.5236 - 1e-12;
  }
  EXPECT_GT(in_band, hand().numJoints() / 2);
}

}  // namespace
}  // namespace meshattn::train
