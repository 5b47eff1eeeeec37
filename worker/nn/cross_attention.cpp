#include "worker/nn/cross_attention.h"

#include <torch/torch.h>

#include <cmath>

#include "worker/nn/gemm.h"

namespace meshattn::nn {

CrossAttentionImpl::CrossAttentionImpl(const CrossAttentionOptions& options_) : options(options_) { reset(); }

void CrossAttentionImpl::reset() {
  TORCH_CHECK(options.channels() > 0 && options.token_channels() > 0 && options.width() > 0,
              "CrossAttention: channel counts must be positive");
  TORCH_CHECK(options.heads() > 0 && options.width() % options.heads() == 0, "CrossAttention: width ", options.width(),
              " does not split into ", options.heads(), " heads");
  const int64_t c = options.channels(), ct = options.token_channels(), w = options.width();
  query = register_module("query", torch::nn::Linear(torch::nn::LinearOptions(c, w).bias(false)));
  key = register_module("key", torch::nn::Linear(torch::nn::LinearOptions(ct, w).bias(false)));
  value = register_module("value", torch::nn::Linear(torch::nn::LinearOptions(ct, w).bias(false)));
  output = register_module("output", torch::nn::Linear(w, c));
  if (options.residual()) {
    torch::NoGradGuard no_grad;
    output->weight.zero_();
    output->bias.zero_();
  }
}

torch::Tensor CrossAttentionImpl::forward(const torch::Tensor& x, const torch::Tensor& tokens) {
  TORCH_CHECK(x.dim() == 2 && x.size(1) == options.channels(), "CrossAttention: x must be [N, ", options.channels(),
              "], got ", x.sizes());
  TORCH_CHECK(tokens.dim() == 2 && tokens.size(1) == options.token_channels() && tokens.size(0) > 0,
              "CrossAttention: tokens must be [T, ", options.token_channels(), "] with T > 0, got ", tokens.sizes());
  const int64_t n = x.size(0), t = tokens.size(0), h = options.heads(), d = options.width() / h;
  const torch::Tensor q = linear(query, x).view({n, h, d}).permute({1, 0, 2});
  const torch::Tensor k = key(tokens).view({t, h, d}).permute({1, 0, 2});
  const torch::Tensor v = value(tokens).view({t, h, d}).permute({1, 0, 2});
  // T is small (tens of tokens): the [H, N, T] scores fit in memory and autograd handles them.
  const torch::Tensor attended = denseAttention(q, k, v, torch::zeros({t}, x.options()), 1.0 / std::sqrt(double(d)));
  torch::Tensor y = linear(output, attended.permute({1, 0, 2}).reshape({n, options.width()}));
  return options.residual() ? x + y : y;
}

PoseTokensImpl::PoseTokensImpl(const PoseTokensOptions& options_) : options(options_) { reset(); }

void PoseTokensImpl::reset() {
  TORCH_CHECK(options.joints() > 0 && options.token_channels() > 0 && options.parameters_per_joint() > 0,
              "PoseTokens: sizes must be positive");
  project = register_module("project", torch::nn::Linear(options.parameters_per_joint(), options.token_channels()));
  joint_embedding =
      register_module("joint_embedding", torch::nn::Embedding(options.joints(), options.token_channels()));
}

torch::Tensor PoseTokensImpl::forward(const torch::Tensor& pose) {
  const int64_t expected = options.joints() * options.parameters_per_joint();
  TORCH_CHECK(pose.dim() == 1 && pose.size(0) == expected, "PoseTokens: pose must have ", expected, " values (",
              options.joints(), " joints x ", options.parameters_per_joint(), "), got ", pose.sizes());
  const torch::Tensor per_joint = pose.view({options.joints(), options.parameters_per_joint()});
  const torch::Tensor ids = torch::arange(options.joints(), torch::TensorOptions().dtype(torch::kLong));
  return project(per_joint) + joint_embedding(ids);
}

}  // namespace meshattn::nn
