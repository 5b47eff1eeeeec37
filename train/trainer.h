// Trainer: Adam on a MeshModel over TrainingSets, with the schedule, gradient clipping, validation,
// best-weights tracking and checkpoints of a TrainingConfig.
//
// Deterministic: the initial weights come from the training seed (the caller seeds LibTorch), and
// the batch of step s (an epoch-wise permutation of the training examples) and its augmentation
// (a random rotation of xyz inputs) depend only on (seed, s), so a run resumed from a checkpoint
// takes the same batches as one that never stopped.
#pragma once

#include <torch/optim/adam.h>

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "train/training_config.h"
#include "train/training_example.h"
#include "worker/nn/model.h"

namespace meshattn::train {

struct StepReport {
  int step = 0;  // the step just taken (0-based)
  double loss = 0;
  std::map<std::string, double> parts;  // mean over the batch (training_loss.h)
  double learning_rate = 0;
  double gradient_norm = 0;  // before clipping
  double seconds = 0;        // forward, backward and update
  int meshes = 0;
  bool skipped = false;  // a loss spike (TrainingOptions::skip_loss_factor): no update
};

struct ValidationReport {
  int step = 0;  // steps taken when it ran
  double loss = 0;
  std::map<std::string, double> parts;
  bool best = false;  // the lowest validation loss so far
};

class Trainer {
 public:
  Trainer(const TrainingConfig& config, nn::MeshModel model, const TrainingSets& sets);

  StepReport step();
  ValidationReport validate();
  int stepsTaken() const { return steps_taken_; }
  // At the last step, or diverged (health()).
  bool done() const { return steps_taken_ >= config_.training.steps || diverged(); }
  // OK, or ABORTED once TrainingOptions::max_skipped_in_a_row steps in a row were skipped: the
  // message names the step the streak began at, its loss against the running mean, and the best
  // validation step. Counted from the start of this Trainer (a resumed run counts afresh).
  absl::Status health() const;

  // The whole state: weights, Adam's moments, steps taken, the best weights and their loss.
  absl::Status saveCheckpoint(const std::string& path);
  // NOT_FOUND for a missing file; INVALID_ARGUMENT for one of another model.
  absl::Status loadCheckpoint(const std::string& path);

  // The model with the best validation weights (the current ones if never validated).
  nn::MeshModel bestModel();
  double bestValidationLoss() const { return best_loss_; }
  int bestStep() const { return best_step_; }
  nn::MeshModel& model() { return model_; }
  // Seconds spent in step() and validate(), over every run resumed from checkpoints; meshes seen.
  double trainingSeconds() const { return seconds_; }
  int64_t meshesSeen() const { return meshes_seen_; }
  int skippedSteps() const { return skipped_; }
  double stepSeconds() const { return step_seconds_; }

  // The indices of the training examples in step s's batch.
  std::vector<size_t> batchIndices(int s) const;

 private:
  bool diverged() const {
    return config_.training.max_skipped_in_a_row > 0 && skipped_in_a_row_ >= config_.training.max_skipped_in_a_row;
  }
  std::vector<nn::ModelInput> inputs(const std::vector<const TrainingExample*>& examples, int s, bool augment) const;

  TrainingConfig config_;
  nn::MeshModel model_;
  const TrainingSets& sets_;
  std::unique_ptr<torch::optim::Adam> optimizer_;
  int steps_taken_ = 0;
  double best_loss_ = std::numeric_limits<double>::infinity();
  int best_step_ = -1;
  double seconds_ = 0, step_seconds_ = 0;
  double loss_mean_ = 0;  // running mean of the taken steps' losses
  int losses_seen_ = 0;
  int64_t meshes_seen_ = 0;
  int skipped_ = 0;
  int skipped_in_a_row_ = 0;
  int streak_start_ = -1;                     // the first step of the current run of skipped steps (0-based)
  double streak_loss_ = 0, streak_mean_ = 0;  // its loss, and the running mean it was held against
  std::vector<torch::Tensor> best_;           // parameters and buffers, in named order
};

}  // namespace meshattn::train
