// Exact nearest neighbours in feature space, for dense correspondence.
//
// For every query row the closest reference row in Euclidean distance, by blocked GEMMs
// (|q|^2 + |r|^2 - 2 q.r over tiles of queries). A tile's distance block is tile x #reference
// float32, so the tile is sized from a byte budget: the search's memory stays bounded at any
// #reference (2048 rows of a million references would be 8 GB), and every tile is a check point.
#pragma once

#include <torch/types.h>

#include <cstdint>

#include "worker/geometry/progress.h"

namespace meshattn::tasks {

struct NearestNeighbors {
  torch::Tensor index;     // [Q] int64, row of `reference`
  torch::Tensor distance;  // [Q] float32
};

struct NearestNeighborOptions {
  int64_t max_query_tile = 2048;            // query rows per GEMM at most
  int64_t tile_bytes = int64_t{256} << 20;  // the distance block's budget: fewer rows for large #reference
};

// The query rows per tile for `references` reference rows (at least 1).
int64_t queryTile(int64_t references, const NearestNeighborOptions& options = {});
// Peak bytes of a search beyond its inputs and outputs (the distance block and its min).
int64_t nearestNeighborScratchBytes(int64_t references, const NearestNeighborOptions& options = {});

// query: [Q, C], reference: [R, C] float32 (R >= 1). `progress` is checked at every tile
// (stage "search"); cancellation throws from there as at every check point.
NearestNeighbors nearestNeighbors(const torch::Tensor& query, const torch::Tensor& reference,
                                  const NearestNeighborOptions& options = {}, const geometry::Progress& progress = {});

// Each row divided by its length (rows of length 0 stay 0).
torch::Tensor normalizeRows(const torch::Tensor& x);

}  // namespace meshattn::tasks
