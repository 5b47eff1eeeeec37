#include "worker/nn/poisson_block.h"

#include <torch/torch.h>

#include "worker/nn/gemm.h"
#include "worker/nn/mesh_autograd.h"

namespace meshattn::nn {

ComplexPair faceGradients(const MeshTensors& mesh, const torch::Tensor& x) {
  const torch::Tensor g = sparseApply(mesh.gradient, mesh.gradient_t, x).view({mesh.num_faces, 2, x.size(1)});
  return {g.select(1, 0), g.select(1, 1)};
}

torch::Tensor faceDivergence(const MeshTensors& mesh, const torch::Tensor& re, const torch::Tensor& im) {
  const torch::Tensor interleaved = packComplex(re, im).view({2 * mesh.num_faces, re.size(1)});
  return sparseApply(mesh.divergence, mesh.divergence_t, interleaved);
}

torch::Tensor faceMean(const MeshTensors& mesh, const torch::Tensor& x) {
  return sparseApply(mesh.face_average, mesh.face_average_t, x);
}

PoissonBlockImpl::PoissonBlockImpl(const PoissonBlockOptions& options_) : options(options_) {
  const int64_t c = options.channels(), hidden = options.mlp_hidden() > 0 ? options.mlp_hidden() : 2 * c;
  TORCH_CHECK(c > 0, "PoissonBlock: channels must be positive");
  complex_mlp = register_module("complex_mlp", ComplexMlp(ComplexMlpOptions(c, c)
                                                              .hidden(c)
                                                              .layers(options.complex_layers())
                                                              .modulation_in(options.modulate() ? c : 0)));
  mlp1 = register_module(
      "mlp1", torch::nn::Sequential(torch::nn::Linear(2 * c, hidden), torch::nn::GELU(), torch::nn::Linear(hidden, c)));
  mlp2 = register_module(
      "mlp2", torch::nn::Sequential(torch::nn::Linear(c, hidden), torch::nn::GELU(), torch::nn::Linear(hidden, c)));
  layer_scale1 = register_parameter("layer_scale1", torch::ones({c}));
  layer_scale2 = register_parameter("layer_scale2", torch::ones({c}));
}

torch::Tensor PoissonBlockImpl::forward(const torch::Tensor& x, const MeshTensors& mesh) {
  TORCH_CHECK(x.dim() == 2 && x.size(0) == mesh.num_vertices && x.size(1) == options.channels(),
              "PoissonBlock: x must be [", mesh.num_vertices, ", ", options.channels(), "], got ", x.sizes());
  auto [re, im] = faceGradients(mesh, x);
  std::tie(re, im) = complex_mlp->forward(re, im, options.modulate() ? faceMean(mesh, x) : torch::Tensor());
  const torch::Tensor u = poissonSolve(mesh.poisson, faceDivergence(mesh, re, im));
  torch::Tensor y = x + layer_scale1 * sequential(mlp1, torch::cat({x, u}, 1));
  return y + layer_scale2 * sequential(mlp2, y);
}

}  // namespace meshattn::nn
