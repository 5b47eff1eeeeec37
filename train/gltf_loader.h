// glTF 2.0 binary (GLB) skinned meshes: the first mesh's first triangle primitive and the skin
// that deforms it (joints, inverse bind matrices, JOINTS_0 / WEIGHTS_0).
//
// Vertices split only by UV seams are welded (the WebXR hand stores 1,360 vertices for 1,159
// positions); a welded vertex keeps the weights of its first copy. Weights are normalised; a
// vertex without weight is bound to the joint whose bind-pose origin is nearest. Joints are
// reordered parents first. A skin whose joint nodes have no hierarchy (the WebXR hand stores all
// 25 joints flat under its armature) gets the WebXR Hand Input hierarchy from the joint names.
// Every error names the file and the element.
#pragma once

#include <string>
#include <string_view>

#include "absl/status/statusor.h"
#include "train/skinned_character.h"

namespace meshattn::train {

absl::StatusOr<SkinnedCharacter> loadGlbCharacter(const std::string& path);
absl::StatusOr<SkinnedCharacter> glbCharacterFromBytes(std::string_view bytes, const std::string& name);

}  // namespace meshattn::train
