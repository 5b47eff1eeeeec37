// Random poses and shape variations of a skinned character: the pose vector plays SMPL's theta
// and the shape variation its beta.
//
// A shape variation scales each bone's length (the joint's offset from its parent), each bone's
// thickness (the distance of the vertices it dominates from its axis) and the whole character
// anisotropically. Applying one gives a new character whose bind pose is the varied rest mesh, so
// posing it works as before and vertex i still corresponds to vertex i of the template.
#pragma once

#include <random>
#include <vector>

#include "train/skinned_character.h"

namespace meshattn::train {

struct PoseSamplerOptions {
  double max_angle_radians = 0.5236;  // per joint (30 degrees), and never beyond the joint's limit
  double min_angle_radians = 0;       // angles uniform in [min, max]: min > 0 draws a band training never saw
  bool rotate_root = false;           // root joints stay in their bind orientation
};

// Each joint: a uniformly random axis and an angle uniform in [min angle, max angle].
Pose randomPose(const SkinnedCharacter& c, std::mt19937_64& rng, const PoseSamplerOptions& options = {});

struct ShapeVariation {
  std::vector<double> bone_length;  // per joint, 1 = unchanged
  std::vector<double> thickness;    // per joint, 1 = unchanged
  Eigen::Vector3d anisotropic = Eigen::Vector3d::Ones();
};

struct ShapeSamplerOptions {
  double bone_length = 0.15;  // each factor uniform in [1 - x, 1 + x]
  double thickness = 0.15;
  double anisotropic = 0.10;
};

ShapeVariation identityShape(const SkinnedCharacter& c);
ShapeVariation randomShape(const SkinnedCharacter& c, std::mt19937_64& rng, const ShapeSamplerOptions& options = {});

// The varied character (same connectivity, joints and weights; new rest mesh and bind transforms).
SkinnedCharacter applyShape(const SkinnedCharacter& c, const ShapeVariation& shape);

}  // namespace meshattn::train
