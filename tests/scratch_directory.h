// Scratch folders for tests: fresh and empty, unique per process and call, under the system temp
// folder, and removed when the test process exits normally (a passing or failing run leaves
// nothing behind; a crashed one keeps its folders for a look).
#pragma once

#include <string>

namespace meshattn::testing {

// `name` goes into the folder's name: meshattn-NAME-PID-N.
std::string scratchDirectory(const std::string& name);

}  // namespace meshattn::testing
