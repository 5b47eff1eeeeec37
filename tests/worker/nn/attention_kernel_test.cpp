#include "worker/nn/attention_kernel.h"

#include <ATen/Parallel.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "worker/nn/register_tile_attention.h"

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

bool registerTiles() { return fused::registers::supported(); }

// The fused kernel's tile products: as chunkedAttention picks them, sgemm tiles, and register
// tiles at every width where the CPU has AVX-512.
std::vector<AttentionKernel> fusedKernels() {
  std::vector<AttentionKernel> kernels = {AttentionKernel::kFused, AttentionKernel::kFusedSgemm};
  if (registerTiles()) kernels.push_back(AttentionKernel::kFusedRegisters);
  return kernels;
}

std::string nameOf(AttentionKernel kernel) {
  switch (kernel) {
    case AttentionKernel::kFused:
      return "fused";
    case AttentionKernel::kFusedRegisters:
      return "registers";
    case AttentionKernel::kFusedSgemm:
      return "sgemm";
    case AttentionKernel::kReference:
      break;
  }
  return "reference";
}

TEST(AttentionKernel, ChunkedEqualsDenseWhenTilesDoNotDivide) {
  torch::manual_seed(1);
  const auto q = torch::randn({2, 50, 5}, f64()), k = torch::randn({2, 61, 5}, f64()),
             v = torch::randn({2, 61, 3}, f64());
  const auto bias = torch::randn({61}, f64());
  const auto dense = denseAttention(q, k, v, bias, 0.4);
  for (const auto& [tq, tk] : std::vector<std::pair<int64_t, int64_t>>{{7, 13}, {50, 61}, {1, 1}, {1024, 4096}}) {
    const auto chunked = chunkedAttention(q, k, v, bias, 0.4, {AttentionKernel::kReference, tq, tk});
    EXPECT_LT((chunked - dense).abs().max().item<double>(), 1e-10) << tq << "x" << tk;
    // float64 always takes the reference, whatever the options ask for.
    EXPECT_LT(
        (chunkedAttention(q, k, v, bias, 0.4, {AttentionKernel::kFused, tq, tk}) - dense).abs().max().item<double>(),
        1e-10);
  }
}

// The fused float32 kernel against the float64 formula, at tiles that split the 16-lane vectors
// (61 keys: 3 full lane groups and a tail of 13) and at tiles of one row or one key.
TEST(AttentionKernel, FusedEqualsDenseToFloatRounding) {
  torch::manual_seed(11);
  const auto q = torch::randn({3, 70, 16}), k = torch::randn({3, 61, 16}), v = torch::randn({3, 61, 8});
  const auto bias = massBias(torch::rand({61}) + 0.05);
  const auto dense = denseAttention(q.to(torch::kFloat64), k.to(torch::kFloat64), v.to(torch::kFloat64),
                                    bias.to(torch::kFloat64), 0.25);
  for (const auto& [tq, tk] :
       std::vector<std::pair<int64_t, int64_t>>{{0, 0}, {7, 13}, {70, 61}, {1, 1}, {64, 16}, {5, 1000}}) {
    for (const AttentionKernel kernel : fusedKernels()) {
      const auto fused = chunkedAttention(q, k, v, bias, 0.25, {kernel, tq, tk});
      ASSERT_EQ(fused.sizes(), dense.sizes());
      EXPECT_LT((fused.to(torch::kFloat64) - dense).abs().max().item<double>(), 2e-6)
          << nameOf(kernel) << " at " << tq << "x" << tk;
    }
  }
}

