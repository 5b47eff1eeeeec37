// The training run and the evaluation protocols as library code, on a tiny signals model of the
// hand: what the run writes (package, card, record, Markdown, log), how it resumes, and what each
// table measures, each metric recomputed here from the model's own predictions.
#include "train/training_run.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "tests/scratch_directory.h"
#include "train/evaluation_metrics.h"
#include "train/evaluation_protocols.h"
#include "worker/nn/model_package.h"

namespace meshattn::train {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::string readFile(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// 4 test instances: one of each re-triangulation kind (index % 4), so every robustness column has one.
constexpr char kTinyConfig[] = R"({"task": "signals", "name": "tiny", "description": "a tiny test model",
  "model": {"backbone": "poissonnet", "width": 16, "blocks": 2, "self_attention_blocks": [1],
            "head": "linear", "out_channels": 8},
  "data": {"character": "characters/hand/left.glb", "train": 4, "validation": 2, "test": 4, "seed": 3,
           "targets": ""},
  "training": {"steps": 6, "batch_meshes": 2, "learning_rate": 0.01, "warmup_steps": 2, "threads": 1,
               "validate_every": 3, "checkpoint_every": 3, "log_every": 2}})";

// The evaluator of the models a test trained into `models`, on the fetched data, without a cache.
absl::StatusOr<std::unique_ptr<ModelEvaluator>> evaluator(const std::string& models) {
  EvaluationOptions o;
  o.models = models;
  o.data = MESHATTN_DATA_DIR;
  o.cache = "";
  return ModelEvaluator::open(o);
}

class TrainingRun : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string(testing::scratchDirectory("training_run"));
    options_ = new TrainingRunOptions;
    options_->config_path = *dir_ + "/tiny.json";
    std::ofstream(options_->config_path) << kTinyConfig;
    options_->task = "signals";
    options_->out = *dir_ + "/models";
    options_->data = MESHATTN_DATA_DIR;
    options_->cache = "";
    options_->work = *dir_ + "/work";
    absl::StatusOr<TrainingConfig> config = loadTrainingRunConfig(*options_);
    ASSERT_TRUE(config.ok()) << config.status();
    absl::StatusOr<TrainingRunResult> run = runTraining(*config, *options_, 1);
    ASSERT_TRUE(run.ok()) << run.status();
    result_ = new TrainingRunResult(*std::move(run));
  }
  static void TearDownTestSuite() {
    delete result_;
    delete options_;
    delete dir_;
  }
  static std::string* dir_;
  static TrainingRunOptions* options_;
  static TrainingRunResult* result_;
};
std::string* TrainingRun::dir_ = nullptr;
TrainingRunOptions* TrainingRun::options_ = nullptr;
TrainingRunResult* TrainingRun::result_ = nullptr;

