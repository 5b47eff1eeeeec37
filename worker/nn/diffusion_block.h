// DiffusionBlock: one DiffusionNet block (Sharp et al. 2022) on a single mesh.
//
//   x_d = Phi (exp(-lambda t_c) * Phi^T (M x))       learned per-channel diffusion time t_c >= 0
//   z = (grad_x x_d, grad_y x_d),  w = A z (complex), f = tanh(Re(conj(z) w))   gradient features
//   y = x + MLP([x, x_d, f])
//
//   x: [V, C] float32. Returns [V, C].
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include "worker/nn/complex_linear.h"
#include "worker/nn/mesh_tensors.h"

namespace meshattn::nn {

struct DiffusionBlockOptions {
  DiffusionBlockOptions(int64_t channels) : channels_(channels) {}  // NOLINT
  TORCH_ARG(int64_t, channels);
  TORCH_ARG(int64_t, mlp_hidden) = 0;  // 0: channels
};

class DiffusionBlockImpl : public torch::nn::Module {
 public:
  explicit DiffusionBlockImpl(const DiffusionBlockOptions& options);
  torch::Tensor forward(const torch::Tensor& x, const MeshTensors& mesh);
  // The same block on x = input W^T + b, the output of a linear input layer: the products of x that
  // only pass through linear maps (Phi^T M x, the first MLP layer's x part) are taken with the
  // narrow input instead. input: [V, F] float32; layer: Linear(F, C). Returns [V, C].
  torch::Tensor forward(const torch::Tensor& input, const torch::nn::Linear& layer, const MeshTensors& mesh);

  DiffusionBlockOptions options;
  torch::Tensor diffusion_time;  // [C]
  ComplexLinear gradient_map{nullptr};
  torch::nn::Sequential mlp{nullptr};  // Linear(3C, hidden), ReLU, Linear(hidden, hidden), ReLU, Linear(hidden, C)

 private:
  // The block given x, its projection Phi^T M x ([k, C]) and its part of the first MLP layer
  // (x W1[:, :C]^T + b1, [V, hidden]).
  torch::Tensor forwardProjected(const torch::Tensor& x, const torch::Tensor& projected, torch::Tensor hidden,
                                 const MeshTensors& mesh);
  // Throws unless the mesh has what the block needs (eigenpairs, (M Phi)^T, vertex gradients).
  void checkMesh(const MeshTensors& mesh) const;
};
TORCH_MODULE(DiffusionBlock);

}  // namespace meshattn::nn
