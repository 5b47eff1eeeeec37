// CrossAttention: vertex queries attend to an external token set (for example a pose split into
// per-joint tokens), as a LibTorch module. Standard softmax attention: the tokens are not samples
// of the surface, so they carry no mass.
//
//   x: [N, C] float32 vertex features; tokens: [T, Ct]. Returns [N, C] (x + attention when residual).
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/embedding.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include "worker/nn/attention_kernel.h"

namespace meshattn::nn {

struct CrossAttentionOptions {
  CrossAttentionOptions(int64_t channels, int64_t token_channels)
      : channels_(channels), token_channels_(token_channels) {}
  TORCH_ARG(int64_t, channels);        // C of the vertex features
  TORCH_ARG(int64_t, token_channels);  // Ct of the tokens
  TORCH_ARG(int64_t, width) = 128;     // attention channels (128 in the paper's supplement)
  TORCH_ARG(int64_t, heads) = 1;
  TORCH_ARG(bool, residual) = true;
};

class CrossAttentionImpl : public torch::nn::Module {
 public:
  explicit CrossAttentionImpl(const CrossAttentionOptions& options);
  void reset();
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& tokens);

  CrossAttentionOptions options;
  torch::nn::Linear query{nullptr}, key{nullptr}, value{nullptr}, output{nullptr};
};
TORCH_MODULE(CrossAttention);

// PoseTokens: a pose vector of J joints x P parameters (axis-angle: P = 3) becomes J tokens, each a
// linear map of its joint's parameters plus a learned embedding of the joint's identity.
//   pose: [J * P]. Returns [J, token_channels].
struct PoseTokensOptions {
  PoseTokensOptions(int64_t joints, int64_t token_channels) : joints_(joints), token_channels_(token_channels) {}
  TORCH_ARG(int64_t, joints);
  TORCH_ARG(int64_t, token_channels);
  TORCH_ARG(int64_t, parameters_per_joint) = 3;
};

class PoseTokensImpl : public torch::nn::Module {
 public:
  explicit PoseTokensImpl(const PoseTokensOptions& options);
  void reset();
  torch::Tensor forward(const torch::Tensor& pose);

  PoseTokensOptions options;
  torch::nn::Linear project{nullptr};
  torch::nn::Embedding joint_embedding{nullptr};
};
TORCH_MODULE(PoseTokens);

}  // namespace meshattn::nn
