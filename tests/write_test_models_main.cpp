// meshattn-test-models DIR: writes the service fixture's small models (tests/service_fixture.h)
// for the script-driven client tests (Python, Node, load).
#include <gtest/gtest.h>

#include <iostream>

#include "tests/service_fixture.h"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: meshattn-test-models DIR\n";
    return 2;
  }
  meshattn::testing::writeTestModels(argv[1]);
  return ::testing::Test::HasFailure() ? 1 : 0;
}
