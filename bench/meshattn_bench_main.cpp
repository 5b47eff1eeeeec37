// meshattn-bench: performance benchmarks that print JSON, one line per case.
//   meshattn-bench operators MESH... [--k 128] [--json]
#include <omp.h>

#include <iostream>
#include <string>
#include <thread>
#include <vector>

#include "bench/operators_benchmark.h"

int main(int argc, char** argv) {
  if (argc < 2) {
    std::cerr << "usage: meshattn-bench operators MESH... [--k 128] [--json]\n";
    return 2;
  }
  // One thread budget for OpenMP, OpenBLAS and CHOLMOD: the machine's cores.
  omp_set_num_threads(static_cast<int>(std::max(1u, std::thread::hardware_concurrency())));
  const std::string command = argv[1];
  const std::vector<std::string> args(argv + 2, argv + argc);
  if (command == "operators") return meshattn::bench::runOperatorsBenchmark(args);
  std::cerr << "meshattn-bench: unknown benchmark '" << command << "' (operators)\n";
  return 2;
}
