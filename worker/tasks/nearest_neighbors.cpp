#include "worker/tasks/nearest_neighbors.h"

#include <torch/torch.h>

#include <algorithm>

namespace meshattn::tasks {

int64_t queryTile(int64_t references, const NearestNeighborOptions& options) {
  const int64_t row_bytes = 2 * 4 * std::max<int64_t>(references, 1);  // the block and addmm's input copy
  return std::clamp<int64_t>(options.tile_bytes / row_bytes, 1, options.max_query_tile);
}

int64_t nearestNeighborScratchBytes(int64_t references, const NearestNeighborOptions& options) {
  return queryTile(references, options) * std::max<int64_t>(references, 1) * 2 * 4;
}

NearestNeighbors nearestNeighbors(const torch::Tensor& query, const torch::Tensor& reference,
                                  const NearestNeighborOptions& options, const geometry::Progress& progress) {
  TORCH_CHECK(query.dim() == 2 && reference.dim() == 2 && query.size(1) == reference.size(1),
              "nearestNeighbors: query [Q, C] and reference [R, C] must have the same C");
  TORCH_CHECK(reference.size(0) > 0, "nearestNeighbors: empty reference");
  const torch::Tensor q = query.to(torch::kFloat32).contiguous();
  const torch::Tensor r = reference.to(torch::kFloat32).contiguous();
  const torch::Tensor r2 = r.pow(2).sum(1);  // [R]
  const int64_t n = q.size(0);
  const int64_t query_tile = queryTile(r.size(0), options);
  NearestNeighbors out{torch::empty({n}, torch::kInt64), torch::empty({n}, torch::kFloat32)};
  for (int64_t begin = 0; begin < n; begin += query_tile) {
    progress.check("search", static_cast<double>(begin) / static_cast<double>(n));
    const int64_t len = std::min(query_tile, n - begin);
    const torch::Tensor qt = q.narrow(0, begin, len);
    // |q - r|^2 = |q|^2 + |r|^2 - 2 q.r; the row constant |q|^2 does not change the argmin.
    const torch::Tensor d = torch::addmm(r2.unsqueeze(0), qt, r.t(), /*beta=*/1, /*alpha=*/-2);
    auto [best, index] = d.min(1);
    out.index.narrow(0, begin, len).copy_(index);
    out.distance.narrow(0, begin, len).copy_((best + qt.pow(2).sum(1)).clamp_min(0).sqrt());
  }
  return out;
}

torch::Tensor normalizeRows(const torch::Tensor& x) {
  const torch::Tensor norm = x.norm(2, 1, /*keepdim=*/true);
  return torch::where(norm > 0, x / norm.clamp_min(1e-30), torch::zeros_like(x));
}

}  // namespace meshattn::tasks
