// meshattn-bench: performance benchmarks that print JSON, one line per case.
//   meshattn-bench operators MESH... [--k 128] [--json]
//   meshattn-bench attention --vertices N... [--channels 126] [--heads 1] [--json]
//   meshattn-bench models --mesh MESH... [--json]

#include <ATen/Parallel.h>

#include <iostream>
#include <string>
#include <vector>

#include "bench/attention_benchmark.h"
#include "bench/models_benchmark.h"
#include "bench/operators_benchmark.h"
#include "worker/runtime/process_setup.h"

int main(int argc, char** argv) {
  if (argc < 2) {
    std::cerr << "usage: meshattn-bench operators MESH... [--k 128] [--json]\n";
    return 2;
  }
  const int threads = meshattn::runtime::configureProcess();
  at::set_num_threads(threads);  // LibTorch takes the same budget
  const std::string command = argv[1];
  const std::vector<std::string> args(argv + 2, argv + argc);
  if (command == "operators") return meshattn::bench::runOperatorsBenchmark(args);
  if (command == "attention") return meshattn::bench::runAttentionBenchmark(args);
  if (command == "models") return meshattn::bench::runModelsBenchmark(args);
  std::cerr << "meshattn-bench: unknown benchmark '" << command << "' (operators, attention, models)\n";
  return 2;
}
