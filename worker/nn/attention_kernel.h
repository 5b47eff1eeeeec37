// Memory-efficient attention with an additive per-key bias, forward and backward.
//
//   out_i = sum_j softmax_j(<q_i, k_j> * scale + bias_j) v_j
//
// With bias_j = log(m_j + 1e-8) (the lumped vertex mass) this is the mass-weighted attention of
// the paper: sum_j m_j exp(s_ij) v_j / sum_j m_j exp(s_ij), a quadrature of a surface integral.
//
// Forward: query tiles run in parallel; each streams over key tiles with the online-softmax
// recurrence (running row max and sum), so memory is O(#threads x tile_q x tile_k), never N x N.
// Backward: a custom autograd function recomputes the tiles from the saved per-row log-sum-exp
// (the FlashAttention recurrence); dK and dV accumulate in one buffer per thread, so training
// memory is linear in N too. The bias is a constant (no gradient).
//
// Two kernels compute it. The fused one (fused_attention.h) runs every head of a query tile
// together and exponentiates with a vectorised polynomial in place; its tile products run in
// AVX-512 registers (register_tile_attention.h) or through oneDNN's sgemm; it is float32 only.
// The reference expresses the same recurrence in torch ops, one head at a time; it takes float32
// or float64 and is the oracle the fused kernel is tested and benchmarked against.
//
// Shapes: q [H, Nq, D], k [H, Nk, D], v [H, Nk, Dv], bias [Nk] (finite); returns [H, Nq, Dv].
// CPU; any strides (views of a row-major [N, H x D] projection are read in place by the fused
// kernel, whose result is an [H, Nq, Dv] view of a row-major [Nq, H x Dv] tensor).
#pragma once

#include <torch/types.h>

namespace meshattn::nn {

enum class AttentionKernel {
  kFused,           // every head of a query tile together, vectorised exp (float32): register tiles
                    // on AVX-512 CPUs for heads of at most 16 channels (where they are faster), else
                    // sgemm tiles
  kFusedRegisters,  // the fused kernel with register tiles at any head width (AVX-512 CPUs only)
  kFusedSgemm,      // the fused kernel with sgemm tiles on every CPU (its portable path)
  kReference,       // the recurrence in torch ops, head by head (float32 or float64)
};

struct AttentionOptions {
  AttentionKernel kernel = AttentionKernel::kFused;  // float64 inputs always take the reference
  int64_t query_tile = 0;  // rows of a query tile (the unit of parallel work); 0: 128 fused, 1024 reference
  int64_t key_tile = 0;    // columns of a key tile; 0: 256 fused, 4096 reference (register tiles round
                           // both up to their register blocks: 8 rows, 64 keys)
};

// Differentiable in q, k and v.
torch::Tensor chunkedAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                               const torch::Tensor& bias, double scale, const AttentionOptions& options = {});

// Which code chunkedAttention runs under these options for heads of d (query and key) and dv
// (value) channels of this dtype: "registers", "sgemm" (the fused kernel's tiles) or "reference".
const char* attentionTiles(const AttentionOptions& options, torch::ScalarType dtype, int64_t d, int64_t dv);

// The same formula materialising the [H, Nq, Nk] scores: the reference for tests and small N.
torch::Tensor denseAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                             const torch::Tensor& bias, double scale);

// log(mass + 1e-8): the bias that turns softmax attention into mass-weighted attention. [N].
torch::Tensor massBias(const torch::Tensor& mass);

}  // namespace meshattn::nn
