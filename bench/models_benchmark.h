// `meshattn-bench models --mesh MESH... [--json]`: inference time and peak memory of PoissonNet,
// PoissonNet+SA, PoissonNet+CA and DiffusionNet (4 blocks x 128, xyz in, 64 out; k = 128) per
// mesh, with the operators computed once and timed separately. MESH: a file or icosphere:S.
// DiffusionNet is also timed, interleaved in the same run, as its reference implementation computes
// it (bench/diffusionnet_reference.h), with the ratio and the outputs' largest relative difference.
// With --model NAME (repeatable; cards from --models, default models/): each named model with its
// trained weights and its serving inputs, beside its attention-less partner (the same config
// without SA and CA, freshly initialised; timings do not depend on the weights) in the same run,
// with the model/partner ratio.
#pragma once

#include "bench/bench_options.h"

namespace meshattn::bench {

int runModelsBenchmark(const BenchOptions& options);

}  // namespace meshattn::bench
