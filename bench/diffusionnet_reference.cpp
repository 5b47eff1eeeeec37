#include "bench/diffusionnet_reference.h"

#include <torch/torch.h>

#include <vector>

#include "worker/nn/diffusion_block.h"

namespace meshattn::bench {
namespace {

torch::Tensor toSparseCoo(const nn::SparseF& A) {
  std::vector<int64_t> rows, cols;
  std::vector<float> values;
  for (int64_t r = 0; r < A.outerSize(); ++r) {
    for (nn::SparseF::InnerIterator it(A, r); it; ++it) {
      rows.push_back(r);
      cols.push_back(it.col());
      values.push_back(it.value());
    }
  }
  const int64_t n = static_cast<int64_t>(values.size());
  const torch::Tensor indices = torch::stack({torch::tensor(rows), torch::tensor(cols)});
  return torch::sparse_coo_tensor(indices, torch::from_blob(values.data(), {n}, torch::kFloat32).clone(),
                                  {A.rows(), A.cols()})
      .coalesce();
}

}  // namespace

DiffusionNetReference::DiffusionNetReference(const nn::MeshModel& model, const nn::MeshTensors& mesh)
    : model_(model), mesh_(mesh), grad_x_(toSparseCoo(*mesh.grad_x)), grad_y_(toSparseCoo(*mesh.grad_y)) {
  TORCH_CHECK(model->config.backbone == nn::Backbone::kDiffusionNet && model->config.head == nn::HeadType::kLinear,
              "DiffusionNetReference: needs a DiffusionNet model with a linear head");
}

torch::Tensor DiffusionNetReference::forward(const torch::Tensor& features) {
  torch::Tensor x = model_->input_layer(features);
  for (size_t b = 0; b < model_->blocks->size(); ++b) {
    auto* block = model_->blocks[b]->as<nn::DiffusionBlock>();
    // LearnedTimeDiffusion, spectral: to basis, decay, from basis.
    const torch::Tensor t = torch::clamp_min(block->diffusion_time, 1e-8);
    const torch::Tensor spectral = torch::mm(mesh_.eigenvectors.t(), x * mesh_.mass.unsqueeze(1));
    const torch::Tensor decay = torch::exp(-mesh_.eigenvalues.unsqueeze(1) * t.unsqueeze(0));
    const torch::Tensor xd = torch::mm(mesh_.eigenvectors, spectral * decay);
    // SpatialGradientFeatures: gradients, the complex map A_re, A_im, tanh of the dot product.
    const torch::Tensor zx = torch::mm(grad_x_, xd), zy = torch::mm(grad_y_, xd);
    const torch::Tensor &a_re = block->gradient_map->weight_re, &a_im = block->gradient_map->weight_im;
    const torch::Tensor wx = torch::mm(zx, a_re.t()) - torch::mm(zy, a_im.t());
    const torch::Tensor wy = torch::mm(zy, a_re.t()) + torch::mm(zx, a_im.t());
    const torch::Tensor f = torch::tanh(zx * wx + zy * wy);
    // MiniMLP on the concatenation, residual.
    x = x + block->mlp->forward(torch::cat({x, xd, f}, 1));
  }
  return model_->linear_head(x);
}

}  // namespace meshattn::bench
