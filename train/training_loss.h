// The training losses of the paper, per example:
// - signals, hks: MSE over every vertex and channel, or with loss_weighting "area" each vertex
//   weighted by its lumped mass (evaluation_metrics.h: areaMeanSquaredError);
// - deform (NJF): vertex MSE (mean squared distance to the target positions) + jacobian_weight x
//   the MSE of the predicted Jacobians against the target's face gradients + finger_weight x the
//   vertex MSE on the finger vertices alone.
#pragma once

#include <torch/types.h>

#include <map>
#include <string>

#include "train/training_config.h"
#include "train/training_example.h"
#include "worker/nn/model.h"

namespace meshattn::train {

struct LossTerms {
  torch::Tensor total;                  // scalar, differentiable
  std::map<std::string, double> parts;  // "mse" or "area_mse" / "vertex_mse", "jacobian_mse", "finger_mse"
};

LossTerms exampleLoss(const TrainingConfig& config, const TrainingExample& example, const nn::ModelOutput& output);

}  // namespace meshattn::train
