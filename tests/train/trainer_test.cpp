#include "train/trainer.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <set>

#include "absl/strings/str_format.h"
#include "train/evaluation_metrics.h"
#include "train/model_evaluation.h"
#include "train/training_loss.h"

namespace meshattn::train {
namespace {

// Tiny models on the hand: signals (8 eigenfunctions, 6 training meshes, batches of 3) and
// deformation (2 training meshes in every batch: deformation learns slowly, so the smoke test
// fits a fixed batch).
TrainingConfig tiny(tasks::ModelTask task = tasks::ModelTask::kSignals) {
  const bool signals = task == tasks::ModelTask::kSignals;
  std::string model = task == tasks::ModelTask::kSignals
                          ? R"({"backbone": "poissonnet", "width": 16, "blocks": 2, "self_attention_blocks": [1],
                                "head": "linear", "out_channels": 8})"
                          : R"({"backbone": "poissonnet", "width": 16, "blocks": 2, "cross_attention_blocks": [1],
                                "pose_joints": 25, "token_channels": 16, "cross_attention_width": 16, "head": "njf"})";
  const std::string text = std::string(R"({"task": ")") + tasks::toString(task) + R"(", "name": "tiny", "model": )" +
                           model + R"(, "data": {"character": "characters/hand/left.glb", "targets": "", "train": )" +
                           (signals ? "6" : "2") + R"(, "validation": 2, "test": 2, "seed": 3},
                              "training": {"steps": 40, "batch_meshes": )" +
                           (signals ? "3" : "2") + R"(, "learning_rate": )" + (signals ? "0.01" : "0.03") +
                           R"(, "warmup_steps": 5, "threads": 1, "validate_every": 10}})";
  return *parseTrainingConfig(text);
}

const TrainingSets& sets(tasks::ModelTask task) {
  static std::map<tasks::ModelTask, TrainingSets> cache;
  auto it = cache.find(task);
  if (it == cache.end()) it = cache.emplace(task, *buildTrainingSets(tiny(task), MESHATTN_DATA_DIR, "")).first;
  return it->second;
}

double meanLoss(Trainer& t, int steps) {
  double sum = 0;
  for (int i = 0; i < steps; ++i) sum += t.step().loss;
  return sum / steps;
}

TEST(Trainer, LossFallsOverAFewDozenStepsForSignalsAndDeformation) {
  for (tasks::ModelTask task : {tasks::ModelTask::kSignals, tasks::ModelTask::kDeform}) {
    torch::manual_seed(1);
    const TrainingConfig c = tiny(task);
    Trainer t(c, nn::MeshModel(c.model), sets(task));
    const double first = meanLoss(t, 5);
    meanLoss(t, 30);
    const double last = meanLoss(t, 5);
    EXPECT_TRUE(t.done());
    // Measured: signals 1.10 -> 0.54; deformation 0.790 -> 0.760 (its Jacobian term dominates).
    // At a deformation learning rate of 0.05 the 40 steps amplify float rounding: a relative
    // change of 2e-7 in the face areas moved its last loss between 0.740 and 0.770.
    const double ratio = task == tasks::ModelTask::kSignals ? 0.8 : 0.98;
    RecordProperty(std::string(tasks::toString(task)) + "_loss", std::to_string(first) + " -> " + std::to_string(last));
    EXPECT_LT(last, ratio * first) << tasks::toString(task) << ": " << first << " -> " << last;
    const ValidationReport v = t.validate();
    EXPECT_TRUE(v.best);
    EXPECT_EQ(t.bestStep(), 40);
  }
}

TEST(Trainer, EveryEpochVisitsEveryTrainingExampleOnce) {
  const TrainingConfig c = tiny();
  Trainer t(c, nn::MeshModel(c.model), sets(tasks::ModelTask::kSignals));
  std::multiset<size_t> seen;
  for (int s = 0; s < 4; ++s)  // 4 steps x 3 = 2 epochs of 6
    for (size_t i : t.batchIndices(s)) seen.insert(i);
  for (size_t i = 0; i < 6; ++i) EXPECT_EQ(seen.count(i), 2u) << i;
}

