#include "worker/tasks/nearest_neighbors.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "worker/geometry/geometry_error.h"

namespace meshattn::tasks {
namespace {

TEST(NearestNeighbors, EqualsBruteForceAlsoWhenTheTileDoesNotDivide) {
  torch::manual_seed(1);
  const torch::Tensor q = torch::randn({103, 7}), r = torch::randn({57, 7});
  NearestNeighborOptions o;
  o.max_query_tile = 10;
  const NearestNeighbors nn = nearestNeighbors(q, r, o);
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

TEST(NearestNeighbors, TheTileShrinksToItsByteBudgetForManyReferences) {
  NearestNeighborOptions o;
  o.tile_bytes = 8 * 1000 * 3;  // three rows of a 1000-reference block (and its copy)
  EXPECT_EQ(queryTile(1000, o), 3);
  EXPECT_EQ(queryTile(1, o), 2048);                                       // capped by max_query_tile
  EXPECT_EQ(queryTile(int64_t{1} << 40, o), 1);                           // at least one row
  EXPECT_LE(nearestNeighborScratchBytes(1'000'000), int64_t{256} << 20);  // the default at a million
  torch::manual_seed(3);
  const torch::Tensor q = torch::randn({50, 5}), r = torch::randn({1000, 5});
  const torch::Tensor d = torch::cdist(q.to(torch::kFloat64), r.to(torch::kFloat64));
  EXPECT_TRUE(torch::equal(nearestNeighbors(q, r, o).index, std::get<1>(d.min(1))));
}

TEST(NearestNeighbors, EveryTileIsACheckPoint) {
  NearestNeighborOptions o;
  o.max_query_tile = 10;
  int checks = 0;
  geometry::Progress p;
  p.is_cancelled = [&] { return ++checks > 3; };
  const torch::Tensor q = torch::randn({100, 4}), r = torch::randn({20, 4});
  EXPECT_THROW(nearestNeighbors(q, r, o, p), geometry::GeometryError);
  EXPECT_EQ(checks, 4);
}

TEST(NormalizeRows, UnitRowsAndZeroRowsStayZero) {
  torch::Tensor x = torch::tensor({{3.0f, 4.0f}, {0.0f, 0.0f}});
  const torch::Tensor n = normalizeRows(x);
  EXPECT_FLOAT_EQ(n[0][0].item<float>(), 0.6f);
  EXPECT_FLOAT_EQ(n[1][1].item<float>(), 0.0f);
}

}  // namespace
}  // namespace meshattn::tasks
