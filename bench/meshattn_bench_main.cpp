// meshattn-bench: performance benchmarks that print JSON, one line per case.
//   meshattn-bench operators MESH... [--k 128] [--json]

#include <iostream>
#include <string>
#include <vector>

#include "bench/operators_benchmark.h"
#include "worker/runtime/process_setup.h"

int main(int argc, char** argv) {
  if (argc < 2) {
    std::cerr << "usage: meshattn-bench operators MESH... [--k 128] [--json]\n";
    return 2;
  }
  meshattn::runtime::configureProcess();
  const std::string command = argv[1];
  const std::vector<std::string> args(argv + 2, argv + argc);
  if (command == "operators") return meshattn::bench::runOperatorsBenchmark(args);
  std::cerr << "meshattn-bench: unknown benchmark '" << command << "' (operators)\n";
  return 2;
}
