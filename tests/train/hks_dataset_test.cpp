#include "train/hks_dataset.h"

#include <gtest/gtest.h>

#include <map>

#include "tests/scratch_directory.h"
#include "tests/test_meshes.h"
#include "worker/geometry/mesh_validation.h"

namespace meshattn::train {
namespace {

std::vector<std::string> meshes() {
  return {testing::externalDataPath("cgal/cow.off"), testing::externalDataPath("cgal/elephant.off"),
          testing::externalDataPath("cgal/elephant-with-holes.off"), testing::externalDataPath("cgal/camel.off"),
          testing::testDataPath("torus.obj")};
}

HksDatasetOptions small() {
  HksDatasetOptions o;
  o.eigenpairs = 32;
  o.times = 8;
  o.min_vertices = 1000;
  o.max_vertices = 2000;
  return o;
}

TEST(HksDataset, ClosedMeshesAreNormalisedReducedAndLabelled) {
  const HksDataset d = *buildHksDataset(meshes(), small());
  ASSERT_EQ(d.samples.size(), 3u);  // cow, elephant, camel
  ASSERT_EQ(d.skipped.size(), 2u);  // the elephant with holes (open), the torus (288 vertices)
  EXPECT_NE(d.skipped[0].find("not closed"), std::string::npos) << d.skipped[0];
  for (const HksSample& s : d.samples) {
    const geometry::ValidationReport r = geometry::validateMesh(s.mesh);
    EXPECT_NEAR(r.total_area, 1.0, 1e-9) << s.name;
    EXPECT_LE(s.mesh.numVertices(), 2000 + 5) << s.name;
    EXPECT_TRUE(r.isClosed()) << s.name;
    ASSERT_EQ(s.hks.rows(), s.mesh.numVertices());
    ASSERT_EQ(s.hks.cols(), 8);
    EXPECT_GT(s.hks.minCoeff(), 0.0f) << s.name;
    EXPECT_EQ(s.split, hksSplitOf(s.name, small()));
  }
}

TEST(HksDataset, SplitsAreByNameAndTheCacheReproducesTheSamples) {
  HksDatasetOptions o = small();
  int counts[3] = {0, 0, 0};
  for (int k = 0; k < 1000; ++k) ++counts[int(hksSplitOf("mesh" + std::to_string(k), o))];
  EXPECT_NEAR(counts[int(Split::kTest)], 200, 50);
  EXPECT_NEAR(counts[int(Split::kValidation)], 100, 40);
  const std::string dir = testing::scratchDirectory("hks");
  const HksDataset a = *buildHksDataset(meshes(), o, dir);
  const HksDataset b = *buildHksDataset(meshes(), o, dir);
  ASSERT_EQ(a.samples.size(), b.samples.size());
  for (size_t i = 0; i < a.samples.size(); ++i) {
    EXPECT_EQ(a.samples[i].name, b.samples[i].name);
    EXPECT_EQ(a.samples[i].hks, b.samples[i].hks);
    EXPECT_EQ(a.samples[i].mesh.F, b.samples[i].mesh.F);
  }
}

TEST(HksDataset, ShapeGroupsKeepAMeshsVariantsTogether) {
  EXPECT_EQ(hksShapeGroup("refined_elephant"), "elephant");
  EXPECT_EQ(hksShapeGroup("elephant-with-holes"), "elephant");
  EXPECT_EQ(hksShapeGroup("elephant"), "elephant");
  EXPECT_EQ(hksShapeGroup("bunny00"), "bunny");
  EXPECT_EQ(hksShapeGroup("rotor_small"), "rotor");
  EXPECT_EQ(hksShapeGroup("ChineseDragon-10kv"), "chinesedragon");
  EXPECT_EQ(hksShapeGroup("3torus"), "3torus");
  EXPECT_EQ(hksShapeGroup("knot1"), "knot");
}

TEST(HksDataset, KFoldsTestEveryMeshOnceWithItsVariants) {
  std::vector<std::string> paths = meshes();
  for (const char* extra : {"cgal/refined_elephant.off", "cgal/bunny00.off", "cgal/homer.off", "cgal/man.off"}) {
    paths.push_back(testing::externalDataPath(extra));
  }
  HksDatasetOptions o = small();
  o.folds = 3;
  std::map<std::string, int> tested, validated;
  size_t usable = 0;
  for (int fold = 0; fold < 3; ++fold) {
    o.fold = fold;
    const HksDataset d = *buildHksDataset(paths, o);
    usable = d.samples.size();
    std::map<std::string, Split> split_of_group;
    for (const HksSample& s : d.samples) {
      if (s.split == Split::kTest) ++tested[s.name];
      if (s.split == Split::kValidation) ++validated[s.name];
      // Variants of one shape share their split.
      const auto [it, inserted] = split_of_group.emplace(hksShapeGroup(s.name), s.split);
      EXPECT_EQ(it->second, s.split) << s.name;
    }
    EXPECT_FALSE(d.split(Split::kTrain).empty()) << fold;
  }
  EXPECT_EQ(usable, 7u);             // cow, elephant, camel, refined_elephant, bunny00, homer, man
  ASSERT_EQ(tested.size(), usable);  // every mesh tested, once
  for (const auto& [name, times] : tested) EXPECT_EQ(times, 1) << name;
  for (const auto& [name, times] : validated) EXPECT_EQ(times, 1) << name;
  EXPECT_EQ(validated.size(), usable);
  o.folds = 2;
  EXPECT_EQ(buildHksDataset(paths, o).status().code(), absl::StatusCode::kInvalidArgument);
  o.folds = 3;
  o.fold = 3;
  EXPECT_EQ(buildHksDataset(paths, o).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace meshattn::train
