// Vertex normals (extrinsic: they need positions).
//
//   N: #V x 3 unit vectors.
#pragma once

#include <Eigen/Core>

#include "worker/geometry/surface_mesh.h"

namespace meshattn::geometry {

enum class NormalWeighting {
  kUniform,  // sum of incident unit face normals (DiffusionNet's convention)
  kArea,     // sum of incident area-weighted face normals
};

// Faces with zero area contribute nothing. A vertex whose normal sums to zero (unreferenced, or
// cancelling faces) gets the unit normal of its largest incident face, or +z if it has none, so
// the result is always finite and unit length.
Eigen::MatrixX3d vertexNormals(const Vertices& V, const Faces& F,
                               NormalWeighting weighting = NormalWeighting::kUniform);

}  // namespace meshattn::geometry
