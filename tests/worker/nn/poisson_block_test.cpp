#include "worker/nn/poisson_block.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <random>

#include "tests/worker/nn/nn_test_meshes.h"
#include "worker/nn/mesh_autograd.h"

namespace meshattn::nn {
namespace {

// The same mesh with every face's 2-D frame rotated by a random angle: G -> R G, and the
// divergence G^T A2 -> G^T R^T A2 = D R^T (A2 is one scalar per face's pair of rows).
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
  r.divergence = std::make_shared<SparseF>(SparseF(*m.divergence * SparseF(R.transpose())));
  r.divergence_t = std::make_shared<SparseF>(SparseF(r.divergence->transpose()));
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

// The sparse face average and divergence against their definitions on every committed mesh:
// the mean of each face's corners, and G^T (A2 * X) with the areas applied to the face field.
TEST(PoissonBlock, FaceMeanAndDivergenceMatchTheirDefinitions) {
  torch::manual_seed(5);
  for (const auto& named : testing::testMeshes()) {
    const MeshTensors m = testing::meshTensors(named.mesh, 0);
    const auto x = torch::randn({m.num_vertices, 5});
    const auto corners = x.index_select(0, m.faces.reshape({-1})).view({m.num_faces, 3, 5}).mean(1);
    EXPECT_LT((faceMean(m, x) - corners).abs().max().item<float>(), 1e-5f) << named.name;
    const auto re = torch::randn({m.num_faces, 5}), im = torch::randn({m.num_faces, 5});
    const auto a = m.face_areas.unsqueeze(1);
    const auto weighted = torch::stack({re * a, im * a}, 1).view({2 * m.num_faces, 5});
    const auto expected = sparseApply(m.gradient_t, m.gradient, weighted);
    EXPECT_LT((faceDivergence(m, re, im) - expected).abs().max().item<float>(),
              1e-5f * expected.abs().max().item<float>())
        << named.name;
  }
}

// Their backward passes too, on tensors scaled as the networks see them (length scale 1.7).
TEST(PoissonBlock, FaceMeanAndDivergenceGradientsMatchTheirDefinitions) {
  torch::manual_seed(6);
  const auto& mesh = testing::testMeshes()[0].mesh;
  geometry::OperatorOptions o;
  o.eigen.k = 0;
  const MeshTensors m = makeMeshTensors(mesh, geometry::computeOperators(mesh, o), 1.7);
  const auto re = torch::randn({m.num_faces, 4}, torch::requires_grad()),
             im = torch::randn({m.num_faces, 4}, torch::requires_grad());
  const auto w = torch::randn({m.num_vertices, 4});
  (faceDivergence(m, re, im) * w).sum().backward();
  const auto g_re = re.grad().clone(), g_im = im.grad().clone();
  re.grad().zero_();
  im.grad().zero_();
  const auto a = m.face_areas.unsqueeze(1);
  const auto weighted = torch::stack({re * a, im * a}, 1).view({2 * m.num_faces, 4});
  (sparseApply(m.gradient_t, m.gradient, weighted) * w).sum().backward();
  EXPECT_LT((g_re - re.grad()).abs().max().item<float>(), 1e-5f * re.grad().abs().max().item<float>());
  EXPECT_LT((g_im - im.grad()).abs().max().item<float>(), 1e-5f * im.grad().abs().max().item<float>());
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
