#include "worker/nn/attention_kernel.h"

#include <ATen/Parallel.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

namespace meshattn::nn {
namespace {

torch::TensorOptions f64() { return torch::TensorOptions().dtype(torch::kFloat64); }

// LibTorch starts with one intra-op thread here; two exercise the parallel tiles and the per-thread
// dK/dV accumulators.
class TwoThreads : public ::testing::Environment {
 public:
  void SetUp() override { at::set_num_threads(2); }
};
const auto* const kTwoThreads = ::testing::AddGlobalTestEnvironment(new TwoThreads);

TEST(AttentionKernel, RunsOnTwoThreads) { EXPECT_EQ(at::get_num_threads(), 2); }

TEST(AttentionKernel, ChunkedEqualsDenseWhenTilesDoNotDivide) {
  torch::manual_seed(1);
  const auto q = torch::randn({2, 50, 5}, f64()), k = torch::randn({2, 61, 5}, f64()),
             v = torch::randn({2, 61, 3}, f64());
  const auto bias = torch::randn({61}, f64());
  const auto dense = denseAttention(q, k, v, bias, 0.4);
  for (const AttentionTiles tiles :
       {AttentionTiles{7, 13}, AttentionTiles{50, 61}, AttentionTiles{1, 1}, AttentionTiles{1024, 4096}}) {
    const auto chunked = chunkedAttention(q, k, v, bias, 0.4, tiles);
    EXPECT_LT((chunked - dense).abs().max().item<double>(), 1e-10) << tiles.query << "x" << tiles.key;
  }
}

TEST(AttentionKernel, GradientsEqualAutogradThroughTheDenseFormula) {
  torch::manual_seed(2);
  auto make = [](std::vector<int64_t> shape) { return torch::randn(shape, f64()).requires_grad_(true); };
  const auto q = make({2, 37, 4}), k = make({2, 29, 4}), v = make({2, 29, 6});
  const auto bias = torch::randn({29}, f64());
  const auto w = torch::randn({2, 37, 6}, f64());  // a random linear functional of the output
  (chunkedAttention(q, k, v, bias, 0.7, {8, 5}) * w).sum().backward();
  const auto gq = q.grad().clone(), gk = k.grad().clone(), gv = v.grad().clone();
  q.grad().zero_();
  k.grad().zero_();
  v.grad().zero_();
  (denseAttention(q, k, v, bias, 0.7) * w).sum().backward();
  EXPECT_LT((gq - q.grad()).abs().max().item<double>(), 1e-10);
  EXPECT_LT((gk - k.grad()).abs().max().item<double>(), 1e-10);
  EXPECT_LT((gv - v.grad()).abs().max().item<double>(), 1e-10);
}

TEST(AttentionKernel, MassWeightingIsAQuadrature) {
  // Splitting a key into two copies that share its mass leaves mass-weighted attention unchanged;
  // plain softmax attention counts the key twice.
  torch::manual_seed(3);
  const auto q = torch::randn({1, 10, 4}, f64()), k = torch::randn({1, 6, 4}, f64()),
             v = torch::randn({1, 6, 2}, f64());
  const auto mass = torch::rand({6}, f64()) + 0.1;
  const auto k2 = torch::cat({k, k.narrow(1, 0, 1)}, 1), v2 = torch::cat({v, v.narrow(1, 0, 1)}, 1);
  auto mass2 = torch::cat({mass, mass.narrow(0, 0, 1)});
  mass2[0] = mass[0] / 2;
  mass2[6] = mass[0] / 2;
  const auto a = chunkedAttention(q, k, v, massBias(mass), 0.5), b = chunkedAttention(q, k2, v2, massBias(mass2), 0.5);
  EXPECT_LT((a - b).abs().max().item<double>(), 1e-7);  // 1e-8 in the bias is the only difference
  const auto zeros6 = torch::zeros({6}, f64()), zeros7 = torch::zeros({7}, f64());
  EXPECT_GT(
      (chunkedAttention(q, k, v, zeros6, 0.5) - chunkedAttention(q, k2, v2, zeros7, 0.5)).abs().max().item<double>(),
      1e-3);
}

TEST(AttentionKernel, Float32AndLargeScoresStayFinite) {
  // Scores in the thousands would overflow a naive exp; the running max keeps everything finite.
  torch::manual_seed(4);
  const auto q = torch::randn({1, 300, 8}) * 30, k = torch::randn({1, 300, 8}) * 30, v = torch::randn({1, 300, 8});
  const auto out = chunkedAttention(q, k, v, torch::zeros({300}), 1.0, {64, 100});
  EXPECT_TRUE(torch::isfinite(out).all().item<bool>());
  // Against the float64 formula: float32 rounds each score by about 6e-8 |s|, which moves the
  // output by at most that times the largest |v| (softmax is 1-Lipschitz per logit in the max norm).
  const auto reference = denseAttention(q.to(torch::kFloat64), k.to(torch::kFloat64), v.to(torch::kFloat64),
                                        torch::zeros({300}, torch::kFloat64), 1.0);
  const double s_max = torch::matmul(q, k.transpose(1, 2)).abs().max().item<double>();
  const double tolerance = 8 * 6e-8 * s_max * v.abs().max().item<double>();
  EXPECT_LT((out.to(torch::kFloat64) - reference).abs().max().item<double>(), tolerance);
  EXPECT_GT(s_max, 1000.0);
}

TEST(AttentionKernel, BadShapesAreRefusedWithAMessage) {
  const auto q = torch::randn({1, 4, 3}), k = torch::randn({1, 5, 3}), v = torch::randn({1, 5, 2});
  try {
    chunkedAttention(q, k, v, torch::zeros({4}), 1.0);
    FAIL();
  } catch (const c10::Error& e) {
    EXPECT_NE(std::string(e.what()).find("bias must be [5]"), std::string::npos) << e.what();
  }
  EXPECT_THROW(chunkedAttention(q, torch::randn({1, 5, 4}), v, torch::zeros({5}), 1.0), c10::Error);
  EXPECT_THROW(chunkedAttention(q, k, v, torch::zeros({5}), 1.0, {0, 4}), c10::Error);
  EXPECT_THROW(massBias(-torch::ones({3})), c10::Error);
}

}  // namespace
}  // namespace meshattn::nn
