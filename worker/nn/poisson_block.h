// PoissonBlock: one PoissonNet block (Maesumi et al. 2025) on a single mesh.
//
//   g = G x                       per-face gradients, complex per channel   [F, C]
//   g' = ComplexMlp(g | x_f)      modulated by the face-averaged features, frame-equivariant
//   u = L^+ G^T (A g')            divergence and Poisson solve (zero mass-weighted mean)
//   y = x + s1 * MLP1([x, u]);  y = y + s2 * MLP2(y)      LayerScale residuals s1, s2
//
//   x: [V, C] float32. Returns [V, C].
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include "worker/nn/complex_linear.h"
#include "worker/nn/mesh_tensors.h"

namespace meshattn::nn {

struct PoissonBlockOptions {
  PoissonBlockOptions(int64_t channels) : channels_(channels) {}  // NOLINT
  TORCH_ARG(int64_t, channels);
  TORCH_ARG(int64_t, complex_layers) = 2;
  TORCH_ARG(int64_t, mlp_hidden) = 0;  // 0: 2 * channels
  TORCH_ARG(bool, modulate) = true;
};

// Per-face gradients of vertex features as complex numbers: x [V, C] -> (re, im) [F, C].
ComplexPair faceGradients(const MeshTensors& mesh, const torch::Tensor& x);
// Weak divergence G^T (A2 * X) of a complex face field: (re, im) [F, C] -> [V, C].
torch::Tensor faceDivergence(const MeshTensors& mesh, const torch::Tensor& re, const torch::Tensor& im);
// Mean of each face's corner features: x [V, C] -> [F, C].
torch::Tensor faceMean(const MeshTensors& mesh, const torch::Tensor& x);

class PoissonBlockImpl : public torch::nn::Module {
 public:
  explicit PoissonBlockImpl(const PoissonBlockOptions& options);
  torch::Tensor forward(const torch::Tensor& x, const MeshTensors& mesh);

  PoissonBlockOptions options;
  ComplexMlp complex_mlp{nullptr};
  torch::nn::Sequential mlp1{nullptr}, mlp2{nullptr};
  torch::Tensor layer_scale1, layer_scale2;
};
TORCH_MODULE(PoissonBlock);

}  // namespace meshattn::nn
