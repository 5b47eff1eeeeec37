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

std::vector<ExampleEvaluation> evaluateModel(nn::MeshModel& model, tasks::ModelTask task,
                                             const std::vector<TrainingExample>& examples) {
  torch::NoGradGuard no_grad;
  model->eval();
  std::vector<ExampleEvaluation> out;
  for (const TrainingExample& e : examples) {
    nn::ModelInput in;
    in.mesh = e.input.tensors.get();
    in.features = e.input.features;
    in.pose = e.pose;
    const auto start = std::chrono::steady_clock::now();
    const std::vector<nn::ModelOutput> y = model->forward({in});
    ExampleEvaluation r;
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    r.label = e.label;
    r.variant = e.variant;
    r.prediction = y[0].values;
    const Eigen::MatrixXd P = toMatrix(y[0].values), T = toMatrix(e.target);
    if (task == tasks::ModelTask::kDeform) {
      const Eigen::MatrixXd finger = toMatrix(e.finger.reshape({-1, 1}));
      std::vector<char> subset(size_t(finger.rows()));
      for (Eigen::Index v = 0; v < finger.rows(); ++v) subset[size_t(v)] = finger(v, 0) > 0.5;
      r.metrics["vertex_mse"] = vertexMse(P, T);
      r.metrics["finger_mse"] = vertexMse(P, T, subset);
      const PointSetDistances d = pointSetDistances(P, T);
      r.metrics["chamfer"] = d.chamfer;
      r.metrics["hausdorff"] = d.hausdorff;
    } else {
      r.metrics["mse"] = meanSquaredError(P, T);
      r.metrics["psnr_db"] = psnr(P, T);
    }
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
