#include "train/training_example.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <nlohmann/json.hpp>

#include "train/training_config.h"

namespace meshattn::train {
namespace {

// A small signals config on the hand (2 test instances), with `data` and `model` fields overridden.
TrainingConfig config(const nlohmann::json& data = nlohmann::json::object(),
                      const nlohmann::json& model = nlohmann::json::object()) {
  nlohmann::json j = {{"task", "signals"},
                      {"name", "key"},
                      {"model",
                       {{"backbone", "poissonnet"},
                        {"width", 16},
                        {"blocks", 2},
                        {"self_attention_blocks", {1}},
                        {"head", "linear"},
                        {"out_channels", 8}}},
                      {"data",
                       {{"character", "characters/hand/left.glb"},
                        {"train", 2},
                        {"validation", 1},
                        {"test", 2},
                        {"seed", 3},
                        {"targets", ""}}},
                      {"training", {{"steps", 10}}}};
  if (!data.is_null()) j["data"].update(data);  // `{}` converts to null
  if (!model.is_null()) j["model"].update(model);
  absl::StatusOr<TrainingConfig> c = parseTrainingConfig(j.dump());
  EXPECT_TRUE(c.ok()) << c.status();
  return c.ok() ? *c : TrainingConfig{};
}

bool sameTestSets(const TrainingSets& a, const TrainingSets& b) {
  if (a.test.size() != b.test.size()) return false;
  for (size_t i = 0; i < a.test.size(); ++i) {
    const TrainingExample &x = a.test[i], &y = b.test[i];
    if (x.label != y.label || x.input.mesh.V.rows() != y.input.mesh.V.rows() || x.input.mesh.V != y.input.mesh.V ||
        !torch::equal(x.target, y.target)) {
      return false;
    }
  }
  return true;
}

TrainingSets testSets(const TrainingConfig& c) {
  absl::StatusOr<TrainingSets> s = buildTrainingSets(c, MESHATTN_DATA_DIR, "", {}, true);
  EXPECT_TRUE(s.ok()) << s.status();
  return s.ok() ? std::move(*s) : TrainingSets{};
}

TEST(TrainingExample, TestSetsKeyIsEqualExactlyWhenTheTestSetsAre) {
  const TrainingConfig base = config();
  const TrainingSets base_sets = testSets(base);
  ASSERT_FALSE(base_sets.test.empty());

  // Training-only fields and the architecture after the input leave the test examples as they are.
  const TrainingConfig training_only =
      config({{"partial_fraction", 0.5}, {"max_removed", 0.2}}, {{"attention_heads", 2}});
  EXPECT_EQ(testSetsKey(training_only), testSetsKey(base));
  EXPECT_TRUE(sameTestSets(testSets(training_only), base_sets));

  // A wider pose range draws other test poses: another key (the old eval key missed this field).
  const TrainingConfig poses = config({{"max_angle_degrees", 45}});
  EXPECT_NE(testSetsKey(poses), testSetsKey(base));
  EXPECT_FALSE(sameTestSets(testSets(poses), base_sets));

  // More signals: other targets.
  EXPECT_NE(testSetsKey(config({}, {{"out_channels", 16}})), testSetsKey(base));

  // Fields are delimited: seed 1 with 16 test instances is not seed 11 with 6.
  EXPECT_NE(testSetsKey(config({{"seed", 1}, {"test", 16}})), testSetsKey(config({{"seed", 11}, {"test", 6}})));
}

}  // namespace
}  // namespace meshattn::train
