// BenchOptions: the settings of every meshattn-bench benchmark, parsed once by its main.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace meshattn::bench {

struct BenchOptions {
  std::vector<std::string> meshes;       // operators, models: mesh files or icosphere:S
  std::vector<int64_t> vertices;         // attention: problem sizes
  int k = 128;                           // operators: eigenpairs
  int block = 0;                         // operators: Lanczos block width (0: the solver's default)
  int64_t channels = 126;                // attention: channels of all heads together
  int64_t heads = 1;                     // attention
  int64_t query_tile = 0;                // attention: fused kernel's query tile (0: its default)
  int64_t key_tile = 0;                  // attention: fused kernel's key tile (0: its default)
  int64_t dense_below = 8192;            // attention: the dense formula is checked below this many vertices
  int64_t sa_max_vertices = 50000;       // models: SA (quadratic) skipped above this many vertices
  std::vector<std::string> models;       // models: bundled models by name instead of the fixed variants
  std::string models_folder = "models";  // models: where --model's cards are
  bool json = false;                     // one JSON object per line instead of text
};

}  // namespace meshattn::bench