TEST(AttentionKernel, FusedGradientsEqualTheReference) {
  torch::manual_seed(12);
  auto make = [](std::vector<int64_t> shape) { return torch::randn(shape).requires_grad_(true); };
  const auto q = make({4, 45, 8}), k = make({4, 53, 8}), v = make({4, 53, 12});
  const auto bias = massBias(torch::rand({53}) + 0.05);
  const auto w = torch::randn({4, 45, 12});
  auto gradients = [&](const AttentionOptions& options) {
    for (const auto& t : {q, k, v}) {
      if (t.grad().defined()) t.grad().zero_();
    }
    (chunkedAttention(q, k, v, bias, 0.35, options) * w).sum().backward();
    return std::vector<torch::Tensor>{q.grad().clone(), k.grad().clone(), v.grad().clone()};
  };
  const auto reference = gradients({AttentionKernel::kReference, 0, 0});
  for (const auto& [tq, tk] : std::vector<std::pair<int64_t, int64_t>>{{0, 0}, {6, 17}, {1, 1}, {45, 53}}) {
    for (const AttentionKernel kernel : fusedKernels()) {
      const auto fused = gradients({kernel, tq, tk});
      for (size_t i = 0; i < 3; ++i) {
        const double scale = reference[i].abs().max().item<double>();
        EXPECT_LT((fused[i] - reference[i]).abs().max().item<double>(), 2e-5 * scale)
            << nameOf(kernel) << ": gradient " << i << " at " << tq << "x" << tk;
      }
    }
  }
}

// The [N, 3W] projection's per-head views are read in place; the result is the same as from
// contiguous copies, and it is an [H, N, Dv] view of row-major [N, H x Dv] storage.
TEST(AttentionKernel, FusedReadsHeadViewsInPlace) {
  torch::manual_seed(13);
  const int64_t n = 90, h = 4, d = 8;
  const auto qkv = torch::randn({n, 3 * h * d});
  auto split = [&](int64_t i) { return qkv.narrow(1, i * h * d, h * d).view({n, h, d}).permute({1, 0, 2}); };
  const auto bias = massBias(torch::rand({n}) + 0.05);
  for (const AttentionKernel kernel : fusedKernels()) {
    const auto in_place = chunkedAttention(split(0), split(1), split(2), bias, 0.3, {kernel});
    const auto copied =
        chunkedAttention(split(0).contiguous(), split(1).contiguous(), split(2).contiguous(), bias, 0.3, {kernel});
    EXPECT_EQ((in_place - copied).abs().max().item<float>(), 0.0f) << nameOf(kernel);
    EXPECT_TRUE(in_place.permute({1, 0, 2}).is_contiguous()) << nameOf(kernel);
  }
}

// Every thread count gives the reference's answer to float rounding (the work split and the
// per-thread dK/dV accumulators change with it).
TEST(AttentionKernel, FusedEqualsTheReferenceAtOneToFourThreads) {
  torch::manual_seed(14);
  const auto q = torch::randn({2, 300, 16}).requires_grad_(true), k = torch::randn({2, 300, 16}).requires_grad_(true),
             v = torch::randn({2, 300, 16}).requires_grad_(true);
  const auto bias = massBias(torch::rand({300}) + 0.05);
  const auto w = torch::randn({2, 300, 16});
  auto run = [&](AttentionKernel kernel) {
    for (const auto& t : {q, k, v}) {
      if (t.grad().defined()) t.grad().zero_();
    }
    const auto out = chunkedAttention(q, k, v, bias, 0.25, {kernel, 32, 64});
    (out * w).sum().backward();
    return std::vector<torch::Tensor>{out.detach().clone(), q.grad().clone(), k.grad().clone(), v.grad().clone()};
  };
  const auto reference = run(AttentionKernel::kReference);
  for (int threads = 1; threads <= 4; ++threads) {
    at::set_num_threads(threads);
    for (const AttentionKernel kernel : fusedKernels()) {
      const auto fused = run(kernel);
      for (size_t i = 0; i < fused.size(); ++i) {
        const double scale = reference[i].abs().max().item<double>();
        EXPECT_LT((fused[i] - reference[i]).abs().max().item<double>(), 2e-5 * scale)
            << nameOf(kernel) << ": result " << i << " on " << threads;
      }
    }
  }
  at::set_num_threads(2);
}

