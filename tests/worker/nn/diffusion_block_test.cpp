#include "worker/nn/diffusion_block.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <vector>

#include "tests/worker/nn/nn_test_meshes.h"
#include "worker/nn/mesh_autograd.h"

namespace meshattn::nn {
namespace {

// DiffusionNet's block as its paper writes it: diffuse, take the gradients, map them with the complex
// matrix, tanh of the dot product, MLP on the concatenation, residual.
torch::Tensor textbook(DiffusionBlock& block, const torch::Tensor& x, const MeshTensors& m) {
  const torch::Tensor t = torch::clamp_min(block->diffusion_time, 1e-8);
  const torch::Tensor spectral = torch::mm(m.eigenvectors.t(), x * m.mass.unsqueeze(1));
  const torch::Tensor xd = torch::mm(m.eigenvectors, spectral * torch::exp(-m.eigenvalues.unsqueeze(1) * t));
  const torch::Tensor zx = sparseApply(m.grad_x, m.grad_x_t, xd), zy = sparseApply(m.grad_y, m.grad_y_t, xd);
  const torch::Tensor &a_re = block->gradient_map->weight_re, &a_im = block->gradient_map->weight_im;
  const torch::Tensor wx = torch::mm(zx, a_re.t()) - torch::mm(zy, a_im.t());
  const torch::Tensor wy = torch::mm(zx, a_im.t()) + torch::mm(zy, a_re.t());
  return x + block->mlp->forward(torch::cat({x, xd, torch::tanh(zx * wx + zy * wy)}, 1));
}

// Random (not trained-looking zero) diffusion times, so the decay matters.
DiffusionBlock makeBlock(int64_t c) {
  DiffusionBlock block{DiffusionBlockOptions(c)};
  torch::NoGradGuard no_grad;
  block->diffusion_time.uniform_(0.0, 0.05);
  return block;
}

double relativeError(const torch::Tensor& got, const torch::Tensor& expected) {
  return (got - expected).abs().max().item<double>() / expected.abs().max().item<double>();
}

TEST(DiffusionBlock, EqualsTheTextbookFormulaOnEveryFixtureMesh) {
  torch::manual_seed(0);
  for (const auto& named : testing::testMeshes()) {
    const MeshTensors m = testing::meshTensors(named.mesh, std::min<int>(16, named.mesh.numVertices() - 1));
    for (const int64_t c : {16, 12}) {
      DiffusionBlock block = makeBlock(c);
      const torch::Tensor x = torch::randn({m.num_vertices, c});
      EXPECT_LT(relativeError(block->forward(x, m), textbook(block, x, m)), 1e-5) << named.name << ", C = " << c;
    }
  }
}

TEST(DiffusionBlock, FoldedInputLayerEqualsTheLayerThenTheBlock) {
  torch::manual_seed(1);
  const MeshTensors m = testing::meshTensors(geometry::icosphere(2), 24);
  DiffusionBlock block = makeBlock(32);
  torch::nn::Linear layer(3, 32);
  const torch::Tensor input = torch::randn({m.num_vertices, 3});
  EXPECT_LT(relativeError(block->forward(input, layer, m), block->forward(layer(input), m)), 1e-5);
}

TEST(DiffusionBlock, GradientsEqualAutogradThroughTheTextbookFormula) {
  torch::manual_seed(2);
  const MeshTensors m = testing::meshTensors(geometry::icosphere(2), 24);
  DiffusionBlock block = makeBlock(20);
  torch::nn::Linear layer(3, 20);
  const torch::Tensor input = torch::randn({m.num_vertices, 3}), w = torch::randn({m.num_vertices, 20});
  auto gradients = [&](bool fused) {
    block->zero_grad();
    layer->zero_grad();
    const torch::Tensor y = fused ? block->forward(input, layer, m) : textbook(block, layer(input), m);
    (y * w).sum().backward();
    std::vector<torch::Tensor> g;
    for (const auto& p : block->parameters()) g.push_back(p.grad().clone());
    for (const auto& p : layer->parameters()) g.push_back(p.grad().clone());
    return g;
  };
  const auto fused = gradients(true), expected = gradients(false);
  ASSERT_EQ(fused.size(), expected.size());
  for (size_t i = 0; i < fused.size(); ++i) EXPECT_LT(relativeError(fused[i], expected[i]), 1e-4) << "parameter " << i;
}

TEST(DiffusionBlock, BadInputIsRefused) {
  const MeshTensors m = testing::meshTensors(geometry::icosphere(1), 8);
  DiffusionBlock block = makeBlock(8);
  EXPECT_THROW(block->forward(torch::zeros({m.num_vertices, 7}), m), c10::Error);
  EXPECT_THROW(block->forward(torch::zeros({m.num_vertices, 3}), torch::nn::Linear(4, 8), m), c10::Error);
  const MeshTensors no_eigenpairs = testing::meshTensors(geometry::icosphere(1), 0);
  EXPECT_THROW(block->forward(torch::zeros({m.num_vertices, 8}), no_eigenpairs), c10::Error);
}

}  // namespace
}  // namespace meshattn::nn
