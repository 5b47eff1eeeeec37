#include "worker/tasks/nearest_neighbors.h"

#include <torch/torch.h>

namespace meshattn::tasks {

NearestNeighbors nearestNeighbors(const torch::Tensor& query, const torch::Tensor& reference, int64_t query_tile) {
  TORCH_CHECK(query.dim() == 2 && reference.dim() == 2 && query.size(1) == reference.size(1),
              "nearestNeighbors: query [Q, C] and reference [R, C] must have the same C");
  TORCH_CHECK(reference.size(0) > 0, "nearestNeighbors: empty reference");
  const torch::Tensor q = query.to(torch::kFloat32).contiguous();
  const torch::Tensor r = reference.to(torch::kFloat32).contiguous();
  const torch::Tensor r2 = r.pow(2).sum(1);  // [R]
  const int64_t n = q.size(0);
  NearestNeighbors out{torch::empty({n}, torch::kInt64), torch::empty({n}, torch::kFloat32)};
  for (int64_t begin = 0; begin < n; begin += query_tile) {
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
