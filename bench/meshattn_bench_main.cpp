// meshattn-bench: performance benchmarks that print JSON, one line per case.
//   meshattn-bench operators MESH... [--k 128] [--block B] [--json]
//   meshattn-bench attention --vertices N... [--channels 126] [--heads 1] [--query-tile 0] [--key-tile 0]
//       [--dense-below N] [--json]
//   meshattn-bench models --mesh MESH... [--sa-max-vertices 50000] [--model NAME... [--models DIR]] [--json]
//   meshattn-bench kernels MESH... [--k 128] [--sa-max-vertices 50000]
// Values after the first of --vertices or --mesh are taken as more of them.
#include <ATen/Parallel.h>

#include <iostream>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "bench/attention_benchmark.h"
#include "bench/kernels_benchmark.h"
#include "bench/models_benchmark.h"
#include "bench/operators_benchmark.h"
#include "tools/command_line.h"
#include "worker/runtime/process_setup.h"

int main(int argc, char** argv) {
  using namespace meshattn;
  bench::BenchOptions o;
  std::vector<std::string> vertices;
  tools::CommandLine cl("meshattn-bench", "operators|attention|models|kernels [options] [MESH... | N...]",
                        "Performance benchmarks with references measured in the same run.");
  cl.repeated("mesh", &o.meshes, "models: a mesh file or icosphere:S");
  cl.repeated("model", &o.models, "models: a bundled model by name, beside its attention-less partner");
  cl.option("models", &o.models_folder, "models: the cards folder of --model");
  cl.repeated("vertices", &vertices, "attention: a problem size");
  cl.option("k", &o.k, "operators, kernels: eigenpairs");
  cl.option("block", &o.block, "operators: Lanczos block width (0: the solver's default)");
  cl.option("channels", &o.channels, "attention: channels of all heads");
  cl.option("heads", &o.heads, "attention: heads");
  cl.option("query-tile", &o.query_tile, "attention: rows of a query tile (0: each kernel's default)");
  cl.option("key-tile", &o.key_tile, "attention: columns of a key tile (0: each kernel's default)");
  cl.option("dense-below", &o.dense_below, "attention: check against the dense formula below this size");
  cl.option("sa-max-vertices", &o.sa_max_vertices, "models, kernels: skip SA above this many vertices");
  cl.flag("json", &o.json, "print JSON lines");
  if (std::optional<int> exit = cl.parseOrExit(argc, argv)) return *exit;
  std::vector<std::string> rest = cl.positional();
  const std::string command = rest.empty() ? "" : rest.front();
  if (!rest.empty()) rest.erase(rest.begin());
  vertices.insert(vertices.end(), rest.begin(), rest.end());
  for (const std::string& v : command == "attention" ? vertices : std::vector<std::string>{}) {
    if (!absl::SimpleAtoi(v, &o.vertices.emplace_back())) {
      std::cerr << "meshattn-bench: --vertices: \"" << v << "\" is not an integer\n";
      return 2;
    }
  }
  if (command != "attention") o.meshes.insert(o.meshes.end(), rest.begin(), rest.end());
  at::set_num_threads(runtime::configureProcess());  // LibTorch takes the same budget
  if (command == "operators") return bench::runOperatorsBenchmark(o);
  if (command == "attention") return bench::runAttentionBenchmark(o);
  if (command == "models") return bench::runModelsBenchmark(o);
  if (command == "kernels") return bench::runKernelsBenchmark(o);
  std::cerr << "meshattn-bench: unknown benchmark \"" << command << "\" (operators, attention, models, kernels)\n"
            << cl.usage();
  return 2;
}
