#include "worker/nn/complex_linear.h"

#include <torch/torch.h>

#include <cmath>

#include "worker/nn/gemm.h"

namespace meshattn::nn {

ComplexLinearImpl::ComplexLinearImpl(int64_t in, int64_t out) {
  TORCH_CHECK(in > 0 && out > 0, "ComplexLinear: sizes must be positive");
  const double std = 1.0 / std::sqrt(2.0 * in);
  weight_re = register_parameter("weight_re", torch::randn({out, in}) * std);
  weight_im = register_parameter("weight_im", torch::randn({out, in}) * std);
}

ComplexPair ComplexLinearImpl::forward(const torch::Tensor& re, const torch::Tensor& im) {
  // One GEMM with the real form of W: [re im] [[Wr^T Wi^T] [-Wi^T Wr^T]] = [re' im'], which runs
  // faster than four GEMMs of a quarter the size.
  const torch::Tensor real_form =
      torch::cat({torch::cat({weight_re.t(), weight_im.t()}, 1), torch::cat({-weight_im.t(), weight_re.t()}, 1)}, 0);
  const torch::Tensor out = gemm(torch::cat({re, im}, 1), real_form);
  const int64_t n = weight_re.size(0);
  return {out.narrow(1, 0, n), out.narrow(1, n, n)};
}

ComplexMlpImpl::ComplexMlpImpl(const ComplexMlpOptions& options_) : options(options_) {
  TORCH_CHECK(options.layers() >= 1, "ComplexMlp: at least one layer");
  for (int64_t l = 0; l < options.layers(); ++l) {
    const int64_t in = l == 0 ? options.in() : options.hidden();
    const int64_t out = l + 1 == options.layers() ? options.out() : options.hidden();
    layers.push_back(register_module("layer" + std::to_string(l), ComplexLinear(in, out)));
    if (l + 1 < options.layers()) {
      magnitude_bias.push_back(register_parameter("magnitude_bias" + std::to_string(l), torch::zeros({out})));
    }
  }
  if (options.modulation_in() > 0) {
    // Phase and log-scale per input channel from invariant features; starts as the identity.
    modulation = register_module(
        "modulation", torch::nn::Sequential(torch::nn::Linear(options.modulation_in(), options.in()), torch::nn::GELU(),
                                            torch::nn::Linear(options.in(), 2 * options.in())));
    torch::NoGradGuard no_grad;
    auto last = modulation[2]->as<torch::nn::Linear>();
    last->weight.zero_();
    last->bias.zero_();
  }
}

ComplexPair ComplexMlpImpl::forward(torch::Tensor re, torch::Tensor im, const torch::Tensor& invariant) {
  if (modulation) {
    TORCH_CHECK(invariant.defined() && invariant.size(0) == re.size(0), "ComplexMlp: modulation needs [", re.size(0),
                ", ", options.modulation_in(), "] invariant features");
    const auto chunks = sequential(modulation, invariant).chunk(2, 1);
    const torch::Tensor phase = chunks[0];
    // softplus(0) = ln 2: scale so that zero output means scale 1.
    const torch::Tensor scale = torch::softplus(chunks[1] + std::log(std::exp(1.0) - 1.0)) + 1e-8;
    const torch::Tensor c = torch::cos(phase) * scale, s = torch::sin(phase) * scale;
    std::tie(re, im) = ComplexPair{re * c - im * s, re * s + im * c};
  }
  for (size_t l = 0; l < layers.size(); ++l) {
    std::tie(re, im) = layers[l]->forward(re, im);
    if (l + 1 < layers.size()) {
      const torch::Tensor magnitude = torch::sqrt(re * re + im * im + 1e-8);
      const torch::Tensor gain = torch::gelu(magnitude + magnitude_bias[l]) / magnitude;
      re = re * gain;
      im = im * gain;
    }
  }
  return {re, im};
}

}  // namespace meshattn::nn
