#include "train/shape_variation.h"

#include <cmath>

namespace meshattn::train {

Pose randomPose(const SkinnedCharacter& c, std::mt19937_64& rng, const PoseSamplerOptions& o) {
  std::normal_distribution<double> gauss;
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  Pose pose = Pose::Zero(c.numJoints(), 3);
  for (int j = 0; j < c.numJoints(); ++j) {
    if (c.joints[size_t(j)].parent < 0 && !o.rotate_root) continue;
    Eigen::Vector3d axis(gauss(rng), gauss(rng), gauss(rng));
    axis /= std::max(axis.norm(), 1e-12);
    const double high = std::min(o.max_angle_radians, c.joints[size_t(j)].limit_radians);
    const double low = std::min(o.min_angle_radians, high);
    const double angle = low + unit(rng) * (high - low);
    pose.row(j) = (angle * axis).transpose();
  }
  return pose;
}

ShapeVariation identityShape(const SkinnedCharacter& c) {
  ShapeVariation s;
  s.bone_length.assign(size_t(c.numJoints()), 1.0);
  s.thickness.assign(size_t(c.numJoints()), 1.0);
  return s;
}

ShapeVariation randomShape(const SkinnedCharacter& c, std::mt19937_64& rng, const ShapeSamplerOptions& o) {
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  ShapeVariation s = identityShape(c);
  for (int j = 0; j < c.numJoints(); ++j) {
    s.bone_length[size_t(j)] = 1.0 + o.bone_length * unit(rng);
    s.thickness[size_t(j)] = 1.0 + o.thickness * unit(rng);
  }
  for (int k = 0; k < 3; ++k) s.anisotropic[k] = 1.0 + o.anisotropic * unit(rng);
  return s;
}

SkinnedCharacter applyShape(const SkinnedCharacter& c, const ShapeVariation& s) {
  SkinnedCharacter out = c;
  const int nj = c.numJoints();
  auto origin = [](const Eigen::Matrix4d& m) { return Eigen::Vector3d(m.block<3, 1>(0, 3)); };
  // Bone lengths: each joint's origin moves with its parent's, plus its scaled offset.
  std::vector<Eigen::Vector3d> moved(static_cast<size_t>(nj));
  for (int j = 0; j < nj; ++j) {
    const int p = c.joints[size_t(j)].parent;
    const Eigen::Vector3d o = origin(c.joints[size_t(j)].bind_global);
    moved[size_t(j)] = p < 0 ? o
                             : Eigen::Vector3d(moved[size_t(p)] + s.bone_length[size_t(j)] *
                                                                      (o - origin(c.joints[size_t(p)].bind_global)));
  }
  // Each bone's axis: from its joint towards its first child (or from its parent for leaves).
  std::vector<Eigen::Vector3d> axis(static_cast<size_t>(nj), Eigen::Vector3d::Zero());
  for (int j = 0; j < nj; ++j) {
    const int p = c.joints[size_t(j)].parent;
    if (p >= 0 && axis[size_t(p)].isZero())
      axis[size_t(p)] = origin(c.joints[size_t(j)].bind_global) - origin(c.joints[size_t(p)].bind_global);
  }
  for (int j = 0; j < nj; ++j) {
    const int p = c.joints[size_t(j)].parent;
    if (axis[size_t(j)].isZero() && p >= 0)
      axis[size_t(j)] = origin(c.joints[size_t(j)].bind_global) - origin(c.joints[size_t(p)].bind_global);
    if (axis[size_t(j)].norm() > 1e-12) axis[size_t(j)].normalize();
  }
  const Eigen::Matrix3d A = s.anisotropic.asDiagonal();
  for (int64_t i = 0; i < c.rest.numVertices(); ++i) {
    const Eigen::Vector3d v = c.rest.V.row(i).transpose();
    Eigen::Vector3d shift = Eigen::Vector3d::Zero();
    int dominant = 0;
    double best = -1;
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(c.weights, i); it; ++it) {
      const int j = int(it.col());
      shift += it.value() * (moved[size_t(j)] - origin(c.joints[size_t(j)].bind_global));
      if (it.value() > best) best = it.value(), dominant = j;
    }
    // Thickness: the part of (v - joint origin) across the dominant bone's axis is scaled.
    const Eigen::Vector3d r = v - origin(c.joints[size_t(dominant)].bind_global);
    const Eigen::Vector3d& a = axis[size_t(dominant)];
    const Eigen::Vector3d across = a.isZero() ? Eigen::Vector3d::Zero() : Eigen::Vector3d(r - a.dot(r) * a);
    const Eigen::Vector3d varied = v + shift + (s.thickness[size_t(dominant)] - 1.0) * across;
    out.rest.V.row(i) = (A * varied).transpose();
  }
  for (int j = 0; j < nj; ++j) {
    Eigen::Matrix4d& b = out.joints[size_t(j)].bind_global;
    b.block<3, 1>(0, 3) = A * moved[size_t(j)];
    b.topLeftCorner<3, 3>() = A * c.joints[size_t(j)].bind_global.topLeftCorner<3, 3>();
  }
  return out;
}

}  // namespace meshattn::train