TEST_F(TrainingRun, WritesThePackageTheCardsAndARecordThatRoundTrips) {
  const TrainingRecord& r = result_->record;
  EXPECT_EQ(r.command, "build/bin/meshattn-train --task signals --config " + options_->config_path);
  EXPECT_EQ(r.steps, 6);
  EXPECT_GE(r.best_step, 1);
  EXPECT_LE(r.best_step, 6);
  EXPECT_EQ(r.split.train, 4);
  EXPECT_EQ(r.split.validation, 2);
  EXPECT_EQ(r.split.test, 4);
  EXPECT_EQ(r.data.source, "characters/hand/left.glb");
  EXPECT_EQ(r.data.seed, 3u);
  EXPECT_EQ(r.architecture, "poissonnet+sa");
  EXPECT_EQ(r.test_examples.size(), 3u);
  // Every test example is scored in the record, with its instance and re-triangulation kind.
  ASSERT_EQ(r.test_scores.size(), 4u);
  for (size_t i = 0; i < r.test_examples.size(); ++i) {
    EXPECT_EQ(r.test_scores[i].label, r.test_examples[i].label);
    EXPECT_EQ(r.test_scores[i].metrics, r.test_examples[i].metrics);
  }
  for (const TrainingRecord::Score& s : r.test_scores) {
    EXPECT_EQ(s.label, "test " + std::to_string(s.instance) + " " + s.variant);
    EXPECT_GE(s.instance, 6);  // after the 4 training and 2 validation instances
  }
  EXPECT_EQ(r.config["model"]["width"], 16);
  EXPECT_TRUE(fs::exists(fs::path(options_->out) / "tiny.meshattn"));
  EXPECT_EQ(readFile(fs::path(options_->out) / "tiny.md"), markdownCard(result_->card, r));
  EXPECT_EQ(result_->card.metrics.at("test_psnr_db"), r.test_metrics.at("psnr_db"));

  // The card as the server loads it carries the same record.
  absl::StatusOr<std::unique_ptr<tasks::ModelRegistry>> registry = tasks::ModelRegistry::load(options_->out);
  ASSERT_TRUE(registry.ok()) << registry.status();
  absl::StatusOr<std::shared_ptr<const tasks::ServedModel>> m = (*registry)->find("tiny");
  ASSERT_TRUE(m.ok());
  EXPECT_EQ((*m)->parameters, r.parameters);
  absl::StatusOr<TrainingRecord> back = trainingRecordOf((*m)->card);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(trainingRecordToJson(*back), trainingRecordToJson(r));
  EXPECT_EQ(json::parse(trainingRecordToJson(r))["record_version"], TrainingRecord::kVersion);

  // The log: steps every 2, validations every 3, then the final evaluation.
  std::ifstream log(fs::path(options_->work) / "tiny.log.jsonl");
  std::map<std::string, int> events;
  for (std::string line; std::getline(log, line);) ++events[json::parse(line)["event"].get<std::string>()];
  EXPECT_EQ(events["step"], 3);
  EXPECT_EQ(events["validation"], 2);
  EXPECT_EQ(events["done"], 1);
}

TEST_F(TrainingRun, AResumedFinishedRunTakesNoStepAndWritesTheSameModel) {
  TrainingRunOptions again = *options_;
  again.resume = true;
  again.out = *dir_ + "/again";
  absl::StatusOr<TrainingConfig> config = loadTrainingRunConfig(again);
  ASSERT_TRUE(config.ok());
  absl::StatusOr<TrainingRunResult> run = runTraining(*config, again, 1);
  ASSERT_TRUE(run.ok()) << run.status();
  EXPECT_EQ(run->record.best_step, result_->record.best_step);
  EXPECT_EQ(run->record.test_metrics, result_->record.test_metrics);
}

TEST_F(TrainingRun, ConfigProblemsAreNamed) {
  TrainingRunOptions o = *options_;
  o.task = "deform";
  EXPECT_EQ(loadTrainingRunConfig(o).status().message(), "--task deform but " + o.config_path + " is a signals config");
  o = *options_;
  o.steps = 0;
  EXPECT_EQ(loadTrainingRunConfig(o).status().message(), "--steps must be a positive integer");
  o = *options_;
  o.config_path = *dir_ + "/missing.json";
  EXPECT_EQ(loadTrainingRunConfig(o).status().code(), absl::StatusCode::kNotFound);
  o = *options_;
  o.steps = 9;
  absl::StatusOr<TrainingConfig> c = loadTrainingRunConfig(o);
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(c->training.steps, 9);
  EXPECT_EQ(trainingRunCommand(o), "build/bin/meshattn-train --task signals --config " + o.config_path + " --steps 9");
  o.threads = 2;
  o.resume = true;
  o.work = "runs";
  EXPECT_EQ(trainingRunCommand(o), "build/bin/meshattn-train --task signals --config " + o.config_path +
                                       " --steps 9 --threads 2 --work runs --resume");
}

TEST(TrainingRecord, RefusesNewerVersionsAndNamesMissingFields) {
  EXPECT_EQ(parseTrainingRecord(R"({"record_version": 2})").status().message(),
            "training record: version 2 is not known (newest 1)");
  EXPECT_EQ(parseTrainingRecord(R"({"record_version": 1})").status().message(), "training record: no \"command\"");
  EXPECT_EQ(parseTrainingRecord("[1]").status().message(), "training record: not a JSON object");
  tasks::ModelCard untrained;
  untrained.name = "u";
  EXPECT_EQ(trainingRecordOf(untrained).status().code(), absl::StatusCode::kFailedPrecondition);
}

