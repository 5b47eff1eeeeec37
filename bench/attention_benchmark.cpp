#include "bench/attention_benchmark.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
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

// q, k and v as MassAttention makes them: [H, N, d] views of one row-major [N, 3W] projection.
struct Inputs {
  torch::Tensor qkv, q, k, v, bias;  // qkv: the leaf the gradient lands on
};

Inputs inputs(int64_t n, int64_t heads, int64_t d, bool grad) {
  const auto qkv = torch::randn({n, 3 * heads * d}).requires_grad_(grad);
  auto split = [&](int64_t i) {
    return qkv.narrow(1, i * heads * d, heads * d).view({n, heads, d}).permute({1, 0, 2});
  };
  return {qkv, split(0), split(1), split(2), nn::massBias(torch::rand({n}) / n)};
}

struct Timing {
  double forward = 0, forward_backward = 0, peak_mb = 0;
  torch::Tensor out, grad;  // of the forward+backward run (grad: of q, k, v together), to compare the kernels
};

// Best-of-2 forward with its peak memory above the inputs, then one forward+backward with the
// gradient of sum(out * w) for a fixed random w.
Timing timeKernel(const nn::AttentionOptions& kernel, int64_t n, int64_t heads, int64_t d) {
  Timing timing;
  const double scale = 1.0 / std::sqrt(double(d));
  {
    torch::manual_seed(7);
    const Inputs in = inputs(n, heads, d, false);
    torch::NoGradGuard no_grad;
    timing.forward = 1e30;
    for (int r = 0; r < 2; ++r) {
      PeakMemory memory;
      const auto t = Clock::now();
      {
        const auto out = nn::chunkedAttention(in.q, in.k, in.v, in.bias, scale, kernel);
        timing.forward = std::min(timing.forward, since(t));
      }
      timing.peak_mb = std::max(timing.peak_mb, memory.stopMegabytes());
    }
  }
  torch::manual_seed(7);
  const Inputs in = inputs(n, heads, d, true);
  const auto w = torch::randn({heads, n, d});
  const auto t = Clock::now();
  const auto out = nn::chunkedAttention(in.q, in.k, in.v, in.bias, scale, kernel);
  (out * w).sum().backward();
  timing.forward_backward = since(t);
  timing.out = out.detach();
  timing.grad = in.qkv.grad();
  return timing;
}

double relativeDifference(const torch::Tensor& a, const torch::Tensor& b) {
  return (a - b).abs().max().item<double>() / std::max(b.abs().max().item<double>(), 1e-30);
}

}  // namespace

int runAttentionBenchmark(const BenchOptions& options) {
  std::vector<int64_t> sizes = options.vertices;
  const int64_t channels = options.channels, heads = options.heads, dense_below = options.dense_below;
  if (sizes.empty() || heads < 1 || channels < 1 || channels % heads != 0) {
    std::cerr << "meshattn-bench attention: needs --vertices N..., and --channels a positive multiple of --heads\n";
    return 2;
  }
  const int64_t d = channels / heads;
  const double mm = mmGflops(d);
  std::sort(sizes.begin(), sizes.end());
  for (const int64_t n : sizes) {
    const Timing fused = timeKernel({nn::AttentionKernel::kFused, options.query_tile, options.key_tile}, n, heads, d);
    const Timing sgemm =
        timeKernel({nn::AttentionKernel::kFusedSgemm, options.query_tile, options.key_tile}, n, heads, d);
    const Timing reference = timeKernel({nn::AttentionKernel::kReference, 0, 0}, n, heads, d);
    double dense = -1;
    if (n <= dense_below) {
      torch::manual_seed(7);
      const Inputs in = inputs(n, heads, d, false);
      torch::NoGradGuard no_grad;
      const auto t = Clock::now();
      const auto out = nn::denseAttention(in.q, in.k, in.v, in.bias, 1.0 / std::sqrt(double(d)));
      dense = since(t);
    }
    const double gflops = 4.0 * n * n * channels / fused.forward / 1e9;  // QK^T and PV
    std::ostringstream out;
    out << "{\"vertices\":" << n << ",\"channels\":" << channels << ",\"heads\":" << heads
        << ",\"threads\":" << at::get_num_threads() << ",\"query_tile\":" << options.query_tile
        << ",\"key_tile\":" << options.key_tile << ",\"fused_tiles\":\""
        << nn::attentionTiles({nn::AttentionKernel::kFused}, torch::kFloat32, d, d)
        << "\",\"forward_seconds\":" << fused.forward << ",\"forward_backward_seconds\":" << fused.forward_backward
        << ",\"reference_forward_seconds\":" << reference.forward
        << ",\"reference_forward_backward_seconds\":" << reference.forward_backward
        << ",\"forward_speedup\":" << reference.forward / fused.forward
        << ",\"forward_backward_speedup\":" << reference.forward_backward / fused.forward_backward
        << ",\"sgemm_tiles_forward_seconds\":" << sgemm.forward
        << ",\"sgemm_tiles_forward_backward_seconds\":" << sgemm.forward_backward
        << ",\"sgemm_tiles_forward_speedup\":" << reference.forward / sgemm.forward
        << ",\"sgemm_tiles_forward_backward_speedup\":" << reference.forward_backward / sgemm.forward_backward
        << ",\"output_relative_difference\":" << relativeDifference(fused.out, reference.out)
        << ",\"sgemm_tiles_output_relative_difference\":" << relativeDifference(sgemm.out, reference.out)
        << ",\"gradient_relative_difference\":" << relativeDifference(fused.grad, reference.grad)
        << ",\"dense_forward_seconds\":" << dense << ",\"forward_gflops\":" << gflops << ",\"mm_gflops\":" << mm
        << ",\"forward_vs_mm\":" << gflops / mm << ",\"forward_peak_mb_above_inputs\":" << fused.peak_mb
        << ",\"reference_forward_peak_mb_above_inputs\":" << reference.peak_mb
        << ",\"dense_scores_mb\":" << 4.0 * n * n * heads / 1e6 << "}";
    std::cout << out.str() << std::endl;
  }
  return 0;
}

}  // namespace meshattn::bench
