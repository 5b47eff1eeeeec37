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
// Shapes: q [H, Nq, D], k [H, Nk, D], v [H, Nk, Dv], bias [Nk]; returns [H, Nq, Dv]. float32 or
// float64, CPU, contiguous.
#pragma once

#include <torch/types.h>

namespace meshattn::nn {

struct AttentionTiles {
  int64_t query = 1024;  // rows of a query tile (the unit of parallel work)
  int64_t key = 4096;    // columns of a key tile
};

// Differentiable in q, k and v.
torch::Tensor chunkedAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                               const torch::Tensor& bias, double scale, const AttentionTiles& tiles = {});

// The same formula materialising the [H, Nq, Nk] scores: the reference for tests and small N.
torch::Tensor denseAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                             const torch::Tensor& bias, double scale);

// log(mass + 1e-8): the bias that turns softmax attention into mass-weighted attention. [N].
torch::Tensor massBias(const torch::Tensor& mass);

}  // namespace meshattn::nn
