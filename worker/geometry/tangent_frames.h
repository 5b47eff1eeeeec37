// Per-vertex tangent frames in DiffusionNet's convention.
//
// The x axis is the world x axis projected onto the tangent plane (world y when |n . x| >= 0.9),
// y = n cross x. Frames are orthonormal and right-handed: (x, y, n).
#pragma once

#include <Eigen/Core>

#include "worker/geometry/surface_mesh.h"

namespace meshattn::geometry {

struct TangentFrames {
  Eigen::MatrixX3d normal;   // #V x 3
  Eigen::MatrixX3d basis_x;  // #V x 3
  Eigen::MatrixX3d basis_y;  // #V x 3
};

// normals: #V x 3 unit vectors (vertex_normals.h).
TangentFrames tangentFrames(const Eigen::MatrixX3d& normals);

}  // namespace meshattn::geometry
