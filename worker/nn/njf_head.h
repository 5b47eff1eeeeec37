// NjfHead: Neural Jacobian Fields head. Predicts a per-face Jacobian (3 x 2, in each face's frame)
// as a residual on the input shape's own gradients, then integrates it with one Poisson solve:
//
//   J = G V_in + ComplexMlp(G x | x_f)       [F, 2, 3]
//   V_out = L^+ G^T (A J)                     zero mass-weighted mean per connected component
//
// Safe on meshes with several components (one constraint each, poisson_solver.h).
//   x: [V, C] features. Returns {vertices [V, 3], jacobians (re, im) each [F, 3]}.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include "worker/nn/complex_linear.h"
#include "worker/nn/mesh_tensors.h"

namespace meshattn::nn {

struct NjfOutput {
  torch::Tensor vertices;                  // [V, 3]
  torch::Tensor jacobian_re, jacobian_im;  // [F, 3] each
};

class NjfHeadImpl : public torch::nn::Module {
 public:
  explicit NjfHeadImpl(int64_t channels);
  NjfOutput forward(const torch::Tensor& x, const MeshTensors& mesh);

  int64_t channels;
  ComplexMlp jacobian_mlp{nullptr};
};
TORCH_MODULE(NjfHead);

}  // namespace meshattn::nn
