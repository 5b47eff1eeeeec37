// meshattn-bench kernels: the fast kernels against the reference path (geometry/kernel_path.h)
// at every thread count from 1 to the machine's, in one run on the same inputs.
//
// For each mesh and thread count: the operator set (k eigenpairs), a one-chunk solve of 8
// right-hand sides (the shape of the eigensolver's blocks, solved by the elimination tree cut for
// that many threads), and the forwards of PoissonNet 4 x 128 with self-attention after its last
// block (4 heads; up to --sa-max-vertices) and of DiffusionNet 4 x 128, each on both paths: the
// seconds (best of a few), the reference/fast ratio, and the largest relative difference of the
// results. One JSON object per mesh and thread count with --json.
#pragma once

#include "bench/bench_options.h"

namespace meshattn::bench {

int runKernelsBenchmark(const BenchOptions& options);

}  // namespace meshattn::bench
