// `meshattn-bench attention --vertices N... [--channels 126] [--heads 1] [--json]`: chunked
// mass-weighted attention, forward and forward+backward, against a torch::mm of the same flop
// count in the same process (and the dense formula for small N).
#pragma once

#include "bench/bench_options.h"

namespace meshattn::bench {

int runAttentionBenchmark(const BenchOptions& options);

}  // namespace meshattn::bench
