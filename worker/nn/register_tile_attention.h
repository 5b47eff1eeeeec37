// The fused attention kernel's tile products in AVX-512 registers, forward and backward.
//
// The sgemm-tile path (fused_attention.cpp) writes each (query tile, key tile) score block to
// memory, passes over it twice for the online softmax and once more in the product with V; at
// 8-32 channels a head those passes, not the multiply-adds, bound it. Here a block of query rows
// times 64 keys lives in registers from the scores to the product: per block and head
//   S = bias + (scale q) k^T            kRows x 64 scores in 16 zmm, k read as packed k^T
//   online softmax (running max, sum)   lanes.h's exponential on the registers
//   acc += P v                           P through a 1 KiB buffer, each entry broadcast once
// and the backward (FlashAttention's recurrence) keeps 8 rows x 16 keys of P and dS in registers:
//   dP = dO v^T,  dS = P (dP - delta),  dV^T += dO^T P,  dK^T += q^T dS,  dQ += dS k.
// Inputs are packed once per call (k^T and v^T in 64-key blocks, q scaled, padded rows and keys
// that contribute nothing), so any channel count and any N run the same code. Work is split by
// query tile; a tile's rows stream over key chunks of tile_k keys (rounded up to 64), which stay
// in the core's L1/L2 cache while every row group and head of the tile reads them.
//
// Only on CPUs with AVX-512 (x86-64-v4): `supported()` says; fused_attention.h falls back to its
// sgemm tiles elsewhere. Shapes and results as fused_attention.h.
#pragma once

#include "worker/nn/fused_attention.h"

namespace meshattn::nn::fused::registers {

// Whether this CPU runs the register-tile kernels.
bool supported();

Forward forward(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, const torch::Tensor& bias,
                float scale, int64_t tile_q, int64_t tile_k);

Gradients backward(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, const torch::Tensor& bias,
                   float scale, int64_t tile_q, int64_t tile_k, const torch::Tensor& out, const torch::Tensor& lse,
                   const torch::Tensor& dout);

}  // namespace meshattn::nn::fused::registers
