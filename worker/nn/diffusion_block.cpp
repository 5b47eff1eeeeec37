#include "worker/nn/diffusion_block.h"

#include <torch/torch.h>

#include "worker/nn/mesh_autograd.h"

namespace meshattn::nn {

DiffusionBlockImpl::DiffusionBlockImpl(const DiffusionBlockOptions& options_) : options(options_) {
  const int64_t c = options.channels(), hidden = options.mlp_hidden() > 0 ? options.mlp_hidden() : c;
  TORCH_CHECK(c > 0, "DiffusionBlock: channels must be positive");
  diffusion_time = register_parameter("diffusion_time", torch::zeros({c}));
  gradient_map = register_module("gradient_map", ComplexLinear(c, c));
  mlp = register_module("mlp", torch::nn::Sequential(torch::nn::Linear(3 * c, hidden), torch::nn::ReLU(),
                                                     torch::nn::Linear(hidden, hidden), torch::nn::ReLU(),
                                                     torch::nn::Linear(hidden, c)));
}

torch::Tensor DiffusionBlockImpl::forward(const torch::Tensor& x, const MeshTensors& mesh) {
  TORCH_CHECK(x.dim() == 2 && x.size(0) == mesh.num_vertices && x.size(1) == options.channels(),
              "DiffusionBlock: x must be [", mesh.num_vertices, ", ", options.channels(), "], got ", x.sizes());
  TORCH_CHECK(mesh.eigenvectors.defined() && mesh.grad_x, "DiffusionBlock: the mesh needs eigenpairs and vertex gradients");
  const torch::Tensor t = torch::clamp_min(diffusion_time, 1e-8);
  const torch::Tensor spectral = torch::mm(mesh.eigenvectors.t(), x * mesh.mass.unsqueeze(1));  // [k, C]
  const torch::Tensor decay = torch::exp(-mesh.eigenvalues.unsqueeze(1) * t.unsqueeze(0));
  const torch::Tensor xd = torch::mm(mesh.eigenvectors, spectral * decay);
  const torch::Tensor zx = sparseApply(mesh.grad_x, mesh.grad_x_t, xd), zy = sparseApply(mesh.grad_y, mesh.grad_y_t, xd);
  const auto [wx, wy] = gradient_map->forward(zx, zy);
  const torch::Tensor features = torch::tanh(zx * wx + zy * wy);
  return x + mlp->forward(torch::cat({x, xd, features}, 1));
}

}  // namespace meshattn::nn
