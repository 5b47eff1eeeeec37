// The evaluation protocols behind the tables of docs/results.md, for trained models with cards:
// each model is evaluated on the test split of the data its card's TrainingRecord names.
//
//   robustness      PSNR per re-triangulation kind of the test instances, and the largest drop
//   signals, hks    MSE and PSNR (signals: PSNR per quarter of the eigenfunctions too)
//   deform          chamfer, Hausdorff, vertex and finger MSE, beside "source unchanged" rows; on
//                   mrfixit also its recorded animation frames
//   correspondence  geodesic error of nearest-neighbour matches on full and partial shapes
//   rotations       signals and hks models on their test meshes rotated in 3D by 0 to 180 degrees
//                   (the targets are intrinsic, so they do not change): PSNR per angle
//
// With a dump folder, the meshes and per-vertex values the pictures are rendered from are written
// there as JSON (docs/render-results). meshattn-eval is a thin command line over this.
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"
#include "train/model_evaluation.h"
#include "train/results_table.h"
#include "train/training_config.h"
#include "train/training_example.h"
#include "worker/tasks/model_registry.h"

namespace meshattn::train {

enum class EvaluationTable { kRobustness, kSignals, kDeform, kHks, kCorrespondence, kRotations };
// "robustness", "signals", "deform", "hks", "correspondence", "rotations"; INVALID_ARGUMENT otherwise.
absl::StatusOr<EvaluationTable> parseEvaluationTable(std::string_view name);

struct EvaluationOptions {
  std::string models = "models";  // model cards folder
  std::string data = "data";      // data folder the records' paths are relative to
  std::string cache = "data/cache";
  std::string dump;  // folder of picture dumps; empty: none
  // Progress of the data preparation and the correspondence pairs: stage and fraction.
  std::function<void(std::string_view stage, double fraction)> progress;
};

// Loads the registry once and prepares each data's test examples once (models of the same data
// and operators share them).
class ModelEvaluator {
 public:
  static absl::StatusOr<std::unique_ptr<ModelEvaluator>> open(EvaluationOptions options);

  struct ModelResult {
    std::shared_ptr<const tasks::ServedModel> model;
    TrainingConfig config;  // from the card's record
    std::vector<ExampleEvaluation> examples;
    std::map<std::string, double> means;  // meanMetrics(examples, by_variant = true)
    const TrainingSets* sets = nullptr;
  };
  // NOT_FOUND for an unknown model, FAILED_PRECONDITION for one without a training record.
  absl::StatusOr<std::shared_ptr<const tasks::ServedModel>> model(const std::string& name) const;
  absl::StatusOr<TrainingConfig> config(const tasks::ServedModel& model) const;
  absl::StatusOr<const TrainingSets*> testSets(const TrainingConfig& config);
  // The model's predictions and metrics on its test split.
  absl::StatusOr<ModelResult> evaluate(const std::string& name);
  const EvaluationOptions& options() const { return options_; }

 private:
  explicit ModelEvaluator(EvaluationOptions options) : options_(std::move(options)) {}
  EvaluationOptions options_;
  std::unique_ptr<tasks::ModelRegistry> registry_;
  std::map<std::string, TrainingSets> sets_;
};

// One table over the named models (in order).
absl::StatusOr<ResultsTable> evaluationTable(ModelEvaluator& evaluator, EvaluationTable table,
                                             const std::vector<std::string>& models);

}  // namespace meshattn::train
