#include "worker/nn/mass_attention.h"

#include <torch/torch.h>

#include <cmath>

#include "worker/nn/gemm.h"

namespace meshattn::nn {

MassAttentionImpl::MassAttentionImpl(const MassAttentionOptions& options_) : options(options_) { reset(); }

void MassAttentionImpl::reset() {
  TORCH_CHECK(options.channels() > 0, "MassAttention: channels must be positive, got ", options.channels());
  TORCH_CHECK(options.width() >= 0, "MassAttention: width must be positive (or 0 for the channels), got ",
              options.width());
  const int64_t c = options.channels(), w = attentionWidth();
  TORCH_CHECK(options.heads() > 0 && w % options.heads() == 0, "MassAttention: ", w,
              " attention channels do not split into ", options.heads(), " heads");
  query = register_module("query", torch::nn::Linear(torch::nn::LinearOptions(c, w).bias(false)));
  key = register_module("key", torch::nn::Linear(torch::nn::LinearOptions(c, w).bias(false)));
  value = register_module("value", torch::nn::Linear(torch::nn::LinearOptions(c, w).bias(false)));
  output = register_module("output", torch::nn::Linear(w, c));
  if (options.normalize()) norm = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({c})));
  if (options.residual()) {
    // Start as the identity: the attention branch is added to the skip path from zero.
    torch::NoGradGuard no_grad;
    output->weight.zero_();
    output->bias.zero_();
  }
}

torch::Tensor MassAttentionImpl::forward(const torch::Tensor& x, const torch::Tensor& mass) {
  TORCH_CHECK(x.dim() == 2 && x.size(1) == options.channels(), "MassAttention: x must be [N, ", options.channels(),
              "], got ", x.sizes());
  TORCH_CHECK(mass.dim() == 1 && mass.size(0) == x.size(0), "MassAttention: mass must be [", x.size(0), "], got ",
              mass.sizes());
  const int64_t n = x.size(0), h = options.heads(), w = attentionWidth(), d = w / h;
  // [N, W] -> [H, N, d] views: the fused kernel reads them in place.
  auto split = [&](const torch::Tensor& t) { return t.view({n, h, d}).permute({1, 0, 2}); };
  const torch::Tensor bias = options.naive() ? torch::zeros({n}, x.options()) : massBias(mass.to(x.scalar_type()));
  // Q, K and V in one product.
  const auto qkv =
      gemm(options.normalize() ? norm(x) : x, torch::cat({query->weight, key->weight, value->weight}, 0).t())
          .chunk(3, 1);
  const torch::Tensor attended = chunkedAttention(split(qkv[0]), split(qkv[1]), split(qkv[2]), bias,
                                                  1.0 / std::sqrt(double(d)), options.attention());
  torch::Tensor y = linear(output, attended.permute({1, 0, 2}).reshape({n, w}));
  return options.residual() ? x + y : y;
}

}  // namespace meshattn::nn
