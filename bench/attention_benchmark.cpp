#include "bench/attention_benchmark.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <fstream>
#include <iostream>
#include <sstream>

#include "bench/peak_memory.h"
#include "bench/stopwatch.h"
#include "worker/nn/attention_kernel.h"

namespace meshattn::bench {
namespace {

// Best-of-5 GFLOP/s of torch::mm on the attention tiles' shape, into a preallocated output (so
// that neither side pays for first-touch page faults).
double mmGflops(int64_t channels) {
  const auto a = torch::randn({2048, channels}), b = torch::randn({channels, 8192});
  auto c = torch::empty({2048, 8192});
  torch::mm_out(c, a, b);
  double best = 1e30;
  for (int r = 0; r < 5; ++r) {
    const auto t = Clock::now();
    torch::mm_out(c, a, b);
    best = std::min(best, since(t));
  }
  return 2.0 * 2048 * 8192 * channels / best / 1e9;
}

}  // namespace

int runAttentionBenchmark(const BenchOptions& options) {
  std::vector<int64_t> sizes = options.vertices;
  const int64_t channels = options.channels, heads = options.heads, dense_below = options.dense_below;
  const bool json = options.json;
  if (sizes.empty() || heads < 1 || channels < 1 || channels % heads != 0) {
    std::cerr << "meshattn-bench attention: needs --vertices N..., and --channels a positive multiple of --heads\n";
    return 2;
  }
  const double mm = mmGflops(channels / heads);
  std::sort(sizes.begin(), sizes.end());
  // Phase 1: forward passes, with their peak resident memory above the inputs.
  std::vector<double> forward_seconds(sizes.size()), forward_peak(sizes.size());
  for (size_t c = 0; c < sizes.size(); ++c) {
    const int64_t n = sizes[c], d = channels / heads;
    const auto q = torch::randn({heads, n, d}), k = torch::randn({heads, n, d}), v = torch::randn({heads, n, d});
    const auto bias = nn::massBias(torch::rand({n}) / n);
    torch::NoGradGuard no_grad;
    double best = 1e30, peak = 0;
    for (int r = 0; r < 2; ++r) {
      PeakMemory memory;
      const auto t = Clock::now();
      {
        const auto out = nn::chunkedAttention(q, k, v, bias, 1.0 / std::sqrt(double(d)));
        best = std::min(best, since(t));
      }
      peak = std::max(peak, memory.stopMegabytes());
    }
    forward_seconds[c] = best;
    forward_peak[c] = peak;
  }
  // Phase 2: forward+backward and the dense reference.
  for (size_t c = 0; c < sizes.size(); ++c) {
    const int64_t n = sizes[c], d = channels / heads;
    const auto q = torch::randn({heads, n, d}, torch::requires_grad()),
               k = torch::randn({heads, n, d}, torch::requires_grad()),
               v = torch::randn({heads, n, d}, torch::requires_grad());
    const auto bias = nn::massBias(torch::rand({n}) / n);
    const double scale = 1.0 / std::sqrt(double(d));
    auto t = Clock::now();
    nn::chunkedAttention(q, k, v, bias, scale).sum().backward();
    const double backward = since(t);
    double dense = -1;
    if (n <= dense_below) {
      torch::NoGradGuard no_grad;
      t = Clock::now();
      const auto out = nn::denseAttention(q, k, v, bias, scale);
      dense = since(t);
    }
    const double gflops = 4.0 * n * n * channels / forward_seconds[c] / 1e9;  // QK^T and PV
    std::ostringstream out;
    out << "{\"vertices\":" << n << ",\"channels\":" << channels << ",\"heads\":" << heads
        << ",\"threads\":" << at::get_num_threads() << ",\"forward_seconds\":" << forward_seconds[c]
        << ",\"forward_backward_seconds\":" << backward << ",\"dense_forward_seconds\":" << dense
        << ",\"forward_gflops\":" << gflops << ",\"mm_gflops\":" << mm << ",\"forward_vs_mm\":" << gflops / mm
        << ",\"forward_peak_mb_above_inputs\":" << forward_peak[c]
        << ",\"dense_scores_mb\":" << 4.0 * n * n * heads / 1e6 << "}";
    std::cout << out.str() << std::endl;
  }
  (void)json;  // every line is JSON already
  return 0;
}

}  // namespace meshattn::bench
