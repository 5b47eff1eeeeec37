// The fused float32 kernel behind chunkedAttention (attention_kernel.h), forward and backward,
// with its tile products through oneDNN's sgemm: the path for every CPU and for heads of 32 or
// more channels (register_tile_attention.h holds the AVX-512 register tiles for narrow heads).
//
// Work is split by query tile; each work item runs every head of its tile, so a key tile is read
// from memory once for all heads and the [N, 3W] projection's per-head views need no copy. Per
// (query tile, key tile, head):
//   S = (scale q) k^T                                oneDNN sgemm into a per-thread tile
//   online softmax over S + bias (running max, sum)  lanes.h's vectorised exponential, in place
//   acc = alpha acc + P v                            oneDNN sgemm
// and the backward recomputes P = exp(S + bias - lse) per tile (the FlashAttention recurrence):
//   dV += P^T dO,  dS = P (dO v^T - delta),  dQ += scale dS k,  dK += scale dS^T q.
// The scratch of a thread is a few tiles: (2 tile_q x tile_k + heads x tile_q x (D + Dv + 2))
// floats, sized to stay in a core's L2 cache at the default tiles.
//
// Tensors are [H, N, D] float32 on the CPU with unit stride along D (any head and row strides:
// views of a row-major [N, H x D] tensor need no copy). Results are allocated row-major
// [N, H, D] and returned as [H, N, D] views of it.
#pragma once

#include <torch/types.h>

namespace meshattn::nn::fused {

// What a forward and a backward return; the reference kernel (attention_kernel.cpp) returns the same.
struct Forward {
  torch::Tensor out;  // [H, Nq, Dv]
  torch::Tensor lse;  // [H, Nq]: log sum_j exp(s_ij), for the backward
};

struct Gradients {
  torch::Tensor dq, dk, dv;  // shaped as q, k, v
};

// bias: [Nk] float32 contiguous, finite.
Forward forward(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, const torch::Tensor& bias,
                float scale, int64_t tile_q, int64_t tile_k);

Gradients backward(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, const torch::Tensor& bias,
                   float scale, int64_t tile_q, int64_t tile_k, const torch::Tensor& out, const torch::Tensor& lse,
                   const torch::Tensor& dout);

// Whether t can be read in place by the kernel (float32, CPU, unit stride along D).
bool readable(const torch::Tensor& t);

// What both tile paths (here and register_tile_attention.h) read and allocate with.
// An [H, N, D] float32 tensor as a pointer and its head and row strides (unit stride along D).
struct HeadView {
  float* data;
  int64_t head_stride, row_stride;
  float* row(int64_t h, int64_t i) const { return data + h * head_stride + i * row_stride; }
};
HeadView headViewOf(const torch::Tensor& t);

// Storage row-major [N, H, D], returned as the [H, N, D] view: zeros for accumulators, or
// uninitialised for a result written in full.
torch::Tensor headsLast(int64_t heads, int64_t rows, int64_t channels, bool zeroed);

}  // namespace meshattn::nn::fused
