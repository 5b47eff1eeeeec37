// TrainingRecord: how a model was made, as its card records it (ModelCard::training_json): the
// command, seeds, steps, wall time, data, split, the effective config and the validation and test
// metrics. Written by a training run (training_run.h), read back by meshattn-eval (the config of
// the model's data) and by the bundled-model tests (the first test examples' metrics).
//
// Versioned: "record_version" is written; a record without one is version 1 (the same fields).
// Metrics that are not finite are JSON null and read back as NaN.
#pragma once

#include <cstdint>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "worker/tasks/model_registry.h"

namespace meshattn::train {

struct TrainingRecord {
  static constexpr int kVersion = 1;

  std::string command;  // the exact command, from the repository root
  uint64_t seed = 0;    // training seed
  int steps = 0;
  int best_step = -1;  // the step of the best validation loss (whose weights are the model)
  int skipped_steps = 0;
  int batch_meshes = 0;
  int threads = 0;
  int64_t parameters = 0;
  std::string architecture;  // e.g. "poissonnet+sa"
  double training_seconds = 0, meshes_per_second = 0, data_seconds = 0;

  struct Data {
    std::string source;  // the character file, or the hks meshes' folder
    uint64_t seed = 0;   // the dataset's seed
    double max_angle_degrees = 0;
    bool vary_shape = false, arbitrary_source = false;
    double partial_fraction = 0;
  } data;
  struct Split {
    int64_t train = 0, validation = 0, test = 0;
  } split;
  int64_t skipped_meshes = 0;         // hks: meshes left out (written only when > 0)
  std::string signal_targets_sha256;  // signals: the targets file's SHA-256 (written only when set)

  std::map<std::string, double> validation_metrics, test_metrics;
  struct Example {
    std::string label;
    std::map<std::string, double> metrics;
  };
  std::vector<Example> test_examples;  // the first test examples, for reproduction checks
  // Every test example's metrics (written when present; absent from older records), so that
  // protocols comparing the variants of one instance can be tabled from the record alone.
  struct Score {
    std::string label, variant;  // variant: the re-triangulation kind (signals), "" otherwise
    int instance = -1;           // the dataset instance (signals), -1 otherwise
    std::map<std::string, double> metrics;
  };
  std::vector<Score> test_scores;
  nlohmann::json config;  // the effective training config (its "model" as parsed)
};

std::string trainingRecordToJson(const TrainingRecord& record);
// Metrics as a JSON object; values that are not finite become null.
nlohmann::json metricsToJson(const std::map<std::string, double>& metrics);
// INVALID_ARGUMENT naming the missing or mistyped field; a newer record_version is refused.
absl::StatusOr<TrainingRecord> parseTrainingRecord(const std::string& json);
// The record of a card; FAILED_PRECONDITION when the card has none (an untrained model).
absl::StatusOr<TrainingRecord> trainingRecordOf(const tasks::ModelCard& card);

// The Markdown model card (NAME.md): the card's description, the record as a table, the command
// that reproduces it, the metrics and the config.
std::string markdownCard(const tasks::ModelCard& card, const TrainingRecord& record);

}  // namespace meshattn::train
