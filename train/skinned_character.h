// SkinnedCharacter: a mesh with a joint hierarchy and linear-blend-skinning weights, posed by a
// pose vector of per-joint axis-angle rotations (the role of SMPL's theta).
//
// Joints are ordered parents first. The bind pose is the mesh as stored: bind-pose global joint
// transforms are the inverses of the inverse bind matrices (not the nodes' TRS), so LBS with the
// zero pose returns the rest mesh exactly. Posing rotates each joint about its own origin in its
// bind-pose local frame:
//   G_j(theta) = G_parent(theta) * L_j * R(theta_j),   L_j = B_parent^-1 * B_j,
//   v'_i = sum_j w_ij * G_j(theta) * B_j^-1 * v_i.
#pragma once

#include <Eigen/Geometry>
#include <Eigen/SparseCore>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "worker/geometry/surface_mesh.h"

namespace meshattn::train {

struct Joint {
  std::string name;
  int parent = -1;                // index into joints, -1 for a root
  Eigen::Matrix4d bind_global;    // B_j: bind-pose joint-to-mesh transform
  double limit_radians = 1.5708;  // largest rotation angle a pose may give this joint
};

struct SkinnedCharacter {
  std::string name;
  geometry::SurfaceMesh rest;  // V: #V x 3, F: #F x 3, the bind pose (welded)
  std::vector<Joint> joints;   // parents before children
  // #V x #J skinning weights, each row non-negative and summing to 1.
  Eigen::SparseMatrix<double, Eigen::RowMajor> weights;

  int numJoints() const { return int(joints.size()); }
  int poseLength() const { return 3 * numJoints(); }
  int jointIndex(const std::string& name) const;  // -1 if absent
};

// Pose: #J x 3 axis-angle values (row j: joint j's rotation vector in its bind-local frame).
using Pose = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;

// Each joint's rotation clamped to its limit (angle beyond the limit scaled back onto it).
Pose clampToLimits(const SkinnedCharacter& c, const Pose& pose);

// Posed joint transforms G_j(theta) (#J of them).
std::vector<Eigen::Matrix4d> posedJointTransforms(const SkinnedCharacter& c, const Pose& pose);

// LBS vertex positions for a pose (clamped to the limits first). INVALID_ARGUMENT for a pose of
// the wrong shape or with non-finite values.
absl::StatusOr<geometry::Vertices> poseVertices(const SkinnedCharacter& c, const Pose& pose);

// Checks the invariants above (order, weights, finite transforms); INVALID_ARGUMENT names the
// first violation.
absl::Status validateCharacter(const SkinnedCharacter& c);

// The character reduced to its largest connected piece (most faces; ties to the piece of the
// lowest vertex), with its skinning weights: PoissonNet needs one component, and a character
// modelled in pieces (Frankie's body, tail and eyes) is learned on its body. A one-piece
// character is returned unchanged.
SkinnedCharacter largestPiece(const SkinnedCharacter& c);

// Rodrigues: the rotation matrix of an axis-angle vector.
Eigen::Matrix3d axisAngleMatrix(const Eigen::Vector3d& rotation_vector);

}  // namespace meshattn::train
