// Intrinsic per-face gradient and divergence.
//
// Each face is laid out in its own 2-D frame from its edge lengths only: corner 0 at the origin,
// corner 1 on the +x axis, corner 2 above it (law of cosines). The frames of neighbouring faces are
// unrelated, which the networks handle by being equivariant to per-face rotations.
//
//   G: 2#F x #V, rows interleaved: row 2f is the x component of the gradient in face f, row 2f+1
//      its y component (PoissonNet's layout). Exact on functions linear on each face.
//   A2: 2#F, face areas repeated twice to match the interleaving.
//   D = G^T diag(A2): #V x 2#F, the weak divergence; D G = L (the cotan Laplacian) exactly.
#pragma once

#include <Eigen/Core>

#include "worker/geometry/edge_lengths.h"
#include "worker/geometry/sparse_matrix.h"

namespace meshattn::geometry {

// Positions of the three corners in each face's frame: #F x 6 (x0 y0 x1 y1 x2 y2), x0=y0=y1=0.
Eigen::Matrix<double, Eigen::Dynamic, 6, Eigen::RowMajor> faceFrameCorners(const EdgeLengths& l,
                                                                           const Eigen::VectorXd& areas);

// F: #F x 3, l: #F x 3 lengths, areas: #F (all > 0). Returns G, 2#F x #V.
SparseMatrix faceGradient(const Faces& F, const EdgeLengths& l, const Eigen::VectorXd& areas, int64_t num_vertices);

// areas: #F. Returns 2#F, each area twice.
Eigen::VectorXd interleavedAreas(const Eigen::VectorXd& areas);

// G: 2#F x #V, areas: #F. Returns D = G^T diag(A2), #V x 2#F.
SparseMatrix divergence(const SparseMatrix& G, const Eigen::VectorXd& areas);

}  // namespace meshattn::geometry
