// `meshattn-bench operators MESH... [--k 128] [--json]`: times every operator stage per mesh and
// compares the sparse solve's flop rate with a dense GEMM run in the same process.
//
// MESH is a mesh file or `icosphere:S` (S subdivisions: 5 is 10,242 vertices, 6 is 40,962).
#pragma once

#include "bench/bench_options.h"

namespace meshattn::bench {

int runOperatorsBenchmark(const BenchOptions& options);

}  // namespace meshattn::bench
