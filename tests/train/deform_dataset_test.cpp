#include "train/deform_dataset.h"

#include <gtest/gtest.h>

#include "tests/scratch_directory.h"
#include "tests/train/test_characters.h"

namespace meshattn::train {
namespace {

using testing::hand;

DeformDatasetOptions small(bool arbitrary) {
  DeformDatasetOptions o;
  o.sampling.train = 6;
  o.sampling.validation = 2;
  o.sampling.test = 3;
  o.arbitrary_source = arbitrary;
  return o;
}

TEST(DeformDataset, PairsAreLbsOfTheirPosesWithTheTemplateConnectivity) {
  for (bool arbitrary : {false, true}) {
    const DeformDataset d = *buildDeformDataset(hand(), small(arbitrary));
    ASSERT_EQ(d.samples.size(), 11u);
    for (const DeformSample& s : d.samples) {
      EXPECT_EQ(s.source.F, hand().rest.F);
      EXPECT_EQ(s.target.rows(), hand().rest.numVertices());
      EXPECT_EQ(s.target_pose.rows(), hand().numJoints());
      EXPECT_EQ(s.source_pose.isZero(), !arbitrary);
      EXPECT_GT((s.target - s.source.V).rowwise().norm().maxCoeff(), 1e-4);  // the pose moves the hand
    }
    EXPECT_EQ(d.split(Split::kTrain).size(), 6u);
    EXPECT_EQ(d.split(Split::kTest).size(), 3u);
  }
}

TEST(DeformDataset, FingerVerticesAreTheFingers) {
  const std::vector<char> f = fingerVertices(hand());
  const int64_t n = std::count(f.begin(), f.end(), 1);
  EXPECT_GT(n, hand().rest.numVertices() / 4);  // most of a hand is fingers
  EXPECT_LT(n, hand().rest.numVertices());      // the palm and wrist are not
}

TEST(DeformDataset, DeterministicAndCached) {
  const std::string dir = testing::scratchDirectory("deform");
  const DeformDataset a = *buildDeformDataset(hand(), small(true), dir);
  const DeformDataset b = *buildDeformDataset(hand(), small(true), dir);  // from the cache
  const DeformDataset c = *buildDeformDataset(hand(), small(true));
  for (size_t i = 0; i < a.samples.size(); ++i) {
    EXPECT_EQ(a.samples[i].target, b.samples[i].target);
    EXPECT_EQ(a.samples[i].target_pose, c.samples[i].target_pose);
    EXPECT_EQ(a.samples[i].source.V, b.samples[i].source.V);
  }
  for (const DeformSample* x : a.split(Split::kTrain))
    for (const DeformSample* y : a.split(Split::kTest)) EXPECT_GT((x->target_pose - y->target_pose).norm(), 1e-6);
}

}  // namespace
}  // namespace meshattn::train