// Each table's numbers recomputed from the model's own predictions on its test split.
TEST_F(TrainingRun, TablesMeasureWhatTheySay) {
  absl::StatusOr<std::unique_ptr<ModelEvaluator>> ev = evaluator(options_->out);
  ASSERT_TRUE(ev.ok()) << ev.status();
  absl::StatusOr<ModelEvaluator::ModelResult> r = (*ev)->evaluate("tiny");
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->sets->test.size(), 4u);
  std::set<std::string> variants;
  double mse = 0, psnr = 0;
  for (size_t i = 0; i < r->examples.size(); ++i) {
    variants.insert(r->examples[i].variant);
    const Eigen::MatrixXd P = toMatrix(r->examples[i].prediction), T = toMatrix(r->sets->test[i].target);
    const double m = (P - T).squaredNorm() / double(P.size());
    EXPECT_NEAR(r->examples[i].metrics.at("mse"), m, 1e-6 * m);
    mse += m / 4;
    psnr += r->examples[i].metrics.at("psnr_db") / 4;
  }
  EXPECT_EQ(variants, (std::set<std::string>{"original", "coarsened", "subdivided", "variable_density"}));
  for (const ExampleEvaluation& e : r->examples) {
    EXPECT_EQ(r->means.at("psnr_db/" + e.variant), e.metrics.at("psnr_db"));  // one instance per variant
  }

  absl::StatusOr<ResultsTable> signals = evaluationTable(**ev, EvaluationTable::kSignals, {"tiny"});
  ASSERT_TRUE(signals.ok()) << signals.status();
  ASSERT_EQ(signals->rows.size(), 1u);
  ASSERT_EQ(signals->rows[0].values.size(), signals->columns.size());
  EXPECT_EQ(signals->rows[0].label, "tiny (poissonnet+sa)");
  EXPECT_NEAR(signals->rows[0].values[0], mse, 1e-6 * mse);
  EXPECT_NEAR(signals->rows[0].values[1], psnr, 1e-9);
  EXPECT_EQ(signals->rows[0].values[3], r->means.at("area_psnr_db"));
  EXPECT_EQ(signals->rows[0].values.back(), double(result_->record.parameters));

  absl::StatusOr<ResultsTable> robust = evaluationTable(**ev, EvaluationTable::kRobustness, {"tiny"});
  ASSERT_TRUE(robust.ok()) << robust.status();
  // Paired: the 4 test instances re-drawn in all 5 kinds, one row per kind after the original.
  ASSERT_EQ(robust->rows.size(), 4u);
  EXPECT_EQ(robust->rows[0].label, "tiny (poissonnet+sa), coarsened");
  EXPECT_EQ(robust->rows[3].label, "tiny (poissonnet+sa), isotropic_remesh");
  for (const ResultsTable::Row& row : robust->rows) {
    const std::vector<double>& v = row.values;
    ASSERT_EQ(v.size(), robust->columns.size());
    EXPECT_EQ(v[0], 4.0) << row.label;                  // instances
    EXPECT_EQ(v[1], robust->rows[0].values[1]);         // the same originals in every row
    EXPECT_NEAR(v[3], v[1] - v[2], 1e-9) << row.label;  // mean of paired drops = difference of means
    EXPECT_GT(v[4], 0.0) << row.label;                  // an interval from 4 instances
    EXPECT_NEAR(v[7], v[5] - v[6], 1e-9) << row.label;
  }
  EXPECT_NE(robust->rows[2].values[7], robust->rows[2].values[3]);  // variable density: area weighting differs

  // Rotations: the unrotated row is the signals table's; a turned mesh changes the prediction.
  absl::StatusOr<ResultsTable> turned = evaluationTable(**ev, EvaluationTable::kRotations, {"tiny"});
  ASSERT_TRUE(turned.ok()) << turned.status();
  ASSERT_EQ(turned->rows.size(), 4u);
  EXPECT_EQ(turned->rows[0].values[0], 0.0);
  EXPECT_NEAR(turned->rows[0].values[1], psnr, 1e-9);
  EXPECT_EQ(turned->rows[0].values[3], 0.0);
  EXPECT_EQ(turned->rows[3].values[0], 180.0);
  EXPECT_NE(turned->rows[3].values[1], turned->rows[0].values[1]);
  EXPECT_EQ(*parseEvaluationTable("rotations"), EvaluationTable::kRotations);

  EXPECT_EQ(evaluationTable(**ev, EvaluationTable::kSignals, {"nope"}).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(evaluationTable(**ev, EvaluationTable::kSignals, {}).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(parseEvaluationTable("tables").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(*parseEvaluationTable("correspondence"), EvaluationTable::kCorrespondence);
}

// The deformation table: the model's row is the mean of its examples' metrics, and the "source
// unchanged" row scores the undeformed source against the same targets.
TEST_F(TrainingRun, DeformTableScoresTheModelBesideTheUnchangedSource) {
  const std::string dir = testing::scratchDirectory("training_run_deform");
  TrainingRunOptions o = *options_;
  o.config_path = dir + "/tiny-deform.json";
  std::ofstream(o.config_path) << R"({"task": "deform", "name": "tiny-deform",
    "model": {"backbone": "poissonnet", "width": 16, "blocks": 2, "cross_attention_blocks": [1],
              "pose_joints": 25, "token_channels": 16, "cross_attention_width": 16, "head": "njf"},
    "data": {"character": "characters/hand/left.glb", "train": 2, "validation": 1, "test": 3, "seed": 3},
    "training": {"steps": 2, "batch_meshes": 2, "threads": 1, "validate_every": 2, "checkpoint_every": 2}})";
  o.task = "deform";
  o.out = dir + "/models";
  o.work = dir + "/work";
  absl::StatusOr<TrainingConfig> config = loadTrainingRunConfig(o);
  ASSERT_TRUE(config.ok()) << config.status();
  ASSERT_TRUE(runTraining(*config, o, 1).ok());
  absl::StatusOr<std::unique_ptr<ModelEvaluator>> ev = evaluator(o.out);
  ASSERT_TRUE(ev.ok()) << ev.status();
  absl::StatusOr<ModelEvaluator::ModelResult> r = (*ev)->evaluate("tiny-deform");
  ASSERT_TRUE(r.ok()) << r.status();
  absl::StatusOr<ResultsTable> t = evaluationTable(**ev, EvaluationTable::kDeform, {"tiny-deform"});
  ASSERT_TRUE(t.ok()) << t.status();
  ASSERT_EQ(t->rows.size(), 4u);
  EXPECT_EQ(t->rows[0].label, "tiny-deform (poissonnet+ca+njf), single source");
  double vertex = 0, unchanged = 0;
  for (size_t i = 0; i < r->examples.size(); ++i) {
    const TrainingExample& e = r->sets->test[i];
    vertex += r->examples[i].metrics.at("vertex_mse") / double(r->examples.size());
    unchanged += exampleMetrics(tasks::ModelTask::kDeform, e, e.input.tensors->positions).at("vertex_mse") /
                 double(r->examples.size());
  }
  EXPECT_NEAR(t->rows[0].values[2], vertex, 1e-12);
  EXPECT_EQ(t->rows[1].label, "source unchanged (no model), hand, single source");
  EXPECT_NEAR(t->rows[1].values[2], unchanged, 1e-12);
  EXPECT_TRUE(std::isnan(t->rows[1].values[4]));  // no parameters
  // The unseen band of joint angles, 30 to 45 degrees: the model and the unchanged source on it;
  // its targets are farther from the source than the in-range ones.
  EXPECT_EQ(t->rows[2].label, "tiny-deform, hand, single source, joint angles 30 to 45 degrees (never trained on)");
  EXPECT_EQ(t->rows[3].label,
            "source unchanged (no model), hand, single source, joint angles 30 to 45 degrees (never trained on)");
  EXPECT_GT(t->rows[3].values[2], t->rows[1].values[2]);
  EXPECT_EQ(t->rows[2].values[4], t->rows[0].values[4]);
}

