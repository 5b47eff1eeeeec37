#include "train/training_config.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

namespace meshattn::train {
namespace {

const char* kModel = R"({"backbone": "poissonnet", "width": 16, "blocks": 2, "head": "linear", "out_channels": 8})";

std::string config(const std::string& training, const std::string& extra = "") {
  return std::string(R"({"task": "signals", "name": "tiny", "model": )") + kModel +
         R"(, "data": {"character": "characters/hand/left.glb"}, "training": )" + training + extra + "}";
}

TEST(TrainingConfig, ParsesFieldsAndKeepsDefaults) {
  const TrainingConfig c = *parseTrainingConfig(config(R"({"steps": 40, "schedule": "step", "step_every": 10})"));
  EXPECT_EQ(c.task, tasks::ModelTask::kSignals);
  EXPECT_EQ(c.training.steps, 40);
  EXPECT_EQ(c.training.schedule, LearningRateSchedule::kStep);
  EXPECT_EQ(c.training.batch_meshes, 4);  // default
  EXPECT_EQ(c.model.width, 16);
  EXPECT_EQ(c.data.train, 48);
  EXPECT_EQ(c.training.max_skipped_in_a_row, 50);  // default
  EXPECT_EQ(parseTrainingConfig(config(R"({"max_skipped_in_a_row": 0})"))->training.max_skipped_in_a_row, 0);
  EXPECT_EQ(c.training.loss_weighting, LossWeighting::kVertex);  // default
  EXPECT_EQ(c.data.targets, "targets");                          // default: data/targets
  EXPECT_EQ(parseTrainingConfig(config(R"({"loss_weighting": "area"})"))->training.loss_weighting,
            LossWeighting::kArea);
  EXPECT_EQ(parseTrainingConfig(config(R"({"loss_weighting": "faces"})")).status().message(),
            "training.loss_weighting: 'faces' is not vertex or area");
}

TEST(TrainingConfig, ParsesTheReTriangulationKindsOfEverySplit) {
  const TrainingConfig defaults = *parseTrainingConfig(config("{}"));
  EXPECT_EQ(defaults.data.train_remeshing, (std::vector<Remeshing>{Remeshing::kOriginal, Remeshing::kRandomRemesh}));
  EXPECT_TRUE(defaults.data.validation_remeshing.empty());  // the test kinds
  EXPECT_EQ(defaults.data.test_remeshing.size(), 4u);
  EXPECT_FALSE(defaults.data.test_every_remeshing);
  std::string text = config("{}");
  text.replace(text.find(R"("character")"), 0,
               R"("train_remeshing": ["original"], "validation_remeshing": ["original"], )"
               R"("test_remeshing": ["original", "isotropic_remesh"], "test_every_remeshing": true, )");
  const TrainingConfig c = *parseTrainingConfig(text);
  EXPECT_EQ(c.data.train_remeshing, std::vector<Remeshing>{Remeshing::kOriginal});
  EXPECT_EQ(c.data.validation_remeshing, std::vector<Remeshing>{Remeshing::kOriginal});
  EXPECT_EQ(c.data.test_remeshing, (std::vector<Remeshing>{Remeshing::kOriginal, Remeshing::kIsotropicRemesh}));
  EXPECT_TRUE(c.data.test_every_remeshing);
  text = config("{}");
  text.replace(text.find(R"("character")"), 0, R"("test_remeshing": ["original", "remeshed"], )");
  EXPECT_EQ(parseTrainingConfig(text).status().message(),
            "data.test_remeshing: 'remeshed' is not original, coarsened, subdivided, variable_density, random_remesh "
            "or isotropic_remesh");
}

TEST(TrainingConfig, RefusesUnknownFieldsAndBadValuesNamingThem) {
  absl::StatusOr<TrainingConfig> c = parseTrainingConfig(config(R"({"stesp": 40})"));
  ASSERT_EQ(c.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(c.status().message().find("'stesp'"), std::string_view::npos) << c.status().message();
  c = parseTrainingConfig(config(R"({"steps": 0})"));
  EXPECT_NE(c.status().message().find("training.steps"), std::string_view::npos) << c.status().message();
  c = parseTrainingConfig(config(R"({"schedule": "linear"})"));
  EXPECT_NE(c.status().message().find("training.schedule"), std::string_view::npos) << c.status().message();
  c = parseTrainingConfig(config(R"({"max_skipped_in_a_row": -1})"));
  EXPECT_NE(c.status().message().find("training.max_skipped_in_a_row"), std::string_view::npos) << c.status().message();
  c = parseTrainingConfig(config(R"({"steps": "many"})"));
  EXPECT_NE(c.status().message().find("training.steps"), std::string_view::npos) << c.status().message();
  // A deform task with a linear head does not fit.
  std::string deform = config("{}");
  deform.replace(deform.find("signals"), 7, "deform");
  c = parseTrainingConfig(deform);
  EXPECT_NE(c.status().message().find("njf"), std::string_view::npos) << c.status().message();
  EXPECT_EQ(parseTrainingConfig("{").status().code(), absl::StatusCode::kInvalidArgument);
}

// Every committed training config (the bundled models' and the experiments') parses, names
// itself after its file, and points at data the fetch scripts provide.
TEST(TrainingConfig, EveryCommittedConfigParses) {
  int checked = 0;
  for (const char* folder : {"models/training", "models/experiments/training"}) {
    for (const auto& entry : std::filesystem::directory_iterator(std::filesystem::path(MESHATTN_SOURCE_DIR) / folder)) {
      if (entry.path().extension() != ".json") continue;
      SCOPED_TRACE(entry.path().string());
      std::ifstream in(entry.path());
      std::stringstream text;
      text << in.rdbuf();
      absl::StatusOr<TrainingConfig> c = parseTrainingConfig(text.str(), entry.path().parent_path().string());
      ASSERT_TRUE(c.ok()) << c.status();
      EXPECT_EQ(c->name, entry.path().stem().string());
      const std::string data = c->task == tasks::ModelTask::kHks ? c->data.meshes : c->data.character;
      EXPECT_TRUE(std::filesystem::exists(std::filesystem::path(MESHATTN_SOURCE_DIR) / "data" / data)) << data;
      if (!c->data.signals_encoder.empty()) {
        EXPECT_TRUE(std::filesystem::exists(std::filesystem::path(MESHATTN_SOURCE_DIR) / c->data.signals_encoder));
      }
      ++checked;
    }
  }
  EXPECT_GT(checked, 60);
}

TEST(TrainingConfig, LearningRateSchedules) {
  TrainingOptions o;
  o.steps = 101;
  o.learning_rate = 1e-2;
  o.final_learning_rate = 1e-4;
  o.warmup_steps = 10;
  EXPECT_NEAR(learningRateAt(o, 0), 1e-2 * 0.1 * (0.5 * (1 + 1)) + 0.0, 1e-4);  // warm-up: a tenth
  EXPECT_NEAR(learningRateAt(o, 50), 1e-4 + 0.5 * (1e-2 - 1e-4), 1e-12);        // cosine midpoint
  EXPECT_NEAR(learningRateAt(o, 100), 1e-4, 1e-12);                             // cosine end
  o.schedule = LearningRateSchedule::kStep;
  o.step_every = 30;
  o.warmup_steps = 0;
  EXPECT_DOUBLE_EQ(learningRateAt(o, 29), 1e-2);
  EXPECT_DOUBLE_EQ(learningRateAt(o, 30), 5e-3);
  EXPECT_DOUBLE_EQ(learningRateAt(o, 95), 1.25e-3);
  o.schedule = LearningRateSchedule::kConstant;
  EXPECT_DOUBLE_EQ(learningRateAt(o, 77), 1e-2);
}

}  // namespace
}  // namespace meshattn::train
