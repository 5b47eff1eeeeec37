#include "worker/nn/gradient_features.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "tests/worker/nn/nn_test_meshes.h"
#include "worker/nn/mesh_autograd.h"

namespace meshattn::nn {
namespace {

// The unfused formula: z = grad u, w = A z on the complex gradients, f = tanh(Re(conj(z) w)).
// magnitude (if given) receives |z_x w_x| + |z_y w_y|, the scale of the pre-activation's rounding.
torch::Tensor direct(const MeshTensors& m, const torch::Tensor& q, torch::Tensor* magnitude = nullptr) {
  const int64_t c = q.size(1) / 3;
  const torch::Tensor gx = sparseApply(m.grad_x, m.grad_x_t, q), gy = sparseApply(m.grad_y, m.grad_y_t, q);
  const torch::Tensor zx = gx.narrow(1, 0, c), zy = gy.narrow(1, 0, c);
  const torch::Tensor wx = gx.narrow(1, c, c) - gy.narrow(1, 2 * c, c);
  const torch::Tensor wy = gx.narrow(1, 2 * c, c) + gy.narrow(1, c, c);
  if (magnitude) *magnitude = (zx * wx).abs() + (zy * wy).abs();
  return torch::tanh(zx * wx + zy * wy);
}

// q = [u, u A_re^T, u A_im^T] for random u and A, so the test also checks the commuting of the map.
torch::Tensor makeQ(int64_t v, int64_t c, double scale) {
  const torch::Tensor u = torch::randn({v, c}) * scale;
  const torch::Tensor a_re = torch::randn({c, c}) / std::sqrt(double(c)),
                      a_im = torch::randn({c, c}) / std::sqrt(double(c));
  return torch::cat({u, torch::mm(u, a_re.t()), torch::mm(u, a_im.t())}, 1);
}

TEST(GradientFeatures, EqualTheUnfusedFormulaOnEveryFixtureMesh) {
  torch::manual_seed(0);
  for (const auto& named : testing::testMeshes()) {
    const MeshTensors m = testing::meshTensors(named.mesh, 0);
    // 32 channels: the vector path only; 21: vector lanes plus a scalar tail. The scales put the
    // pre-activations in tanh's linear part, its bend and its saturation.
    for (const int64_t c : {32, 21}) {
      for (const double scale : {1e-3, 0.05, 1.0}) {
        const torch::Tensor q = makeQ(m.num_vertices, c, scale);
        torch::Tensor magnitude;
        const torch::Tensor expected = direct(m, q, &magnitude), got = gradientFeatures(m, q);
        ASSERT_EQ(got.sizes(), expected.sizes());
        // Both sum in float32 in different orders: allow a few ulps of the pre-activation's terms,
        // carried through tanh's slope 1 - f^2, plus the tanh's own error.
        const torch::Tensor allowed = 1e-6 + 1e-5 * magnitude * (1 - expected * expected);
        EXPECT_TRUE(((got - expected).abs() <= allowed).all().item<bool>())
            << named.name << ", " << c << " channels, scale " << scale << ": largest error "
            << (got - expected).abs().max().item<double>();
        // Relative accuracy where tanh is linear: f is tiny there, and must be right relative to itself.
        if (scale == 1e-3) {
          const torch::Tensor big = expected.abs() > 1e-3 * expected.abs().max();
          EXPECT_LT(((got - expected).abs() / expected.abs()).masked_select(big).max().item<double>(), 1e-4)
              << named.name;
        }
      }
    }
  }
}

TEST(GradientFeatures, TanhIsAccurateOverItsWholeRange) {
  // A one-vertex stencil makes the pre-activation z_x w_x + z_y w_y controllable: with grad_y zero
  // and grad_x the identity, q = [s, 1, 0] gives f = tanh(s).
  MeshTensors m;
  const int64_t v = 4001;
  m.num_vertices = v;
  SparseF identity(v, v), zero(v, v);
  identity.setIdentity();
  identity.makeCompressed();
  zero.makeCompressed();
  m.grad_x = m.grad_x_t = std::make_shared<SparseF>(identity);
  m.grad_y = m.grad_y_t = std::make_shared<SparseF>(zero);
  const torch::Tensor s = torch::linspace(-20.0, 20.0, v * 16).reshape({v, 16});
  const torch::Tensor q = torch::cat({s, torch::ones({v, 16}), torch::zeros({v, 16})}, 1);
  const torch::Tensor got = gradientFeatures(m, q).to(torch::kFloat64), expected = torch::tanh(s.to(torch::kFloat64));
  EXPECT_LT(((got - expected).abs() / expected.abs().clamp_min(1e-30)).max().item<double>(), 4e-7);
  EXPECT_EQ(got.abs().max().item<double>(), 1.0);                         // saturates exactly
  EXPECT_EQ((got * s.to(torch::kFloat64) < 0).sum().item<int64_t>(), 0);  // odd, sign kept
}

TEST(GradientFeatures, BackwardEqualsAutogradThroughTheUnfusedFormula) {
  torch::manual_seed(1);
  const MeshTensors m = testing::meshTensors(geometry::icosphere(2), 0);
  const torch::Tensor q0 = makeQ(m.num_vertices, 21, 0.05), w = torch::randn({m.num_vertices, 21});
  const torch::Tensor q1 = q0.clone().requires_grad_(true), q2 = q0.clone().requires_grad_(true);
  (gradientFeatures(m, q1) * w).sum().backward();
  (direct(m, q2) * w).sum().backward();
  const double scale = q2.grad().abs().max().item<double>();
  EXPECT_LT((q1.grad() - q2.grad()).abs().max().item<double>(), 1e-5 * scale);
}

TEST(GradientFeatures, BadInputIsRefused) {
  const MeshTensors m = testing::meshTensors(geometry::icosphere(1), 0);
  EXPECT_THROW(gradientFeatures(m, torch::zeros({m.num_vertices, 10})), c10::Error);      // not 3C
  EXPECT_THROW(gradientFeatures(m, torch::zeros({m.num_vertices + 1, 12})), c10::Error);  // wrong V
  EXPECT_THROW(gradientFeatures(m, torch::zeros({m.num_vertices, 12}, torch::kFloat64)), c10::Error);
  MeshTensors no_gradients = m;
  no_gradients.grad_x.reset();
  EXPECT_THROW(gradientFeatures(no_gradients, torch::zeros({m.num_vertices, 12})), c10::Error);
}

}  // namespace
}  // namespace meshattn::nn