// The positional-encoding ablation: a deform model whose inputs are the positions followed by a
// signals model's predictions on the source; a custom input without an encoder, or channels that
// do not add up, are refused by name.
TEST_F(TrainingRun, ASignalsEncoderAppendsItsPredictionsToTheDeformInputs) {
  const std::string encoder = (fs::path(options_->out) / "tiny.meshattn").string();
  const std::string base = R"({"task": "deform", "name": "tiny-pe",
    "model": {"backbone": "poissonnet", "input": "custom", "in_channels": IN, "width": 16, "blocks": 1,
              "cross_attention_blocks": [0], "pose_joints": 25, "token_channels": 16, "cross_attention_width": 16,
              "head": "njf"},
    "data": {"character": "characters/hand/left.glb", "train": 1, "validation": 1, "test": 2, "seed": 3, ENCODER},
    "training": {"steps": 1, "threads": 1}})";
  auto make = [&](const std::string& in, const std::string& enc) {
    std::string text = base;
    text.replace(text.find("IN"), 2, in);
    text.replace(text.find("ENCODER"), 7, enc.empty() ? R"("seed": 3)" : R"("signals_encoder": ")" + enc + "\"");
    return parseTrainingConfig(text);
  };
  absl::StatusOr<TrainingConfig> c = make("11", encoder);
  ASSERT_TRUE(c.ok()) << c.status();
  absl::StatusOr<TrainingSets> sets = buildTrainingSets(*c, MESHATTN_DATA_DIR, "", {}, /*test_only=*/true);
  ASSERT_TRUE(sets.ok()) << sets.status();
  ASSERT_EQ(sets->test.size(), 2u);
  absl::StatusOr<nn::MeshModel> net = nn::loadModel(encoder);
  ASSERT_TRUE(net.ok());
  for (const TrainingExample& e : sets->test) {
    ASSERT_EQ(e.input.features.sizes(), (std::vector<int64_t>{e.input.mesh.numVertices(), 11}));
    torch::NoGradGuard no_grad;
    (*net)->eval();
    const torch::Tensor xyz = e.input.features.slice(1, 0, 3);
    const torch::Tensor signals = (*net)->forward({{e.input.tensors.get(), xyz, {}}})[0].values;
    EXPECT_LT((e.input.features.slice(1, 3) - signals).abs().max().item<float>(), 1e-6);
  }
  EXPECT_THAT(std::string(make("11", "").status().message()), ::testing::HasSubstr("data.signals_encoder"));
  absl::StatusOr<TrainingConfig> wrong = make("12", encoder);
  ASSERT_TRUE(wrong.ok());
  EXPECT_THAT(std::string(buildTrainingSets(*wrong, MESHATTN_DATA_DIR, "", {}, true).status().message()),
              ::testing::HasSubstr("in_channels: 12 but the encoder gives 3 + 8"));
}

