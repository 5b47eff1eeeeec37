#include "worker/nn/njf_head.h"

#include <torch/torch.h>

#include "worker/nn/mesh_autograd.h"
#include "worker/nn/poisson_block.h"

namespace meshattn::nn {

NjfHeadImpl::NjfHeadImpl(int64_t channels_) : channels(channels_) {
  TORCH_CHECK(channels > 0, "NjfHead: channels must be positive");
  jacobian_mlp = register_module(
      "jacobian_mlp", ComplexMlp(ComplexMlpOptions(channels, 3).hidden(channels).layers(2).modulation_in(channels)));
  // Start at the identity map: the predicted residual is zero.
  torch::NoGradGuard no_grad;
  jacobian_mlp->layers.back()->weight_re.zero_();
  jacobian_mlp->layers.back()->weight_im.zero_();
}

NjfOutput NjfHeadImpl::forward(const torch::Tensor& x, const MeshTensors& mesh) {
  TORCH_CHECK(x.dim() == 2 && x.size(0) == mesh.num_vertices && x.size(1) == channels, "NjfHead: x must be [",
              mesh.num_vertices, ", ", channels, "], got ", x.sizes());
  ComplexPair base;
  {
    torch::NoGradGuard no_grad;
    base = faceGradients(mesh, mesh.positions);
  }
  auto [re, im] = faceGradients(mesh, x);
  std::tie(re, im) = jacobian_mlp->forward(re, im, faceMean(mesh, x));
  NjfOutput out;
  out.jacobian_re = base.first + re;
  out.jacobian_im = base.second + im;
  out.vertices = poissonSolve(mesh.poisson, faceDivergence(mesh, out.jacobian_re, out.jacobian_im));
  return out;
}

}  // namespace meshattn::nn
