// DiffusionNet's forward pass computed the way its reference implementation does
// (diffusion_net/layers.py of Sharp et al.), with the weights of a meshattn DiffusionNet model:
// per block x * mass, a to-basis and a from-basis product, the gradients as torch sparse COO
// products, the complex gradient map as four [V, C] x [C, C] products, tanh, the [V, 3C]
// concatenation, the three-layer MLP and the residual; a linear input and output layer.
// `meshattn-bench models` times it beside meshattn's own DiffusionNet in the same run, which
// gives a ratio that does not move with the machine's speed, and checks the outputs agree.
#pragma once

#include <torch/types.h>

#include "worker/nn/mesh_tensors.h"
#include "worker/nn/model.h"

namespace meshattn::bench {

class DiffusionNetReference {
 public:
  // model: a DiffusionNet model with a linear head; mesh is kept by reference.
  DiffusionNetReference(const nn::MeshModel& model, const nn::MeshTensors& mesh);
  // features: [V, in_channels] float32. Returns [V, out_channels].
  torch::Tensor forward(const torch::Tensor& features);

 private:
  nn::MeshModel model_;  // shares the module
  const nn::MeshTensors& mesh_;
  torch::Tensor grad_x_, grad_y_;  // [V, V] sparse COO float32
};

}  // namespace meshattn::bench
