// Shared fixture of the data tests: the skinned characters scripts/fetch-data puts in
// data/characters, loaded once per test binary.
#pragma once

#include <string>

#include "train/skinned_character.h"

namespace meshattn::testing {

// The WebXR generic left hand (25 joints, 1,159 welded vertices).
const train::SkinnedCharacter& hand();
// data/characters/<relative>.
std::string characterPath(const std::string& relative);

}  // namespace meshattn::testing