// Register tiles pad queries to 8 rows, keys to 64 and value channels to 16: every width and
// count around those (one channel, 5, 16, 33, 126; one key, 63, 65, 130) gives the float64
// formula's output and the reference's gradients.
TEST(AttentionKernel, RegisterTilesEqualTheFormulaAtEveryPadding) {
  if (!registerTiles()) {
    EXPECT_THROW(chunkedAttention(torch::randn({1, 4, 3}), torch::randn({1, 5, 3}), torch::randn({1, 5, 2}),
                                  torch::zeros({5}), 1.0, {AttentionKernel::kFusedRegisters}),
                 c10::Error);
    return;
  }
  torch::manual_seed(15);
  struct Case {
    int64_t heads, nq, nk, d, dv;
  };
  for (const Case& c : std::vector<Case>{{1, 1, 1, 1, 1},
                                         {2, 9, 63, 5, 7},
                                         {3, 17, 65, 16, 16},
                                         {1, 70, 130, 33, 20},
                                         {1, 40, 100, 126, 126},
                                         {4, 130, 7, 8, 8}}) {
    auto make = [](std::vector<int64_t> shape) { return torch::randn(shape).requires_grad_(true); };
    const auto q = make({c.heads, c.nq, c.d}), k = make({c.heads, c.nk, c.d}), v = make({c.heads, c.nk, c.dv});
    const auto bias = massBias(torch::rand({c.nk}) + 0.05);
    const auto w = torch::randn({c.heads, c.nq, c.dv});
    const double scale = 1.0 / std::sqrt(double(c.d));
    const auto dense = denseAttention(q.detach().to(torch::kFloat64), k.detach().to(torch::kFloat64),
                                      v.detach().to(torch::kFloat64), bias.to(torch::kFloat64), scale);
    auto run = [&](AttentionKernel kernel, int64_t tq, int64_t tk) {
      for (const auto& t : {q, k, v}) {
        if (t.grad().defined()) t.grad().zero_();
      }
      const auto out = chunkedAttention(q, k, v, bias, scale, {kernel, tq, tk});
      (out * w).sum().backward();
      return std::vector<torch::Tensor>{out.detach().clone(), q.grad().clone(), k.grad().clone(), v.grad().clone()};
    };
    const auto reference = run(AttentionKernel::kReference, 0, 0);
    for (const auto& [tq, tk] : std::vector<std::pair<int64_t, int64_t>>{{0, 0}, {1, 1}, {24, 100}}) {
      const auto registers = run(AttentionKernel::kFusedRegisters, tq, tk);
      EXPECT_LT((registers[0].to(torch::kFloat64) - dense).abs().max().item<double>(), 2e-6)
          << c.heads << "x" << c.nq << "x" << c.nk << "x" << c.d << "x" << c.dv << " at " << tq << "x" << tk;
      for (size_t i = 1; i < 4; ++i) {
        const double largest = reference[i].abs().max().item<double>();
        EXPECT_LE((registers[i] - reference[i]).abs().max().item<double>(), 2e-5 * largest)  // one key: both 0
            << "gradient " << i << " of " << c.heads << "x" << c.nq << "x" << c.nk << "x" << c.d << "x" << c.dv;
      }
    }
  }
}

// kFused takes register tiles for heads of at most 16 channels on AVX-512 CPUs and sgemm tiles
// otherwise; float64 and the reference kernel path take the reference.
TEST(AttentionKernel, FusedPicksTilesByHeadWidth) {
  const AttentionOptions fused{AttentionKernel::kFused};
  const std::string narrow = registerTiles() ? "registers" : "sgemm";
  EXPECT_EQ(attentionTiles(fused, torch::kFloat32, 16, 16), narrow);
  EXPECT_EQ(attentionTiles(fused, torch::kFloat32, 8, 8), narrow);
  EXPECT_EQ(attentionTiles(fused, torch::kFloat32, 32, 32), "sgemm");
  EXPECT_EQ(attentionTiles(fused, torch::kFloat32, 126, 126), "sgemm");
  EXPECT_EQ(attentionTiles({AttentionKernel::kFusedSgemm}, torch::kFloat32, 16, 16), "sgemm");
  EXPECT_EQ(attentionTiles(fused, torch::kFloat64, 16, 16), "reference");
  EXPECT_EQ(attentionTiles({AttentionKernel::kReference}, torch::kFloat32, 16, 16), "reference");
  if (registerTiles()) {
    EXPECT_EQ(attentionTiles({AttentionKernel::kFusedRegisters}, torch::kFloat32, 126, 126), "registers");
  }
}

