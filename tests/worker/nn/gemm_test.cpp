#include "worker/nn/gemm.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace meshattn::nn {
namespace {

double relativeError(const torch::Tensor& got, const torch::Tensor& expected) {
  return (got - expected).abs().max().item<double>() / expected.abs().max().item<double>();
}

TEST(Gemm, EqualsTheFloat64ProductForEveryOperandLayout) {
  torch::manual_seed(0);
  const int64_t m = 37, k = 129, n = 18;  // sizes no kernel tile divides
  const torch::Tensor a = torch::randn({m, k}), b = torch::randn({k, n});
  const torch::Tensor expected = torch::mm(a.to(torch::kFloat64), b.to(torch::kFloat64));
  const torch::Tensor a_t = a.t().contiguous().t();  // column-major view
  const torch::Tensor b_t = b.t().contiguous().t();
  const torch::Tensor a_strided = torch::randn({m, 2 * k}).narrow(1, 3, k).copy_(a);  // row stride 2k
  const torch::Tensor a_odd = torch::randn({m, k, 2}).select(2, 0).copy_(a);          // neither layout
  for (const auto& [x, y] : std::vector<std::pair<torch::Tensor, torch::Tensor>>{
           {a, b}, {a_t, b}, {a, b_t}, {a_t, b_t}, {a_strided, b}, {a_odd, b}}) {
    EXPECT_LT(relativeError(gemm(x, y).to(torch::kFloat64), expected), 1e-6);
  }
}

TEST(Gemm, AddsABiasRowOrAMatrixAndLeavesThemUnchanged) {
  torch::manual_seed(1);
  const torch::Tensor a = torch::randn({20, 30}), b = torch::randn({30, 12});
  const torch::Tensor bias = torch::randn({12}), row = torch::randn({1, 12}), matrix = torch::randn({20, 12});
  const torch::Tensor matrix_before = matrix.clone();
  EXPECT_LT(relativeError(gemm(a, b, bias), torch::addmm(bias, a, b)), 1e-6);
  EXPECT_LT(relativeError(gemm(a, b, row), torch::addmm(row, a, b)), 1e-6);
  EXPECT_LT(relativeError(gemm(a, b, matrix), torch::addmm(matrix, a, b)), 1e-6);
  EXPECT_TRUE(torch::equal(matrix, matrix_before));
}

TEST(Gemm, GradientsEqualAutogradThroughTorchAddmm) {
  torch::manual_seed(2);
  const torch::Tensor a0 = torch::randn({25, 40}), b0 = torch::randn({40, 9}), c0 = torch::randn({9});
  const torch::Tensor w = torch::randn({25, 9});
  auto grads = [&](bool ours) {
    const torch::Tensor a = a0.clone().requires_grad_(), b = b0.clone().requires_grad_(),
                        c = c0.clone().requires_grad_();
    // b enters transposed, the way the layers pass their weights.
    const torch::Tensor bt = b.t().contiguous().t();
    ((ours ? gemm(a, bt, c) : torch::addmm(c, a, bt)) * w).sum().backward();
    return std::vector<torch::Tensor>{a.grad(), b.grad(), c.grad()};
  };
  const auto ours = grads(true), expected = grads(false);
  for (size_t i = 0; i < 3; ++i) EXPECT_LT(relativeError(ours[i], expected[i]), 1e-6) << "input " << i;
}

TEST(Gemm, EmptyAndFloat64OperandsWork) {
  EXPECT_TRUE(torch::equal(gemm(torch::zeros({3, 0}), torch::zeros({0, 4})), torch::zeros({3, 4})));
  EXPECT_EQ(gemm(torch::zeros({0, 5}), torch::zeros({5, 4})).sizes(), (std::vector<int64_t>{0, 4}));
  const torch::Tensor a = torch::randn({4, 6}, torch::kFloat64), b = torch::randn({6, 2}, torch::kFloat64);
  const torch::Tensor out = gemm(a, b);
  EXPECT_EQ(out.scalar_type(), torch::kFloat64);
  EXPECT_LT(relativeError(out, torch::mm(a, b)), 1e-14);
}

TEST(Gemm, BadShapesAreRefusedWithTheirSizes) {
  EXPECT_THROW(gemm(torch::zeros({3, 4}), torch::zeros({5, 2})), c10::Error);
  EXPECT_THROW(gemm(torch::zeros({3, 4}), torch::zeros({4, 2}), torch::zeros({3})), c10::Error);
  EXPECT_THROW(gemm(torch::zeros({3, 4}), torch::zeros({4, 2}), torch::zeros({2, 2})), c10::Error);
  EXPECT_THROW(gemm(torch::zeros({3}), torch::zeros({3, 2})), c10::Error);
}

}  // namespace
}  // namespace meshattn::nn
