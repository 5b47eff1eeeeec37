#include "worker/nn/mesh_autograd.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "tests/worker/nn/nn_test_meshes.h"

namespace meshattn::nn {
namespace {

TEST(MeshAutograd, SparseApplyBackwardIsTheTranspose) {
  const MeshTensors m = testing::meshTensors(geometry::icosphere(2), 0);
  const auto x = torch::randn({m.num_vertices, 4}, torch::requires_grad());
  const auto w = torch::randn({2 * m.num_faces, 4});
  (sparseApply(m.gradient, m.gradient_t, x) * w).sum().backward();
  const auto expected = sparseApply(m.gradient_t, m.gradient, w);
  EXPECT_LT((x.grad() - expected).abs().max().item<float>(), 1e-5);
}

TEST(MeshAutograd, PoissonSolvePassesAFiniteDifferenceCheck) {
  // Two components (two octahedra) so the per-component constraints are exercised; float64.
  const MeshTensors m = testing::meshTensors(testing::testMeshes()[2].mesh, 0);
  const auto b = torch::randn({m.num_vertices, 2}, torch::dtype(torch::kFloat64).requires_grad(true));
  const auto w = torch::randn({m.num_vertices, 2}, torch::kFloat64);
  auto loss = [&](const torch::Tensor& in) { return (poissonSolve(m.poisson, in) * w).sum(); };
  loss(b).backward();
  const auto analytic = b.grad().clone();
  torch::NoGradGuard no_grad;
  const double h = 1e-6;
  double worst = 0;
  for (int64_t i = 0; i < m.num_vertices; ++i) {
    for (int64_t c = 0; c < 2; ++c) {
      auto plus = b.detach().clone(), minus = b.detach().clone();
      plus[i][c] += h;
      minus[i][c] -= h;
      const double fd = (loss(plus).item<double>() - loss(minus).item<double>()) / (2 * h);
      worst = std::max(worst, std::abs(fd - analytic[i][c].item<double>()));
    }
  }
  EXPECT_LT(worst, 1e-7);
}

TEST(MeshAutograd, ShapesAreChecked) {
  const MeshTensors m = testing::meshTensors(geometry::icosphere(1), 0);
  EXPECT_THROW(poissonSolve(m.poisson, torch::zeros({3, 1})), c10::Error);
  EXPECT_THROW(sparseApply(m.gradient, m.gradient_t, torch::zeros({3, 1})), c10::Error);
}

}  // namespace
}  // namespace meshattn::nn
