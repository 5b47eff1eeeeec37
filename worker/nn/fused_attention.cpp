#include "worker/nn/fused_attention.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "worker/nn/gemm.h"
#include "worker/nn/lanes.h"

namespace meshattn::nn::fused {
namespace {

using View = HeadView;

constexpr float kMinusInfinity = -std::numeric_limits<float>::infinity();

// One key tile of the online softmax for `rows` query rows. s [rows, cols] (row stride cols) holds
// (scale q) k^T. Adds the bias; raises each row's running max m, scaling its sum l and its
// accumulator row (dv floats, row stride dv) by e^{m_old - m_new}; leaves P = e^{s + bias - m} in s
// and adds its row sums to l.
__attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default"))) void softmaxTile(
    float* s, int64_t rows, int64_t cols, const float* bias, float* m, float* l, float* acc, int64_t dv) {
  const int64_t vector_end = cols - cols % kLanes;
  const Lanes zero{};
  for (int64_t r = 0; r < rows; ++r) {
    float* row = s + r * cols;
    Lanes lane_max = zero + kMinusInfinity;
    for (int64_t j = 0; j < vector_end; j += kLanes) {
      Lanes x, b;
      loadLanes(x, row + j);
      loadLanes(b, bias + j);
      x += b;
      storeLanes(row + j, x);
      lane_max = x > lane_max ? x : lane_max;
    }
    float row_max = laneMax(lane_max);
    for (int64_t j = vector_end; j < cols; ++j) {
      row[j] += bias[j];
      row_max = std::max(row_max, row[j]);
    }
    if (row_max > m[r]) {
      const float alpha = std::exp(m[r] - row_max);  // 0 on the first tile (m = -inf)
      l[r] *= alpha;
      for (int64_t c = 0; c < dv; ++c) acc[r * dv + c] *= alpha;
      m[r] = row_max;
    }
    const Lanes shift = zero + m[r];
    Lanes lane_sum = zero;
    for (int64_t j = 0; j < vector_end; j += kLanes) {
      Lanes x;
      loadLanes(x, row + j);
      x -= shift;
      expInPlace(x);
      storeLanes(row + j, x);
      lane_sum += x;
    }
    float sum = laneSum(lane_sum);
    for (int64_t j = vector_end; j < cols; ++j) {
      row[j] = std::exp(row[j] - m[r]);
      sum += row[j];
    }
    l[r] += sum;
  }
}

// P = e^{s + bias - lse} in place over s [rows, cols] (row stride cols); lse per row.
__attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default"))) void probabilityTile(
    float* s, int64_t rows, int64_t cols, const float* bias, const float* lse) {
  const int64_t vector_end = cols - cols % kLanes;
  const Lanes zero{};
  for (int64_t r = 0; r < rows; ++r) {
    float* row = s + r * cols;
    const Lanes shift = zero + lse[r];
    for (int64_t j = 0; j < vector_end; j += kLanes) {
      Lanes x, b;
      loadLanes(x, row + j);
      loadLanes(b, bias + j);
      x += b - shift;
      expInPlace(x);
      storeLanes(row + j, x);
    }
    for (int64_t j = vector_end; j < cols; ++j) row[j] = std::exp(row[j] + bias[j] - lse[r]);
  }
}

// dS = P (dP - delta) in place over dp [rows, cols]; p alike; delta per row.
__attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default"))) void scoreGradientTile(
    float* dp, const float* p, int64_t rows, int64_t cols, const float* delta) {
  const int64_t vector_end = cols - cols % kLanes;
  const Lanes zero{};
  for (int64_t r = 0; r < rows; ++r) {
    float* row = dp + r * cols;
    const float* prow = p + r * cols;
    const Lanes d = zero + delta[r];
    for (int64_t j = 0; j < vector_end; j += kLanes) {
      Lanes x, pj;
      loadLanes(x, row + j);
      loadLanes(pj, prow + j);
      x = pj * (x - d);
      storeLanes(row + j, x);
    }
    for (int64_t j = vector_end; j < cols; ++j) row[j] = prow[j] * (row[j] - delta[r]);
  }
}

