// MassAttention: mass-weighted self-attention between the vertices of a mesh (the paper's
// triangulation-agnostic attention), as a LibTorch module.
//
//   f_i = x_i + W_o sum_j softmax_j(<q_i, k_j> / sqrt(d) + log(m_j + 1e-8)) v_j
//
// with q, k, v linear projections of the per-vertex features x to W attention channels (split over
// the heads, d = W / heads) and W_o back to C. `naive` drops the mass term (the ablation);
// `normalize` projects LayerNorm(x) instead of x (a pre-norm transformer layer; the skip path keeps
// x). Memory is linear in the number of vertices (attention_kernel.h).
//
//   x: [N, C] float32, mass: [N] (lumped vertex mass). Returns [N, C].
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include "worker/nn/attention_kernel.h"

namespace meshattn::nn {

struct MassAttentionOptions {
  MassAttentionOptions(int64_t channels) : channels_(channels) {}  // NOLINT: implicit like torch's options
  TORCH_ARG(int64_t, channels);                                    // C, in and out
  TORCH_ARG(int64_t, width) = 0;       // W, channels of q, k and v; 0: C (the paper's supplement uses 126)
  TORCH_ARG(int64_t, heads) = 1;       // W must divide evenly
  TORCH_ARG(bool, naive) = false;      // plain softmax attention, without the mass
  TORCH_ARG(bool, residual) = true;    // add the input (skip connection)
  TORCH_ARG(bool, normalize) = false;  // q, k and v from LayerNorm(x) over the C channels
  TORCH_ARG(AttentionOptions, attention) = AttentionOptions{};  // kernel and tiles
};

class MassAttentionImpl : public torch::nn::Module {
 public:
  explicit MassAttentionImpl(const MassAttentionOptions& options);
  void reset();
  // W: the attention channels (options.width, or C when that is 0).
  int64_t attentionWidth() const { return options.width() > 0 ? options.width() : options.channels(); }
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& mass);

  MassAttentionOptions options;
  torch::nn::Linear query{nullptr}, key{nullptr}, value{nullptr}, output{nullptr};
  torch::nn::LayerNorm norm{nullptr};  // only with options.normalize
};
TORCH_MODULE(MassAttention);

}  // namespace meshattn::nn
