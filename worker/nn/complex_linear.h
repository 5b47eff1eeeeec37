// Complex-valued layers on per-face tangent vectors (PoissonNet's ComplexMLP).
//
// A face's tangent vector (x, y) in its own frame is the complex number x + iy; a change of the
// face's frame multiplies it by e^{i phi}. Complex-linear maps, a modulation whose phase and scale
// come from rotation-invariant features, and a nonlinearity on the magnitude all commute with that
// rotation, so the MLP is equivariant to every face's frame choice.
//
//   re, im: [F, C] float32 (real and imaginary parts, C channels).
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/pimpl.h>
#include <torch/types.h>

#include <utility>
#include <vector>

namespace meshattn::nn {

using ComplexPair = std::pair<torch::Tensor, torch::Tensor>;  // (re, im)

// [re | im] as one [F, 2C] tensor (row f: C real parts, then C imaginary parts; viewed as
// [2F, C] it is the faces' interleaved rows). A view without a copy when re and im are the two
// halves of one such tensor, as the layers below produce them; a copy otherwise.
torch::Tensor packComplex(const torch::Tensor& re, const torch::Tensor& im);

// z -> W z with complex W (no bias: a bias would not commute with rotations).
class ComplexLinearImpl : public torch::nn::Module {
 public:
  ComplexLinearImpl(int64_t in, int64_t out);
  ComplexPair forward(const torch::Tensor& re, const torch::Tensor& im);
  torch::Tensor weight_re, weight_im;  // [out, in]
};
TORCH_MODULE(ComplexLinear);

struct ComplexMlpOptions {
  ComplexMlpOptions(int64_t in, int64_t out) : in_(in), out_(out) {}
  TORCH_ARG(int64_t, in);
  TORCH_ARG(int64_t, out);
  TORCH_ARG(int64_t, hidden) = 128;
  TORCH_ARG(int64_t, layers) = 2;         // complex-linear layers
  TORCH_ARG(int64_t, modulation_in) = 0;  // channels of the invariant features driving the modulation; 0: none
};

class ComplexMlpImpl : public torch::nn::Module {
 public:
  explicit ComplexMlpImpl(const ComplexMlpOptions& options);
  // invariant: [F, modulation_in] rotation-invariant per-face features (ignored without modulation).
  ComplexPair forward(torch::Tensor re, torch::Tensor im, const torch::Tensor& invariant = {});

  ComplexMlpOptions options;
  std::vector<ComplexLinear> layers;
  std::vector<torch::Tensor> magnitude_bias;
  torch::nn::Sequential modulation{nullptr};
};
TORCH_MODULE(ComplexMlp);

}  // namespace meshattn::nn
