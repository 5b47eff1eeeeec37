#include "train/training_loss.h"

#include <torch/torch.h>

namespace meshattn::train {

LossTerms exampleLoss(const TrainingConfig& c, const TrainingExample& e, const nn::ModelOutput& out) {
  LossTerms t;
  if (c.task != tasks::ModelTask::kDeform) {
    if (c.training.loss_weighting == LossWeighting::kArea) {
      const torch::Tensor& m = e.input.tensors->mass;  // [V]
      t.total = ((out.values - e.target).pow(2).sum(1) * m).sum() / (m.sum() * double(e.target.size(1)));
      t.parts["area_mse"] = t.total.item<double>();
    } else {
      t.total = (out.values - e.target).pow(2).mean();
      t.parts["mse"] = t.total.item<double>();
    }
    return t;
  }
  const torch::Tensor d2 = (out.values - e.target).pow(2).sum(1);  // [V]
  const torch::Tensor vertex = d2.mean();
  const torch::Tensor jacobian =
      ((out.jacobian_re - e.jacobian_re).pow(2).sum(1) + (out.jacobian_im - e.jacobian_im).pow(2).sum(1)).mean();
  const torch::Tensor fingers = e.finger.sum();
  const torch::Tensor finger = fingers.item<double>() > 0 ? (d2 * e.finger).sum() / fingers : torch::zeros({});
  t.total = vertex + c.training.jacobian_weight * jacobian + c.training.finger_weight * finger;
  t.parts["vertex_mse"] = vertex.item<double>();
  t.parts["jacobian_mse"] = jacobian.item<double>();
  t.parts["finger_mse"] = finger.item<double>();
  return t;
}

}  // namespace meshattn::train
