// Vertex gradient operators in DiffusionNet's convention (1-ring least squares).
//
// For vertex i with 1-ring neighbours j, e_ij is the edge p_j - p_i in i's tangent frame (2-D).
// The gradient g_i minimises sum_j (e_ij . g - (f_j - f_i))^2 + 1e-5 |g|^2, so
// g_i = (E^T E + 1e-5 I)^-1 E^T (f_N - f_i).
//
//   grad_x, grad_y: #V x #V, the x and y components in each vertex's frame (tangent_frames.h).
#pragma once

#include "worker/geometry/sparse_matrix.h"
#include "worker/geometry/surface_mesh.h"
#include "worker/geometry/tangent_frames.h"

namespace meshattn::geometry {

struct VertexGradient {
  SparseMatrix grad_x;  // #V x #V
  SparseMatrix grad_y;  // #V x #V
};

struct VertexGradientOptions {
  double regularization = 1e-5;  // Tikhonov weight of the normal equations (DiffusionNet's)
};

// Computed in parallel over vertices (OpenMP).
VertexGradient vertexGradient(const Vertices& V, const Faces& F, const TangentFrames& frames,
                              const VertexGradientOptions& options = {});

}  // namespace meshattn::geometry
