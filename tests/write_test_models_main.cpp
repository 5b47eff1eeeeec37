// meshattn-test-models DIR: writes the service fixture's small models (tests/service_fixture.h)
// for the script-driven client tests (Python, Node, load).
#include <gtest/gtest.h>

#include <iostream>
#include <optional>

#include "tests/service_fixture.h"
#include "tools/command_line.h"

int main(int argc, char** argv) {
  meshattn::tools::CommandLine cl("meshattn-test-models", "DIR",
                                  "Writes the service tests' small models with their cards into DIR.");
  if (std::optional<int> exit = cl.parseOrExit(argc, argv)) return *exit;
  if (cl.positional().size() != 1) {
    std::cerr << cl.usage();
    return 2;
  }
  meshattn::testing::writeTestModels(cl.positional()[0]);
  return ::testing::Test::HasFailure() ? 1 : 0;
}
