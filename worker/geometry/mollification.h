// Intrinsic mollification of edge lengths (Sharp and Crane 2020, "A Laplacian for Nonmanifold
// Triangle Meshes", section 4.5).
//
// Adds one constant eps to every edge length so that every triangle satisfies the strict triangle
// inequality with margin delta = factor * mean edge length. Degenerate and needle triangles then
// have positive intrinsic area and finite cotangents; the metric changes by at most eps.
#pragma once

#include "worker/geometry/edge_lengths.h"

namespace meshattn::geometry {

struct MollificationOptions {
  double factor = 1e-5;  // delta relative to the mean edge length (the robust Laplacian's default)
};

struct MollifiedLengths {
  EdgeLengths lengths;   // #F x 3
  double epsilon = 0.0;  // what was added to every length (0 when the mesh needed nothing)
};

MollifiedLengths mollifyEdgeLengths(const EdgeLengths& l, const MollificationOptions& options = {});

}  // namespace meshattn::geometry
