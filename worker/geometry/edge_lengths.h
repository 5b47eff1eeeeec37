// Intrinsic edge lengths per face: the only input the intrinsic operators need.
//
// l: #F x 3 double, l(f, c) is the length of the edge of face f opposite its corner c, i.e. the
// edge from corner (c+1)%3 to corner (c+2)%3.
#pragma once

#include <Eigen/Core>

#include "worker/geometry/surface_mesh.h"

namespace meshattn::geometry {

using EdgeLengths = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

EdgeLengths faceEdgeLengths(const Vertices& V, const Faces& F);

// Triangle areas from edge lengths (Kahan's stable Heron formula); 0 where the lengths violate the
// triangle inequality. Returns #F.
Eigen::VectorXd faceAreas(const EdgeLengths& l);

// Cotangent of each corner's angle, cot(f, c) = (l_a^2 + l_b^2 - l_c^2) / (4 A_f). Faces with zero
// area throw GeometryError(kDegenerate) naming the face. Returns #F x 3.
EdgeLengths cornerCotangents(const EdgeLengths& l, const Eigen::VectorXd& areas);

}  // namespace meshattn::geometry
