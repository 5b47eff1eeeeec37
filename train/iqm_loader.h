// Inter-Quake Model (IQM v2) skinned meshes and their recorded animations.
//
// Reads every mesh of the file into one surface (welded by position), the joints' base pose (the
// bind pose, T * R * S per joint, composed down the hierarchy) and BLENDINDEXES/BLENDWEIGHTS
// (ubyte4). Faces are oriented outward (IQM files differ in winding; the signed volume decides).
// Animation frames are decoded from their quantised channels into per-joint local transforms and
// converted to pose vectors of SkinnedCharacter's model (the rotation of each joint relative to
// its bind-local frame), so recorded motion serves as real test poses. Weighted joints driven by
// IK helpers (mrfixit's hands hang off ArmIK targets) are re-attached to the nearest FK joint, so
// that a rotation-only pose can drive them.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "absl/status/statusor.h"
#include "train/skinned_character.h"

namespace meshattn::train {

struct IqmAnimation {
  std::string name;
  double framerate = 0;
  // frames x joints local transforms (joints in the character's order), exactly as recorded.
  std::vector<std::vector<Eigen::Matrix4d>> local;
};

struct IqmCharacter {
  SkinnedCharacter character;
  std::vector<IqmAnimation> animations;
};

absl::StatusOr<IqmCharacter> loadIqmCharacter(const std::string& path);
absl::StatusOr<IqmCharacter> iqmCharacterFromBytes(std::string_view bytes, const std::string& name);

// The pose of frame `frame`: joint j's rotation relative to its bind-local frame, the nearest
// rotation to L_j^-1 A_j (translations and scales of the recording are dropped).
Pose framePose(const SkinnedCharacter& c, const IqmAnimation& animation, int frame);

// LBS with the recorded local transforms themselves (the reference framePose approximates).
geometry::Vertices frameVertices(const SkinnedCharacter& c, const IqmAnimation& animation, int frame);

}  // namespace meshattn::train
