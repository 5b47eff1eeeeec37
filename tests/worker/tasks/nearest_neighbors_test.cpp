#include "worker/tasks/nearest_neighbors.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace meshattn::tasks {
namespace {

TEST(NearestNeighbors, EqualsBruteForceAlsoWhenTheTileDoesNotDivide) {
  torch::manual_seed(1);
  const torch::Tensor q = torch::randn({103, 7}), r = torch::randn({57, 7});
  const NearestNeighbors nn = nearestNeighbors(q, r, /*query_tile=*/10);
  const torch::Tensor d = torch::cdist(q.to(torch::kFloat64), r.to(torch::kFloat64));
  auto [best, index] = d.min(1);
  EXPECT_TRUE(torch::equal(nn.index, index));
  EXPECT_TRUE(torch::allclose(nn.distance.to(torch::kFloat64), best, 1e-4, 1e-4));
}

TEST(NearestNeighbors, APermutedCopyIsMatchedExactly) {
  torch::manual_seed(2);
  const torch::Tensor r = normalizeRows(torch::randn({200, 16}));
  const torch::Tensor perm = torch::randperm(200);
  const NearestNeighbors nn = nearestNeighbors(r.index_select(0, perm), r);
  EXPECT_TRUE(torch::equal(nn.index, perm));
  EXPECT_LT(nn.distance.max().item<float>(), 1e-3);
}

TEST(NormalizeRows, UnitRowsAndZeroRowsStayZero) {
  torch::Tensor x = torch::tensor({{3.0f, 4.0f}, {0.0f, 0.0f}});
  const torch::Tensor n = normalizeRows(x);
  EXPECT_FLOAT_EQ(n[0][0].item<float>(), 0.6f);
  EXPECT_FLOAT_EQ(n[1][1].item<float>(), 0.0f);
}

}  // namespace
}  // namespace meshattn::tasks
