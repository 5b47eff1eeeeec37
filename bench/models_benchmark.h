// `meshattn-bench models --mesh MESH... [--json]`: inference time and peak memory of PoissonNet,
// PoissonNet+SA, PoissonNet+CA and DiffusionNet (4 blocks x 128, xyz in, 64 out; k = 128) per
// mesh, with the operators computed once and timed separately. MESH: a file or icosphere:S.
// DiffusionNet is also timed, interleaved in the same run, as its reference implementation computes
// it (bench/diffusionnet_reference.h), with the ratio and the outputs' largest relative difference.
#pragma once

#include "bench/bench_options.h"

namespace meshattn::bench {

int runModelsBenchmark(const BenchOptions& options);

}  // namespace meshattn::bench
