#include "train/model_evaluation.h"

#include <torch/torch.h>

#include <chrono>

#include "train/evaluation_metrics.h"

namespace meshattn::train {

Eigen::MatrixXd toMatrix(const torch::Tensor& t) {
  const torch::Tensor d = t.detach().to(torch::kFloat64).contiguous().reshape({t.size(0), -1});
  return Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(d.data_ptr<double>(),
                                                                                                  d.size(0), d.size(1));
}

std::map<std::string, double> exampleMetrics(tasks::ModelTask task, const TrainingExample& e,
                                             const torch::Tensor& prediction) {
  const Eigen::MatrixXd P = toMatrix(prediction), T = toMatrix(e.target);
  if (task != tasks::ModelTask::kDeform) {
    const Eigen::VectorXd mass = toMatrix(e.input.tensors->mass.reshape({-1, 1})).col(0);
    return {{"mse", meanSquaredError(P, T)},
            {"psnr_db", psnr(P, T)},
            {"area_mse", areaMeanSquaredError(P, T, mass)},
            {"area_psnr_db", areaPsnr(P, T, mass)}};
  }
  const Eigen::MatrixXd finger = toMatrix(e.finger.reshape({-1, 1}));
  std::vector<char> subset(size_t(finger.rows()));
  for (Eigen::Index v = 0; v < finger.rows(); ++v) subset[size_t(v)] = finger(v, 0) > 0.5;
  const PointSetDistances d = pointSetDistances(P, T);
  return {{"vertex_mse", vertexMse(P, T)},
          {"finger_mse", vertexMse(P, T, subset)},
          {"chamfer", d.chamfer},
          {"hausdorff", d.hausdorff}};
}

std::vector<ExampleEvaluation> evaluateModel(nn::MeshModel& model, tasks::ModelTask task,
                                             const std::vector<TrainingExample>& examples) {
  torch::NoGradGuard no_grad;
  model->eval();
  std::vector<ExampleEvaluation> out;
  for (const TrainingExample& e : examples) {
    const auto start = std::chrono::steady_clock::now();
    const std::vector<nn::ModelOutput> y = model->forward({modelInput(e)});
    ExampleEvaluation r;
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    r.label = e.label;
    r.variant = e.variant;
    r.instance = e.instance;
    r.prediction = y[0].values;
    r.metrics = exampleMetrics(task, e, r.prediction);
    out.push_back(std::move(r));
  }
  return out;
}

std::map<std::string, double> meanMetrics(const std::vector<ExampleEvaluation>& evaluations, bool by_variant) {
  std::map<std::string, std::pair<double, int>> sums;
  for (const ExampleEvaluation& e : evaluations) {
    for (const auto& [name, v] : e.metrics) {
      if (!std::isfinite(v)) continue;
      sums[name].first += v;
      ++sums[name].second;
      if (by_variant && !e.variant.empty()) {
        sums[name + "/" + e.variant].first += v;
        ++sums[name + "/" + e.variant].second;
      }
    }
  }
  std::map<std::string, double> out;
  for (const auto& [name, s] : sums) out[name] = s.first / double(s.second);
  return out;
}

}  // namespace meshattn::train
