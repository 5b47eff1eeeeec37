// Cotan Laplacian, positive semi-definite convention.
//
//   L: #V x #V, L_ij = -1/2 (cot a_ij + cot b_ij) for an edge ij, L_ii = -sum_j L_ij.
//   x^T L x = integral |grad x|^2 for the piecewise-linear x, so L 1 = 0 and L is PSD on any mesh
//   whose triangles are non-degenerate (it is a sum of per-face PSD matrices, manifold or not).
//   A boundary edge gets the one half-cotangent of its single face. The negative of libigl's
//   cotmatrix; the same as geometry-central's and potpourri3d's cotan_laplacian.
#pragma once

#include "worker/geometry/edge_lengths.h"
#include "worker/geometry/sparse_matrix.h"

namespace meshattn::geometry {

// Intrinsic: from the faces' edge lengths and cotangents (edge_lengths.h).
// F: #F x 3, cot: #F x 3 corner cotangents. Returns #V x #V.
SparseMatrix cotanLaplacian(const Faces& F, const EdgeLengths& cot, int64_t num_vertices);

// Convenience from positions (strict: a zero-area face throws).
SparseMatrix cotanLaplacian(const Vertices& V, const Faces& F);

}  // namespace meshattn::geometry