TEST(Trainer, ResumingFromACheckpointGivesTheSameWeightsAsOneRun) {
  const TrainingConfig c = tiny();
  const TrainingSets& s = sets(tasks::ModelTask::kSignals);
  const std::string path =
      (std::filesystem::temp_directory_path() / ("meshattn-trainer-" + std::to_string(::getpid()) + ".ckpt")).string();
  torch::manual_seed(7);
  Trainer straight(c, nn::MeshModel(c.model), s);
  torch::manual_seed(7);
  Trainer first(c, nn::MeshModel(c.model), s);
  for (int i = 0; i < 12; ++i) straight.step();
  for (int i = 0; i < 6; ++i) first.step();
  first.validate();
  ASSERT_TRUE(first.saveCheckpoint(path).ok());
  torch::manual_seed(99);  // other initial weights: the checkpoint must replace them all
  Trainer resumed(c, nn::MeshModel(c.model), s);
  ASSERT_TRUE(resumed.loadCheckpoint(path).ok());
  EXPECT_EQ(resumed.stepsTaken(), 6);
  EXPECT_EQ(resumed.bestStep(), 6);
  for (int i = 0; i < 6; ++i) resumed.step();
  const auto a = straight.model()->parameters(), b = resumed.model()->parameters();
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(torch::equal(a[i], b[i])) << i;
  // A checkpoint of another architecture is refused by name.
  TrainingConfig other = c;
  other.model.width = 8;
  Trainer wrong(other, nn::MeshModel(other.model), s);
  EXPECT_EQ(wrong.loadCheckpoint(path).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(wrong.loadCheckpoint(path + ".missing").code(), absl::StatusCode::kNotFound);
  std::filesystem::remove(path);
}

TEST(Trainer, BestModelHasTheBestValidationWeights) {
  const TrainingConfig c = tiny();
  const TrainingSets& s = sets(tasks::ModelTask::kSignals);
  torch::manual_seed(3);
  Trainer t(c, nn::MeshModel(c.model), s);
  for (int i = 0; i < 20; ++i) t.step();
  const double best = t.validate().loss;
  // Wreck the weights with a huge step; validation gets worse and the best stays.
  {
    torch::NoGradGuard no_grad;
    for (auto& p : t.model()->parameters()) p.add_(torch::randn_like(p));
  }
  EXPECT_FALSE(t.validate().best);
  nn::MeshModel m = t.bestModel();
  double loss = 0;
  for (const ExampleEvaluation& e : evaluateModel(m, tasks::ModelTask::kSignals, s.validation))
    loss += e.metrics.at("mse") / double(s.validation.size());
  EXPECT_NEAR(loss, best, 1e-5 * best);
}

// Wrecked weights make every batch a loss spike: the run ends as diverged after exactly
// max_skipped_in_a_row skipped steps, and one step taken in between starts the count afresh.
TEST(Trainer, SkippedStepsInARowEndTheRunAsDiverged) {
  TrainingConfig c = tiny();
  c.training.max_skipped_in_a_row = 5;
  const TrainingSets& s = sets(tasks::ModelTask::kSignals);
  torch::manual_seed(5);
  Trainer t(c, nn::MeshModel(c.model), s);
  for (int i = 0; i < 20; ++i) ASSERT_FALSE(t.step().skipped) << i;
  const double best = t.validate().loss;
  std::vector<torch::Tensor> good;
  for (const auto& p : t.model()->parameters()) good.push_back(p.detach().clone());
  // An offset of 30 on every output: a finite loss far above 20x the running mean.
  auto wreck = [](nn::MeshModel& m) {
    torch::NoGradGuard no_grad;
    m->named_parameters()["linear_head.bias"].add_(30);
  };
  auto restore = [&] {
    torch::NoGradGuard no_grad;
    const auto now = t.model()->parameters();
    for (size_t i = 0; i < now.size(); ++i) now[i].copy_(good[i]);
  };

  wreck(t.model());
  for (int i = 0; i < 4; ++i) ASSERT_TRUE(t.step().skipped) << i;
  EXPECT_TRUE(t.health().ok());
  EXPECT_FALSE(t.done());
  restore();
  ASSERT_FALSE(t.step().skipped);  // step 25 is taken: the streak of 4 ends
  wreck(t.model());
  for (int i = 0; i < 4; ++i) ASSERT_TRUE(t.step().skipped) << i;
  EXPECT_TRUE(t.health().ok());
  ASSERT_TRUE(t.step().skipped);
  const absl::Status h = t.health();
  EXPECT_EQ(h.code(), absl::StatusCode::kAborted);
  EXPECT_TRUE(t.done());
  EXPECT_EQ(t.stepsTaken(), 30);
  EXPECT_EQ(t.skippedSteps(), 9);
  const std::string m(h.message());
  EXPECT_NE(m.find("training diverged: 5 steps in a row skipped, from step 26 on"), std::string::npos) << m;
  EXPECT_NE(m.find(absl::StrFormat("the best validation loss, %.4g, was at step 20", best)), std::string::npos) << m;
  EXPECT_NE(m.find("training.learning_rate"), std::string::npos) << m;

  // 0 turns the check off: the same wrecked run goes on skipping to its last step.
  c.training.max_skipped_in_a_row = 0;
  torch::manual_seed(5);
  Trainer off(c, nn::MeshModel(c.model), s);
  for (int i = 0; i < 20; ++i) off.step();
  wreck(off.model());
  while (!off.done()) off.step();
  EXPECT_EQ(off.stepsTaken(), c.training.steps);
  EXPECT_EQ(off.skippedSteps(), c.training.steps - 20);
  EXPECT_TRUE(off.health().ok());
}

}  // namespace
}  // namespace meshattn::train

namespace meshattn::train {
namespace {

// The loss options: per vertex, the plain MSE; by area, the mass-weighted MSE of evaluation_metrics.
TEST(TrainingLoss, AreaWeightingIsTheMassWeightedMse) {
  torch::manual_seed(4);
  TrainingConfig c = tiny(tasks::ModelTask::kSignals);
  const TrainingExample& e = sets(tasks::ModelTask::kSignals).train.at(1);  // a re-meshed instance
  nn::MeshModel model(c.model);
  torch::NoGradGuard no_grad;
  const nn::ModelOutput out = model->forward({modelInput(e)})[0];
  const Eigen::MatrixXd P = toMatrix(out.values), T = toMatrix(e.target);
  const Eigen::VectorXd mass = toMatrix(e.input.tensors->mass.reshape({-1, 1})).col(0);
  const LossTerms vertex = exampleLoss(c, e, out);
  c.training.loss_weighting = LossWeighting::kArea;
  const LossTerms area = exampleLoss(c, e, out);
  const double want_vertex = meanSquaredError(P, T), want_area = areaMeanSquaredError(P, T, mass);
  EXPECT_NEAR(vertex.parts.at("mse"), want_vertex, 1e-5 * want_vertex);
  EXPECT_NEAR(area.parts.at("area_mse"), want_area, 1e-5 * want_area);
  EXPECT_NEAR(area.total.item<double>(), want_area, 1e-5 * want_area);
  EXPECT_NE(want_area, want_vertex);
}

}  // namespace
}  // namespace meshattn::train