// The tile's queries times scale, contiguous per head: qs [H, rows, D].
void scaledQueries(const View& q, int64_t heads, int64_t q0, int64_t rows, int64_t d, float scale, float* qs) {
  for (int64_t h = 0; h < heads; ++h) {
    for (int64_t r = 0; r < rows; ++r) {
      const float* src = q.row(h, q0 + r);
      float* dst = qs + (h * rows + r) * d;
      for (int64_t c = 0; c < d; ++c) dst[c] = scale * src[c];
    }
  }
}

struct Shape {
  int64_t heads, nq, nk, d, dv, tile_q, tile_k, q_tiles;
};

Shape shapeOf(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, int64_t tile_q, int64_t tile_k) {
  Shape s{q.size(0), q.size(1), k.size(1), q.size(2), v.size(2), std::max<int64_t>(1, tile_q), 0, 0};
  s.tile_k = std::min(std::max<int64_t>(1, tile_k), s.nk);
  s.q_tiles = (s.nq + s.tile_q - 1) / s.tile_q;
  return s;
}

}  // namespace

HeadView headViewOf(const torch::Tensor& t) { return {t.data_ptr<float>(), t.stride(0), t.stride(1)}; }

torch::Tensor headsLast(int64_t heads, int64_t rows, int64_t channels, bool zeroed) {
  const std::vector<int64_t> shape = {rows, heads, channels};
  return (zeroed ? torch::zeros(shape, torch::kFloat32) : torch::empty(shape, torch::kFloat32)).permute({1, 0, 2});
}

bool readable(const torch::Tensor& t) {
  return t.scalar_type() == torch::kFloat32 && t.device().is_cpu() && t.dim() == 3 && t.stride(2) == 1;
}

Forward forward(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, const torch::Tensor& bias,
                float scale, int64_t tile_q, int64_t tile_k) {
  const Shape n = shapeOf(q, k, v, tile_q, tile_k);
  torch::Tensor out = headsLast(n.heads, n.nq, n.dv, /*zeroed=*/false);
  torch::Tensor lse = torch::empty({n.heads, n.nq}, torch::kFloat32);
  const View Q = headViewOf(q), K = headViewOf(k), V = headViewOf(v), O = headViewOf(out);
  const float* b = bias.data_ptr<float>();
  float* lse_data = lse.data_ptr<float>();
  at::parallel_for(0, n.q_tiles, 1, [&](int64_t begin, int64_t end) {
    std::vector<float> s(n.tile_q * n.tile_k), qs(n.heads * n.tile_q * n.d), acc(n.heads * n.tile_q * n.dv),
        m(n.heads * n.tile_q), l(n.heads * n.tile_q);
    for (int64_t item = begin; item < end; ++item) {
      const int64_t q0 = item * n.tile_q, rows = std::min(n.tile_q, n.nq - q0);
      scaledQueries(Q, n.heads, q0, rows, n.d, scale, qs.data());
      std::fill(acc.begin(), acc.end(), 0.0f);
      std::fill(m.begin(), m.end(), kMinusInfinity);
      std::fill(l.begin(), l.end(), 0.0f);
      for (int64_t k0 = 0; k0 < n.nk; k0 += n.tile_k) {
        const int64_t cols = std::min(n.tile_k, n.nk - k0);
        for (int64_t h = 0; h < n.heads; ++h) {
          float* acc_h = acc.data() + h * n.tile_q * n.dv;
          sgemm('N', 'T', rows, cols, n.d, 1.0f, qs.data() + h * rows * n.d, n.d, K.row(h, k0), K.row_stride, 0.0f,
                s.data(), cols);
          softmaxTile(s.data(), rows, cols, b + k0, m.data() + h * n.tile_q, l.data() + h * n.tile_q, acc_h, n.dv);
          sgemm('N', 'N', rows, n.dv, cols, 1.0f, s.data(), cols, V.row(h, k0), V.row_stride, 1.0f, acc_h, n.dv);
        }
      }
      for (int64_t h = 0; h < n.heads; ++h) {
        for (int64_t r = 0; r < rows; ++r) {
          const float sum = l[h * n.tile_q + r], inverse = 1.0f / sum;
          const float* a = acc.data() + (h * n.tile_q + r) * n.dv;
          float* o = O.row(h, q0 + r);
          for (int64_t c = 0; c < n.dv; ++c) o[c] = a[c] * inverse;
          lse_data[h * n.nq + q0 + r] = m[h * n.tile_q + r] + std::log(sum);
        }
      }
    }
  });
  return {out, lse};
}