// The correspondence table: a full row and two partial rows per model; nothing is removed from
// the full queries, up to 30% from the partial ones; errors are non-negative distances.
TEST_F(TrainingRun, CorrespondenceTableCutsOnlyThePartialQueries) {
  absl::StatusOr<std::unique_ptr<ModelEvaluator>> ev = evaluator(options_->out);
  ASSERT_TRUE(ev.ok()) << ev.status();
  absl::StatusOr<ResultsTable> t = evaluationTable(**ev, EvaluationTable::kCorrespondence, {"tiny"});
  ASSERT_TRUE(t.ok()) << t.status();
  ASSERT_EQ(t->rows.size(), 3u);
  EXPECT_EQ(t->rows[0].label, "tiny, full");
  EXPECT_EQ(t->rows[0].values[2], 0.0);
  for (int i : {1, 2}) {
    EXPECT_GT(t->rows[i].values[2], 0.0) << t->rows[i].label;
    EXPECT_LE(t->rows[i].values[2], 30.0) << t->rows[i].label;
  }
  for (const ResultsTable::Row& row : t->rows) {
    EXPECT_GE(row.values[0], 0.0);
    EXPECT_GE(row.values[1], 0.0);
    EXPECT_GT(row.values[3], 0.0);  // ms per pair
  }
  EXPECT_EQ(t->notes.size(), 3u);  // two partial/full ratios and the protocol
}

}  // namespace
}  // namespace meshattn::train
