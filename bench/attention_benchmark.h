// `meshattn-bench attention --vertices N... [--channels 126] [--heads 1] [--query-tile T] [--key-tile T]`:
// mass-weighted attention, forward and forward+backward, with the fused kernel and the reference
// kernel on the same inputs in the same process (speed-ups and the largest relative differences of
// the outputs and the gradients), a torch::mm of the tiles' shape for scale, and the dense formula
// for small N. The tile options set the fused kernel's tiles; the reference keeps its defaults.
#pragma once

#include "bench/bench_options.h"

namespace meshattn::bench {

int runAttentionBenchmark(const BenchOptions& options);

}  // namespace meshattn::bench