Gradients backward(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, const torch::Tensor& bias,
                   float scale, int64_t tile_q, int64_t tile_k, const torch::Tensor& out, const torch::Tensor& lse,
                   const torch::Tensor& dout) {
  const Shape n = shapeOf(q, k, v, tile_q, tile_k);
  const torch::Tensor dout_r = readable(dout) ? dout : dout.contiguous();
  torch::Tensor dq = headsLast(n.heads, n.nq, n.d, /*zeroed=*/true);
  // dK and dV: one accumulator per thread, summed at the end (linear memory, no races).
  const int threads = at::get_num_threads();
  std::vector<torch::Tensor> dk_parts(threads), dv_parts(threads);
  for (int t = 0; t < threads; ++t) {
    dk_parts[t] = headsLast(n.heads, n.nk, n.d, /*zeroed=*/true);
    dv_parts[t] = headsLast(n.heads, n.nk, n.dv, /*zeroed=*/true);
  }
  const View Q = headViewOf(q), K = headViewOf(k), V = headViewOf(v), O = headViewOf(out), dO = headViewOf(dout_r),
             dQ = headViewOf(dq);
  const float* b = bias.data_ptr<float>();
  const float* lse_data = lse.data_ptr<float>();
  at::parallel_for(0, n.q_tiles, 1, [&](int64_t begin, int64_t end) {
    const View dK = headViewOf(dk_parts[at::get_thread_num()]), dV = headViewOf(dv_parts[at::get_thread_num()]);
    std::vector<float> p(n.tile_q * n.tile_k), dp(n.tile_q * n.tile_k), qs(n.heads * n.tile_q * n.d),
        delta(n.heads * n.tile_q);
    for (int64_t item = begin; item < end; ++item) {
      const int64_t q0 = item * n.tile_q, rows = std::min(n.tile_q, n.nq - q0);
      scaledQueries(Q, n.heads, q0, rows, n.d, scale, qs.data());
      for (int64_t h = 0; h < n.heads; ++h) {
        for (int64_t r = 0; r < rows; ++r) {  // delta = rowsum(dO * O)
          const float *g = dO.row(h, q0 + r), *o = O.row(h, q0 + r);
          float sum = 0.0f;
          for (int64_t c = 0; c < n.dv; ++c) sum += g[c] * o[c];
          delta[h * n.tile_q + r] = sum;
        }
      }
      for (int64_t k0 = 0; k0 < n.nk; k0 += n.tile_k) {
        const int64_t cols = std::min(n.tile_k, n.nk - k0);
        for (int64_t h = 0; h < n.heads; ++h) {
          const float* qs_h = qs.data() + h * rows * n.d;
          sgemm('N', 'T', rows, cols, n.d, 1.0f, qs_h, n.d, K.row(h, k0), K.row_stride, 0.0f, p.data(), cols);
          probabilityTile(p.data(), rows, cols, b + k0, lse_data + h * n.nq + q0);
          sgemm('T', 'N', cols, n.dv, rows, 1.0f, p.data(), cols, dO.row(h, q0), dO.row_stride, 1.0f, dV.row(h, k0),
                dV.row_stride);
          sgemm('N', 'T', rows, cols, n.dv, 1.0f, dO.row(h, q0), dO.row_stride, V.row(h, k0), V.row_stride, 0.0f,
                dp.data(), cols);
          scoreGradientTile(dp.data(), p.data(), rows, cols, delta.data() + h * n.tile_q);
          sgemm('N', 'N', rows, n.d, cols, scale, dp.data(), cols, K.row(h, k0), K.row_stride, 1.0f, dQ.row(h, q0),
                dQ.row_stride);
          sgemm('T', 'N', cols, n.d, rows, 1.0f, dp.data(), cols, qs_h, n.d, 1.0f, dK.row(h, k0), dK.row_stride);
        }
      }
    }
  });
  torch::Tensor dk = dk_parts[0], dv = dv_parts[0];
  for (int t = 1; t < threads; ++t) {
    dk.add_(dk_parts[t]);
    dv.add_(dv_parts[t]);
  }
  return {dq, dk, dv};
}

}  // namespace meshattn::nn::fused
