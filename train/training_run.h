// A training run, the protocol behind every bundled model and experiment record: the config's data
// is built, the model trained with validation and checkpoints, its best validation weights
// evaluated on validation and test, and the package, the card (with its TrainingRecord) and the
// Markdown card written. meshattn-train is a thin command line over it.
//
// The work folder holds the run's checkpoint (NAME.checkpoint) and JSON log (NAME.log.jsonl, one
// object a line: steps, validations, the final evaluation, or the divergence that ended the run
// without a model: Trainer::health). A resumed run continues from the checkpoint and appends to
// the log.
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <string_view>

#include "absl/status/statusor.h"
#include "train/training_config.h"
#include "train/training_record.h"
#include "worker/tasks/model_registry.h"

namespace meshattn::train {

struct TrainingRunOptions {
  std::string config_path;     // the training config (JSON)
  std::string task;            // must be the config's task: a guard against the wrong file
  std::string out = "models";  // package, card and Markdown card
  std::string data = "data";   // the data folder the config's paths are relative to
  std::string cache = "data/cache";
  std::string work = "build/train";  // checkpoint and log
  bool resume = false;               // continue from the checkpoint when there is one
  std::optional<int> steps;          // overrides the config's training.steps
  std::optional<int> threads;        // overrides the config's training.threads
};

// Progress: the stage, its fraction done, and a detail ("step 10/400 loss 0.01 lr 0.005").
using RunProgress = std::function<void(std::string_view stage, double fraction, std::string_view detail)>;

// Reads and checks the config, with the options' overrides applied. INVALID_ARGUMENT names the
// file and the problem (unknown field, task mismatch, a bad override), NOT_FOUND a missing file.
absl::StatusOr<TrainingConfig> loadTrainingRunConfig(const TrainingRunOptions& options);

// The command that reproduces the run, from the repository root (recorded in the card): the
// config, the overrides and, for a run that was continued from its checkpoint, the work folder
// and --resume.
std::string trainingRunCommand(const TrainingRunOptions& options);

struct TrainingRunResult {
  tasks::ModelCard card;
  TrainingRecord record;
};

// Trains `config` (from loadTrainingRunConfig; LibTorch's thread count already set to `threads`).
// A diverged run writes no model: ABORTED with the message and how to keep the best weights.
absl::StatusOr<TrainingRunResult> runTraining(TrainingConfig config, const TrainingRunOptions& options, int threads,
                                              const RunProgress& progress = {});

}  // namespace meshattn::train
