#include "worker/nn/poisson_block.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <random>

#include "tests/worker/nn/nn_test_meshes.h"

namespace meshattn::nn {
namespace {

// The same mesh with every face's 2-D frame rotated by a random angle: G -> R G.
MeshTensors rotateFrames(const MeshTensors& m, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> angle(0.0f, 6.2831853f);
  std::vector<Eigen::Triplet<float>> t;
  for (int64_t f = 0; f < m.num_faces; ++f) {
    const float a = angle(rng), c = std::cos(a), s = std::sin(a);
    t.emplace_back(2 * f, 2 * f, c);
    t.emplace_back(2 * f, 2 * f + 1, -s);
    t.emplace_back(2 * f + 1, 2 * f, s);
    t.emplace_back(2 * f + 1, 2 * f + 1, c);
  }
  SparseF R(2 * m.num_faces, 2 * m.num_faces);
  R.setFromTriplets(t.begin(), t.end());
  MeshTensors r = m;
  r.gradient = std::make_shared<SparseF>(R * *m.gradient);
  r.gradient_t = std::make_shared<SparseF>(SparseF(r.gradient->transpose()));
  return r;
}

TEST(PoissonBlock, EquivariantToPerFaceFrameRotations) {
  torch::manual_seed(0);
  const MeshTensors m = testing::meshTensors(testing::testMeshes()[0].mesh, 0);  // torus
  const MeshTensors rotated = rotateFrames(m, 3);
  PoissonBlock block(PoissonBlockOptions(16).complex_layers(3));
  const auto x = torch::randn({m.num_vertices, 16});
  torch::NoGradGuard no_grad;
  const auto a = block(x, m), b = block(x, rotated);
  EXPECT_LT((a - b).abs().max().item<float>(), 1e-4 * a.abs().max().item<float>());
  // A plain real MLP on the gradient components would not be: the face gradients differ.
  const auto [re, im] = faceGradients(m, x);
  const auto [re2, im2] = faceGradients(rotated, x);
  EXPECT_GT((re - re2).abs().max().item<float>(), 1e-2);
  EXPECT_LT(((re * re + im * im) - (re2 * re2 + im2 * im2)).abs().max().item<float>(), 1e-3);
}

TEST(PoissonBlock, ShapesGradientsAndBadInput) {
  const MeshTensors m = testing::meshTensors(geometry::icosphere(2), 0);
  PoissonBlock block(PoissonBlockOptions(8));
  const auto x = torch::randn({m.num_vertices, 8}, torch::requires_grad());
  const auto y = block(x, m);
  EXPECT_EQ(y.sizes(), x.sizes());
  y.pow(2).sum().backward();
  EXPECT_GT(x.grad().abs().sum().item<float>(), 0.0f);
  EXPECT_THROW(block(torch::randn({5, 8}), m), c10::Error);
}

}  // namespace
}  // namespace meshattn::nn
