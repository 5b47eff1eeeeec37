#include "worker/nn/diffusion_block.h"

#include <torch/torch.h>

#include "worker/nn/gemm.h"
#include "worker/nn/gradient_features.h"

namespace meshattn::nn {

DiffusionBlockImpl::DiffusionBlockImpl(const DiffusionBlockOptions& options_) : options(options_) {
  const int64_t c = options.channels(), hidden = options.mlp_hidden() > 0 ? options.mlp_hidden() : c;
  TORCH_CHECK(c > 0, "DiffusionBlock: channels must be positive");
  diffusion_time = register_parameter("diffusion_time", torch::zeros({c}));
  gradient_map = register_module("gradient_map", ComplexLinear(c, c));
  mlp = register_module(
      "mlp", torch::nn::Sequential(torch::nn::Linear(3 * c, hidden), torch::nn::ReLU(),
                                   torch::nn::Linear(hidden, hidden), torch::nn::ReLU(), torch::nn::Linear(hidden, c)));
}

void DiffusionBlockImpl::checkMesh(const MeshTensors& mesh) const {
  TORCH_CHECK(mesh.eigenvectors.defined() && mesh.eigenvectors_mass_t.defined() && mesh.grad_x,
              "DiffusionBlock: the mesh needs eigenpairs and vertex gradients");
}

torch::Tensor DiffusionBlockImpl::forward(const torch::Tensor& x, const MeshTensors& mesh) {
  const int64_t c = options.channels();
  TORCH_CHECK(x.dim() == 2 && x.size(0) == mesh.num_vertices && x.size(1) == c, "DiffusionBlock: x must be [",
              mesh.num_vertices, ", ", c, "], got ", x.sizes());
  checkMesh(mesh);
  const auto* first = mlp[0]->as<torch::nn::Linear>();
  return forwardProjected(x, gemm(mesh.eigenvectors_mass_t, x), gemm(x, first->weight.narrow(1, 0, c).t(), first->bias),
                          mesh);
}

torch::Tensor DiffusionBlockImpl::forward(const torch::Tensor& input, const torch::nn::Linear& layer,
                                          const MeshTensors& mesh) {
  const int64_t c = options.channels();
  TORCH_CHECK(input.dim() == 2 && input.size(0) == mesh.num_vertices && layer->weight.size(0) == c &&
                  layer->weight.size(1) == input.size(1) && layer->bias.defined(),
              "DiffusionBlock: input must be [", mesh.num_vertices, ", F] with a Linear(F, ", c, ") layer, got ",
              input.sizes(), " and ", layer->weight.sizes());
  checkMesh(mesh);
  const torch::Tensor &w = layer->weight, &b = layer->bias;
  const auto* first = mlp[0]->as<torch::nn::Linear>();
  const torch::Tensor w1 = first->weight.narrow(1, 0, c);  // [hidden, C]
  // Phi^T M (input W^T + 1 b^T) = (Phi^T M input) W^T + (Phi^T M 1) b^T
  const torch::Tensor projected =
      gemm(gemm(mesh.eigenvectors_mass_t, input), w.t(), torch::outer(mesh.eigenvectors_mass_t.sum(1), b));
  // (input W^T + 1 b^T) W1^T + b1 = input (W1 W)^T + (b1 + W1 b)
  const torch::Tensor hidden = gemm(input, gemm(w1, w).t(), torch::addmv(first->bias, w1, b));
  return forwardProjected(gemm(input, w.t(), b), projected, hidden, mesh);
}

torch::Tensor DiffusionBlockImpl::forwardProjected(const torch::Tensor& x, const torch::Tensor& projected,
                                                   torch::Tensor h, const MeshTensors& mesh) {
  const int64_t c = options.channels();
  const torch::Tensor t = torch::clamp_min(diffusion_time, 1e-8);
  const torch::Tensor spectral = projected * torch::exp(-mesh.eigenvalues.unsqueeze(1) * t.unsqueeze(0));  // [k, C]
  // The gradient map acts on channels and the gradients on vertices, so the map is applied to the
  // k spectral coefficients instead of the V diffused values: one [V, k] x [k, 3C] product gives
  // x_d and x_d A_re^T, x_d A_im^T, where the direct form needs four [V, C] x [C, C] products more.
  const torch::Tensor maps = torch::cat({gradient_map->weight_re.t(), gradient_map->weight_im.t()}, 1);  // [C, 2C]
  const torch::Tensor q = gemm(mesh.eigenvectors, torch::cat({spectral, gemm(spectral, maps)}, 1));
  const torch::Tensor xd = q.narrow(1, 0, c);
  const torch::Tensor features = gradientFeatures(mesh, q);
  // The first MLP layer on [x, x_d, f], one product per part (no [V, 3C] concatenation).
  const auto *first = mlp[0]->as<torch::nn::Linear>(), *second = mlp[2]->as<torch::nn::Linear>(),
             *third = mlp[4]->as<torch::nn::Linear>();
  h = gemm(xd, first->weight.narrow(1, c, c).t(), h);
  h = gemm(features, first->weight.narrow(1, 2 * c, c).t(), h).relu_();
  h = gemm(h, second->weight.t(), second->bias).relu_();
  return gemm(h, third->weight.t(), x + third->bias);
}

}  // namespace meshattn::nn
