// Exact nearest neighbours in feature space, for dense correspondence.
//
// For every query row the closest reference row in Euclidean distance, by blocked GEMMs
// (|q|^2 + |r|^2 - 2 q.r over tiles of queries), so memory is O(tile x #reference).
#pragma once

#include <torch/types.h>

namespace meshattn::tasks {

struct NearestNeighbors {
  torch::Tensor index;     // [Q] int64, row of `reference`
  torch::Tensor distance;  // [Q] float32
};

// query: [Q, C], reference: [R, C] float32 (R >= 1). `query_tile` rows per GEMM.
NearestNeighbors nearestNeighbors(const torch::Tensor& query, const torch::Tensor& reference,
                                  int64_t query_tile = 2048);

// Each row divided by its length (rows of length 0 stay 0).
torch::Tensor normalizeRows(const torch::Tensor& x);

}  // namespace meshattn::tasks
