// Wall-clock timing for the benchmarks.
#pragma once

#include <chrono>

namespace meshattn::bench {

using Clock = std::chrono::steady_clock;

// Seconds elapsed since `start`.
inline double since(Clock::time_point start) { return std::chrono::duration<double>(Clock::now() - start).count(); }

}  // namespace meshattn::bench