TEST(AttentionKernel, GradientsEqualAutogradThroughTheDenseFormula) {
  torch::manual_seed(2);
  auto make = [](std::vector<int64_t> shape) { return torch::randn(shape, f64()).requires_grad_(true); };
  const auto q = make({2, 37, 4}), k = make({2, 29, 4}), v = make({2, 29, 6});
  const auto bias = torch::randn({29}, f64());
  const auto w = torch::randn({2, 37, 6}, f64());  // a random linear functional of the output
  (chunkedAttention(q, k, v, bias, 0.7, {AttentionKernel::kReference, 8, 5}) * w).sum().backward();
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
  // Against the float64 formula: float32 rounds each score by about 6e-8 |s|, which moves the
  // output by at most that times the largest |v| (softmax is 1-Lipschitz per logit in the max norm).
  const auto reference = denseAttention(q.to(torch::kFloat64), k.to(torch::kFloat64), v.to(torch::kFloat64),
                                        torch::zeros({300}, torch::kFloat64), 1.0);
  const double s_max = torch::matmul(q, k.transpose(1, 2)).abs().max().item<double>();
  const double tolerance = 8 * 6e-8 * s_max * v.abs().max().item<double>();
  EXPECT_GT(s_max, 1000.0);
  std::vector<AttentionKernel> kernels = fusedKernels();
  kernels.push_back(AttentionKernel::kReference);
  for (const AttentionKernel kernel : kernels) {
    const auto out = chunkedAttention(q, k, v, torch::zeros({300}), 1.0, {kernel, 64, 100});
    EXPECT_TRUE(torch::isfinite(out).all().item<bool>()) << nameOf(kernel);
    EXPECT_LT((out.to(torch::kFloat64) - reference).abs().max().item<double>(), tolerance) << nameOf(kernel);
  }
}

// A NaN in a query reaches that query's output on every kernel instead of being exponentiated
// into a finite (wrong) weight; the other rows stay finite.
TEST(AttentionKernel, ANaNQueryGivesANaNRow) {
  torch::manual_seed(5);
  auto q = torch::randn({2, 40, 16});
  const auto k = torch::randn({2, 70, 16}), v = torch::randn({2, 70, 16});
  q[1][7][3] = std::numeric_limits<float>::quiet_NaN();
  std::vector<AttentionKernel> kernels = fusedKernels();
  kernels.push_back(AttentionKernel::kReference);
  for (const AttentionKernel kernel : kernels) {
    const auto out = chunkedAttention(q, k, v, massBias(torch::rand({70}) + 0.05), 0.25, {kernel});
    EXPECT_TRUE(torch::isnan(out[1][7]).all().item<bool>()) << nameOf(kernel);
    EXPECT_EQ(torch::isfinite(out).sum().item<int64_t>(), out.numel() - 16) << nameOf(kernel);
  }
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
  EXPECT_THROW(chunkedAttention(q, k, v, torch::zeros({5}), 1.0, {AttentionKernel::kFused, -1, 4}), c10::Error);
  try {
    chunkedAttention(q, k, v, torch::tensor({0.0f, 0.0f, -INFINITY, 0.0f, 0.0f}), 1.0);
    FAIL();
  } catch (const c10::Error& e) {
    EXPECT_NE(std::string(e.what()).find("bias must be finite"), std::string::npos) << e.what();
  }
  EXPECT_THROW(massBias(-torch::ones({3})), c10::Error);
}

}  // namespace
}  // namespace meshattn::nn
