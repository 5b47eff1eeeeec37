#include "train/skinned_character.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "worker/geometry/connected_components.h"

namespace meshattn::train {

int SkinnedCharacter::jointIndex(const std::string& n) const {
  for (int j = 0; j < numJoints(); ++j) {
    if (joints[j].name == n) return j;
  }
  return -1;
}

Eigen::Matrix3d axisAngleMatrix(const Eigen::Vector3d& r) {
  const double angle = r.norm();
  if (angle < 1e-12) return Eigen::Matrix3d::Identity();
  return Eigen::AngleAxisd(angle, r / angle).toRotationMatrix();
}

Pose clampToLimits(const SkinnedCharacter& c, const Pose& pose) {
  Pose out = pose;
  for (int j = 0; j < c.numJoints(); ++j) {
    const double angle = out.row(j).norm();
    if (angle > c.joints[j].limit_radians) out.row(j) *= c.joints[j].limit_radians / angle;
  }
  return out;
}

std::vector<Eigen::Matrix4d> posedJointTransforms(const SkinnedCharacter& c, const Pose& pose) {
  std::vector<Eigen::Matrix4d> G(c.joints.size());
  for (int j = 0; j < c.numJoints(); ++j) {
    const Joint& joint = c.joints[j];
    Eigen::Matrix4d R = Eigen::Matrix4d::Identity();
    R.topLeftCorner<3, 3>() = axisAngleMatrix(pose.row(j).transpose());
    if (joint.parent < 0) {
      G[j] = joint.bind_global * R;
    } else {
      const Eigen::Matrix4d local = c.joints[joint.parent].bind_global.inverse() * joint.bind_global;
      G[j] = G[joint.parent] * local * R;
    }
  }
  return G;
}

absl::StatusOr<geometry::Vertices> poseVertices(const SkinnedCharacter& c, const Pose& pose) {
  if (pose.rows() != c.numJoints()) {
    return absl::InvalidArgumentError(
        absl::StrCat("pose has ", pose.rows(), " joints; ", c.name, " has ", c.numJoints()));
  }
  if (!pose.allFinite()) return absl::InvalidArgumentError("pose has non-finite values");
  const std::vector<Eigen::Matrix4d> G = posedJointTransforms(c, clampToLimits(c, pose));
  std::vector<Eigen::Matrix4d> skin(G.size());
  for (size_t j = 0; j < G.size(); ++j) skin[j] = G[j] * c.joints[j].bind_global.inverse();
  geometry::Vertices V(c.rest.numVertices(), 3);
  for (int64_t i = 0; i < c.rest.numVertices(); ++i) {
    Eigen::Matrix4d blend = Eigen::Matrix4d::Zero();
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(c.weights, i); it; ++it) {
      blend += it.value() * skin[it.col()];
    }
    const Eigen::Vector4d p(c.rest.V(i, 0), c.rest.V(i, 1), c.rest.V(i, 2), 1.0);
    V.row(i) = (blend * p).head<3>().transpose();
  }
  return V;
}

absl::Status validateCharacter(const SkinnedCharacter& c) {
  if (c.joints.empty()) return absl::InvalidArgumentError(absl::StrCat(c.name, ": no joints"));
  for (int j = 0; j < c.numJoints(); ++j) {
    if (c.joints[j].parent >= j) {
      return absl::InvalidArgumentError(
          absl::StrCat(c.name, ": joint ", j, " (", c.joints[j].name, ") comes before its parent"));
    }
    if (!c.joints[j].bind_global.allFinite() || std::abs(c.joints[j].bind_global.determinant()) < 1e-12) {
      return absl::InvalidArgumentError(
          absl::StrCat(c.name, ": joint ", c.joints[j].name, " has a singular bind transform"));
    }
  }
  if (c.weights.rows() != c.rest.numVertices() || c.weights.cols() != c.numJoints()) {
    return absl::InvalidArgumentError(absl::StrCat(c.name, ": weights are ", c.weights.rows(), " x ", c.weights.cols(),
                                                   ", expected ", c.rest.numVertices(), " x ", c.numJoints()));
  }
  for (int64_t i = 0; i < c.weights.rows(); ++i) {
    double sum = 0;
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(c.weights, i); it; ++it) {
      if (!(it.value() >= 0))
        return absl::InvalidArgumentError(absl::StrCat(c.name, ": vertex ", i, " has a negative weight"));
      sum += it.value();
    }
    if (std::abs(sum - 1.0) > 1e-6) {
      return absl::InvalidArgumentError(absl::StrCat(c.name, ": weights of vertex ", i, " sum to ", sum));
    }
  }
  return absl::OkStatus();
}

SkinnedCharacter largestPiece(const SkinnedCharacter& c) {
  const geometry::VertexComponents pieces = geometry::vertexComponents(c.rest.F, c.rest.numVertices());
  if (pieces.count <= 1) return c;
  std::vector<int64_t> faces(size_t(pieces.count), 0);
  for (int64_t f = 0; f < c.rest.numFaces(); ++f) ++faces[size_t(pieces.label[size_t(c.rest.F(f, 0))])];
  const int32_t kept = int32_t(std::max_element(faces.begin(), faces.end()) - faces.begin());
  std::vector<int32_t> index(pieces.label.size(), -1);
  std::vector<int32_t> kept_vertices;
  for (size_t v = 0; v < pieces.label.size(); ++v) {
    if (pieces.label[v] != kept) continue;
    index[v] = int32_t(kept_vertices.size());
    kept_vertices.push_back(int32_t(v));
  }
  SkinnedCharacter out;
  out.name = c.name;
  out.joints = c.joints;
  out.rest.V.resize(Eigen::Index(kept_vertices.size()), 3);
  for (size_t i = 0; i < kept_vertices.size(); ++i) out.rest.V.row(Eigen::Index(i)) = c.rest.V.row(kept_vertices[i]);
  out.rest.F.resize(faces[size_t(kept)], 3);
  Eigen::Index row = 0;
  for (int64_t f = 0; f < c.rest.numFaces(); ++f) {
    if (pieces.label[size_t(c.rest.F(f, 0))] != kept) continue;
    for (int k = 0; k < 3; ++k) out.rest.F(row, k) = index[size_t(c.rest.F(f, k))];
    ++row;
  }
  out.weights.resize(Eigen::Index(kept_vertices.size()), c.weights.cols());
  std::vector<Eigen::Triplet<double>> entries;
  for (size_t i = 0; i < kept_vertices.size(); ++i) {
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(c.weights, kept_vertices[i]); it; ++it) {
      entries.emplace_back(Eigen::Index(i), it.col(), it.value());
    }
  }
  out.weights.setFromTriplets(entries.begin(), entries.end());
  return out;
}

}  // namespace meshattn::train
