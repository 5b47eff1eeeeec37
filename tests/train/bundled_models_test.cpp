// The bundled models in models/: they load as the server loads them, their cards say how they
// were made, and they reproduce the test metrics their cards record on the first test meshes.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "train/model_evaluation.h"
#include "train/training_config.h"
#include "train/training_example.h"
#include "train/training_record.h"
#include "worker/tasks/model_registry.h"

namespace meshattn::train {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

const tasks::ModelRegistry& registry() {
  static const std::unique_ptr<tasks::ModelRegistry> r = *tasks::ModelRegistry::load(MESHATTN_MODELS_DIR);
  return *r;
}

TEST(BundledModels, LoadWithCompleteCardsOneDefaultPerTaskAndFitTheSizeBudget) {
  const auto& models = registry().models();
  ASSERT_GE(models.size(), 13u);
  std::map<tasks::ModelTask, int> defaults;
  for (const auto& m : models) {
    SCOPED_TRACE(m->card.name);
    if (registry().isDefault(*m)) ++defaults[m->card.task];
    ASSERT_FALSE(m->card.training_json.empty());
    const json t = json::parse(m->card.training_json);
    for (const char* key : {"command", "seed", "steps", "training_seconds", "meshes_per_second", "parameters", "split",
                            "validation_metrics", "test_metrics", "test_examples", "config"}) {
      EXPECT_TRUE(t.contains(key)) << key;
    }
    EXPECT_EQ(t["parameters"].get<int64_t>(), m->parameters);
    EXPECT_TRUE(fs::exists(fs::path(MESHATTN_MODELS_DIR) / (m->card.name + ".md")));
    EXPECT_FALSE(m->card.metrics.empty());
  }
  for (tasks::ModelTask task : {tasks::ModelTask::kSignals, tasks::ModelTask::kDeform, tasks::ModelTask::kHks}) {
    EXPECT_EQ(defaults[task], 1) << tasks::toString(task);
  }
  uintmax_t bytes = 0;
  for (const auto& entry : fs::recursive_directory_iterator(MESHATTN_MODELS_DIR))
    if (entry.is_regular_file()) bytes += entry.file_size();
  EXPECT_LT(bytes, 30u * 1024 * 1024);
}

// Every card's record reads back as a TrainingRecord that writes every one of its fields with the
// same value (an older record may lack an optional field, which is then written with its default),
// and the committed Markdown card is what markdownCard makes of it.
TEST(BundledModels, RecordsRoundTripAndTheMarkdownCardsMatch) {
  for (const auto& m : registry().models()) {
    SCOPED_TRACE(m->card.name);
    absl::StatusOr<TrainingRecord> r = trainingRecordOf(m->card);
    ASSERT_TRUE(r.ok()) << r.status();
    const json written = json::parse(trainingRecordToJson(*r));
    const json original = json::parse(m->card.training_json);
    for (const auto& [key, value] : original.items()) EXPECT_EQ(written.at(key), value) << key;
    for (const auto& [key, value] : written.items()) {
      if (!original.contains(key)) {
        EXPECT_TRUE(key == "record_version" || key == "skipped_steps") << key;
      }
    }
    std::ifstream in(fs::path(MESHATTN_MODELS_DIR) / (m->card.name + ".md"));
    std::stringstream md;
    md << in.rdbuf();
    EXPECT_EQ(markdownCard(m->card, *r), md.str());
  }
}

TEST(BundledModels, ReproduceTheirCardsTestMetricsOnTheFirstTestMeshes) {
  for (const auto& m : registry().models()) {
    SCOPED_TRACE(m->card.name);
    const json t = json::parse(m->card.training_json);
    absl::StatusOr<TrainingConfig> config = parseTrainingConfig(t["config"].dump());
    ASSERT_TRUE(config.ok()) << config.status();
    absl::StatusOr<TrainingSets> sets =
        buildTrainingSets(*config, MESHATTN_DATA_DIR, std::string(MESHATTN_DATA_DIR) + "/cache", {}, true);
    ASSERT_TRUE(sets.ok()) << sets.status();
    std::vector<TrainingExample> examples;
    std::vector<json> expected;
    for (const json& e : t["test_examples"]) {
      for (const TrainingExample& x : sets->test) {
        if (x.label == e["label"].get<std::string>()) {
          examples.push_back(x);
          expected.push_back(e["metrics"]);
        }
      }
    }
    ASSERT_EQ(examples.size(), t["test_examples"].size());
    ASSERT_FALSE(examples.empty());
    nn::MeshModel model = m->model;
    const std::vector<ExampleEvaluation> got = evaluateModel(model, m->card.task, examples);
    for (size_t i = 0; i < got.size(); ++i) {
      for (const auto& [name, value] : expected[i].items()) {
        if (!value.is_number()) continue;
        const double want = value.get<double>();
        EXPECT_NEAR(got[i].metrics.at(name), want, 1e-3 * std::abs(want) + 1e-9) << got[i].label << " " << name;
      }
    }
  }
}

}  // namespace
}  // namespace meshattn::train
