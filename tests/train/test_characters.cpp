#include "tests/train/test_characters.h"

#include "train/gltf_loader.h"

namespace meshattn::testing {

std::string characterPath(const std::string& relative) { return std::string(MESHATTN_CHARACTERS_DIR) + "/" + relative; }

const train::SkinnedCharacter& hand() {
  static const train::SkinnedCharacter c = *train::loadGlbCharacter(characterPath("hand/left.glb"));
  return c;
}

}  // namespace meshattn::testing
