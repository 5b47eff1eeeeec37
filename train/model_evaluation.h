// Model evaluation on prepared examples: a model's predictions and the metrics of
// evaluation_metrics.h per example, and their means (the numbers of model cards and tables).
//
// Signals and HKS: MSE and PSNR of the predicted channels, per vertex and area-weighted
// (evaluation_metrics.h). Deform: vertex MSE, the finger vertices'
// MSE, chamfer and Hausdorff distances to the target, all in the normalised units of
// model_inputs.h (unit total area of the source).
#pragma once

#include <map>
#include <string>
#include <vector>

#include "train/training_example.h"
#include "worker/nn/model.h"
#include "worker/tasks/model_registry.h"

namespace meshattn::train {

struct ExampleEvaluation {
  std::string label, variant;
  int instance = -1;  // TrainingExample::instance
  // "mse", "psnr_db", "area_mse", "area_psnr_db" | "vertex_mse", "finger_mse", "chamfer", "hausdorff"
  std::map<std::string, double> metrics;
  double seconds = 0;        // the forward pass
  torch::Tensor prediction;  // [V, C] (deform: normalised positions)
};

// The metrics of one prediction (signals, hks: [V, C]; deform: normalised positions [V, 3]).
std::map<std::string, double> exampleMetrics(tasks::ModelTask task, const TrainingExample& example,
                                             const torch::Tensor& prediction);

// One forward pass per example, under NoGradGuard, in eval mode.
std::vector<ExampleEvaluation> evaluateModel(nn::MeshModel& model, tasks::ModelTask task,
                                             const std::vector<TrainingExample>& examples);

// Means over the examples of every metric; with `by_variant`, also "<metric>/<variant>" means.
std::map<std::string, double> meanMetrics(const std::vector<ExampleEvaluation>& evaluations, bool by_variant = false);

// [V, C] float tensor as a double matrix.
Eigen::MatrixXd toMatrix(const torch::Tensor& t);

}  // namespace meshattn::train
