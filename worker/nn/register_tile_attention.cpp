#include "worker/nn/register_tile_attention.h"

#include <ATen/Parallel.h>
// GCC 12's AVX-512 intrinsics initialise their undefined vectors from themselves, which
// -Wmaybe-uninitialized reports wherever they are inlined (a false positive of that compiler).
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <immintrin.h>
#pragma GCC diagnostic pop
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

namespace meshattn::nn::fused::registers {
namespace {

constexpr int64_t kBlock = 64;       // keys of a packed block of k^T / v^T (their channel stride)
constexpr int64_t kForwardRows = 8;  // forward register tile: 8 query rows x 32 keys (16 zmm of scores)
constexpr int64_t kForwardKeys = 32;
constexpr int64_t kBackwardRows = 8;  // backward register tile: 8 query rows x 16 keys (P and dS: 16 zmm)
constexpr int64_t kBackwardKeys = 16;
// The bias of a padding key: its probability underflows to (about) 1e-38, and its k and v are 0.
constexpr float kPaddingBias = -1e30f;
constexpr float kMinusInfinity = -std::numeric_limits<float>::infinity();

int64_t roundUp(int64_t x, int64_t multiple) { return (x + multiple - 1) / multiple * multiple; }

using View = HeadView;

// x [H, N, C] as [H][N_pad / 64][C][64]: each block of 64 rows transposed, padding rows zero.
torch::Tensor packTransposed(const View& x, int64_t heads, int64_t n, int64_t channels, int64_t n_pad) {
  const int64_t blocks = n_pad / kBlock;
  torch::Tensor packed = torch::zeros({heads, blocks, channels, kBlock}, torch::kFloat32);
  float* out = packed.data_ptr<float>();
  at::parallel_for(0, heads * blocks, 1, [&](int64_t begin, int64_t end) {
    for (int64_t item = begin; item < end; ++item) {
      const int64_t h = item / blocks, block = item % blocks;
      float* dst = out + item * channels * kBlock;
      for (int64_t j = block * kBlock; j < std::min(n, (block + 1) * kBlock); ++j) {
        const float* src = x.row(h, j);
        for (int64_t c = 0; c < channels; ++c) dst[c * kBlock + j - block * kBlock] = src[c];
      }
    }
  });
  return packed;
}

// factor x [H, N, C] as [H][N_pad][C_pad], padding rows and channels zero.
torch::Tensor packRows(const View& x, int64_t heads, int64_t n, int64_t channels, int64_t n_pad, int64_t channels_pad,
                       float factor) {
  torch::Tensor packed = torch::zeros({heads, n_pad, channels_pad}, torch::kFloat32);
  float* out = packed.data_ptr<float>();
  at::parallel_for(0, heads * n, 256, [&](int64_t begin, int64_t end) {
    for (int64_t item = begin; item < end; ++item) {
      const int64_t h = item / n, i = item % n;
      const float* src = x.row(h, i);
      float* dst = out + (h * n_pad + i) * channels_pad;
      for (int64_t c = 0; c < channels; ++c) dst[c] = factor * src[c];
    }
  });
  return packed;
}

// The bias padded to N_pad keys with kPaddingBias.
torch::Tensor packBias(const torch::Tensor& bias, int64_t n_pad) {
  torch::Tensor packed = torch::full({n_pad}, kPaddingBias, torch::kFloat32);
  packed.narrow(0, 0, bias.size(0)).copy_(bias);
  return packed;
}

#define MESHATTN_AVX512 __attribute__((target("arch=x86-64-v4")))

// e^x for the kernels' arguments, which are at most a rounding above 0 (scores minus their row's
// running max or log-sum-exp): the reduction and degree-7 polynomial of lanes.h's expInPlace
// (within 2e-7 relative), with AVX-512's round and scale instructions in place of its clamps and exponent bit
// arithmetic. Below -104, 2^n underflows: the result is 0 (or a subnormal just above it). NaN
// stays NaN (vmaxps returns its second operand when either is NaN).
MESHATTN_AVX512 inline __m512 expOf(__m512 x) {
  x = _mm512_max_ps(_mm512_set1_ps(-104.0f), x);
  const __m512 n = _mm512_roundscale_ps(_mm512_mul_ps(x, _mm512_set1_ps(1.44269504088896341f)),
                                        _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  __m512 r = _mm512_fnmadd_ps(n, _mm512_set1_ps(0.693145751953125f), x);  // ln 2 in two parts
  r = _mm512_fnmadd_ps(n, _mm512_set1_ps(1.42860682030941723212e-6f), r);
  __m512 e = _mm512_fmadd_ps(_mm512_set1_ps(1.0f / 5040.0f), r, _mm512_set1_ps(1.0f / 720.0f));
  e = _mm512_fmadd_ps(e, r, _mm512_set1_ps(1.0f / 120.0f));
  e = _mm512_fmadd_ps(e, r, _mm512_set1_ps(1.0f / 24.0f));
  e = _mm512_fmadd_ps(e, r, _mm512_set1_ps(1.0f / 6.0f));
  e = _mm512_fmadd_ps(e, r, _mm512_set1_ps(0.5f));
  e = _mm512_fmadd_ps(e, r, _mm512_set1_ps(1.0f));
  e = _mm512_fmadd_ps(e, r, _mm512_set1_ps(1.0f));
  return _mm512_scalef_ps(e, n);
}

// The largest of x's 16 lanes, by in-register shuffles (GCC 12's _mm512_reduce_max_ps trips
// -Wmaybe-uninitialized on its undefined half-vectors).
MESHATTN_AVX512 inline float maxOf(__m512 x) {
  x = _mm512_max_ps(x, _mm512_shuffle_f32x4(x, x, _MM_SHUFFLE(1, 0, 3, 2)));
  x = _mm512_max_ps(x, _mm512_shuffle_f32x4(x, x, _MM_SHUFFLE(2, 3, 0, 1)));
  x = _mm512_max_ps(x, _mm512_permute_ps(x, _MM_SHUFFLE(1, 0, 3, 2)));
  x = _mm512_max_ps(x, _mm512_permute_ps(x, _MM_SHUFFLE(2, 3, 0, 1)));
  return _mm512_cvtss_f32(x);
}

// One forward register tile: 8 query rows (q [8][d], scaled) x 32 keys (kt: [d] x 32 floats at a
// channel stride of kBlock; v [32][dvp]). Raises each row's running max m, rescaling its lane sums
// (lsum [8][16]) and accumulator (acc [8][dvp]); adds P = e^{s + bias - m} to both. p: [8][32] scratch.
MESHATTN_AVX512 void forwardTile(const float* q, int64_t d, const float* kt, const float* bias, const float* v,
                                 int64_t dvp, float* m, float* lsum, float* acc, float* p) {
  __m512 s[kForwardRows][2];
#pragma GCC unroll 8
  for (int64_t r = 0; r < kForwardRows; ++r) s[r][0] = s[r][1] = _mm512_setzero_ps();
  for (int64_t c = 0; c < d; ++c) {
    const __m512 k0 = _mm512_loadu_ps(kt + c * kBlock), k1 = _mm512_loadu_ps(kt + c * kBlock + 16);
#pragma GCC unroll 8
    for (int64_t r = 0; r < kForwardRows; ++r) {
      const __m512 qr = _mm512_set1_ps(q[r * d + c]);
      s[r][0] = _mm512_fmadd_ps(qr, k0, s[r][0]);
      s[r][1] = _mm512_fmadd_ps(qr, k1, s[r][1]);
    }
  }
  // The bias after the products: added first, it would round every partial sum at its magnitude.
  const __m512 b0 = _mm512_loadu_ps(bias), b1 = _mm512_loadu_ps(bias + 16);
#pragma GCC unroll 8
  for (int64_t r = 0; r < kForwardRows; ++r) {
    s[r][0] = _mm512_add_ps(s[r][0], b0), s[r][1] = _mm512_add_ps(s[r][1], b1);
    const float row_max = maxOf(_mm512_max_ps(s[r][0], s[r][1]));
    if (row_max > m[r]) {
      const __m512 alpha = _mm512_set1_ps(std::exp(m[r] - row_max));  // 0 on the first tile (m = -inf)
      _mm512_storeu_ps(lsum + r * 16, _mm512_mul_ps(alpha, _mm512_loadu_ps(lsum + r * 16)));
      for (int64_t c = 0; c < dvp; c += 16) {
        _mm512_storeu_ps(acc + r * dvp + c, _mm512_mul_ps(alpha, _mm512_loadu_ps(acc + r * dvp + c)));
      }
      m[r] = row_max;
    }
    const __m512 shift = _mm512_set1_ps(m[r]);
    const __m512 p0 = expOf(_mm512_sub_ps(s[r][0], shift)), p1 = expOf(_mm512_sub_ps(s[r][1], shift));
    _mm512_storeu_ps(p + r * kForwardKeys, p0);
    _mm512_storeu_ps(p + r * kForwardKeys + 16, p1);
    _mm512_storeu_ps(lsum + r * 16, _mm512_add_ps(_mm512_loadu_ps(lsum + r * 16), _mm512_add_ps(p0, p1)));
  }
  // acc += P v, 16 channels at a time; two accumulators a row (even and odd keys) keep 16
  // independent chains of multiply-adds in flight.
  for (int64_t c = 0; c < dvp; c += 16) {
    __m512 a[kForwardRows][2];
#pragma GCC unroll 8
    for (int64_t r = 0; r < kForwardRows; ++r)
      a[r][0] = _mm512_loadu_ps(acc + r * dvp + c), a[r][1] = _mm512_setzero_ps();
    for (int64_t j = 0; j < kForwardKeys; j += 2) {
      const __m512 v0 = _mm512_loadu_ps(v + j * dvp + c), v1 = _mm512_loadu_ps(v + (j + 1) * dvp + c);
#pragma GCC unroll 8
      for (int64_t r = 0; r < kForwardRows; ++r) {
        a[r][0] = _mm512_fmadd_ps(_mm512_set1_ps(p[r * kForwardKeys + j]), v0, a[r][0]);
        a[r][1] = _mm512_fmadd_ps(_mm512_set1_ps(p[r * kForwardKeys + j + 1]), v1, a[r][1]);
      }
    }
#pragma GCC unroll 8
    for (int64_t r = 0; r < kForwardRows; ++r) _mm512_storeu_ps(acc + r * dvp + c, _mm512_add_ps(a[r][0], a[r][1]));
  }
}

// The packed inputs of a forward.
struct ForwardProblem {
  int64_t heads = 0, d = 0, dvp = 0;  // dvp: value channels padded to 16
  int64_t nq_pad = 0, nk_pad = 0, tile_rows = 0, chunk = 0;
  const float *q = nullptr, *kt = nullptr, *v = nullptr, *bias = nullptr;
  // [H][nq_pad][d] scaled, [H][blocks][d][64], [H][nk_pad][dvp], [nk_pad]
};

// Runs the query tile starting at row q0 over every key: state (m [H][T], lsum [H][T][16],
// acc [H][T][dvp]) ends holding the tile's running max, lane sums and unnormalised outputs.
MESHATTN_AVX512 void forwardQueryTile(const ForwardProblem& pb, int64_t q0, int64_t rows, float* m, float* lsum,
                                      float* acc) {
  alignas(64) float p[kForwardRows * kForwardKeys];
  const int64_t T = pb.tile_rows, blocks = pb.nk_pad / kBlock;
  for (int64_t k0 = 0; k0 < pb.nk_pad; k0 += pb.chunk) {
    const int64_t k1 = std::min(pb.nk_pad, k0 + pb.chunk);
    for (int64_t h = 0; h < pb.heads; ++h) {
      for (int64_t r0 = 0; r0 < rows; r0 += kForwardRows) {
        const float* q = pb.q + (h * pb.nq_pad + q0 + r0) * pb.d;
        const int64_t state = h * T + r0;
        for (int64_t j0 = k0; j0 < k1; j0 += kForwardKeys) {
          const float* kt = pb.kt + (h * blocks + j0 / kBlock) * pb.d * kBlock + j0 % kBlock;
          forwardTile(q, pb.d, kt, pb.bias + j0, pb.v + (h * pb.nk_pad + j0) * pb.dvp, pb.dvp, m + state,
                      lsum + state * 16, acc + state * pb.dvp, p);
        }
      }
    }
  }
}

// acc[c kBlock .. + 16] += sum_r x[r channels + c] y[r] for c < channels (x: 8 rows of channels;
// y: 8 rows of 16 keys): a channel's 16 keys gather the 8 rows in two chains.
MESHATTN_AVX512 inline void addRowProducts(float* acc, const float* x, int64_t channels, const __m512* y) {
  for (int64_t c = 0; c < channels; ++c) {
    __m512 a0 = _mm512_fmadd_ps(_mm512_set1_ps(x[c]), y[0], _mm512_loadu_ps(acc + c * kBlock));
    __m512 a1 = _mm512_mul_ps(_mm512_set1_ps(x[channels + c]), y[1]);
#pragma GCC unroll 8
    for (int64_t r = 2; r < kBackwardRows; r += 2) {
      a0 = _mm512_fmadd_ps(_mm512_set1_ps(x[r * channels + c]), y[r], a0);
      a1 = _mm512_fmadd_ps(_mm512_set1_ps(x[(r + 1) * channels + c]), y[r + 1], a1);
    }
    _mm512_storeu_ps(acc + c * kBlock, _mm512_add_ps(a0, a1));
  }
}

// One backward register tile: 8 query rows x 16 keys. q [8][d] (scaled), dout [8][dv]; kt, vt: the
// keys' [d] and [dv] rows of 16 floats at a channel stride of kBlock; lse, delta [8]. Adds
// dO^T P to dvt and q^T dS to dkt (same layout as kt, vt) and writes dS to ds [8] x 16 floats at a
// row stride of kBlock.
MESHATTN_AVX512 void backwardTile(const float* q, int64_t d, const float* dout, int64_t dv, const float* kt,
                                  const float* vt, const float* bias, const float* lse, const float* delta, float* dvt,
                                  float* dkt, float* ds) {
  __m512 p[kBackwardRows], g[kBackwardRows];
#pragma GCC unroll 8
  for (int64_t r = 0; r < kBackwardRows; ++r) p[r] = g[r] = _mm512_setzero_ps();
  for (int64_t c = 0; c < d; ++c) {
    const __m512 kc = _mm512_loadu_ps(kt + c * kBlock);
#pragma GCC unroll 8
    for (int64_t r = 0; r < kBackwardRows; ++r) p[r] = _mm512_fmadd_ps(_mm512_set1_ps(q[r * d + c]), kc, p[r]);
  }
#pragma GCC unroll 8
  for (int64_t r = 0; r < kBackwardRows; ++r) {
    p[r] = expOf(_mm512_sub_ps(_mm512_add_ps(p[r], _mm512_loadu_ps(bias)), _mm512_set1_ps(lse[r])));
  }
  for (int64_t c = 0; c < dv; ++c) {
    const __m512 vc = _mm512_loadu_ps(vt + c * kBlock);
#pragma GCC unroll 8
    for (int64_t r = 0; r < kBackwardRows; ++r) g[r] = _mm512_fmadd_ps(_mm512_set1_ps(dout[r * dv + c]), vc, g[r]);
  }
#pragma GCC unroll 8
  for (int64_t r = 0; r < kBackwardRows; ++r) g[r] = _mm512_mul_ps(p[r], _mm512_sub_ps(g[r], _mm512_set1_ps(delta[r])));
  addRowProducts(dvt, dout, dv, p);  // dV^T += dO^T P
  addRowProducts(dkt, q, d, g);      // dK^T += q^T dS
#pragma GCC unroll 8
  for (int64_t r = 0; r < kBackwardRows; ++r) _mm512_storeu_ps(ds + r * kBlock, g[r]);
}

// dq [8][dp] += ds [8][64] k [64][dp] (k's rows padded to dp channels).
MESHATTN_AVX512 void queryGradientTile(const float* ds, const float* k, int64_t dp, float* dq) {
  for (int64_t c = 0; c < dp; c += 16) {
    __m512 a[kBackwardRows];
#pragma GCC unroll 8
    for (int64_t r = 0; r < kBackwardRows; ++r) a[r] = _mm512_loadu_ps(dq + r * dp + c);
    for (int64_t j = 0; j < kBlock; ++j) {
      const __m512 kj = _mm512_loadu_ps(k + j * dp + c);
#pragma GCC unroll 8
      for (int64_t r = 0; r < kBackwardRows; ++r) a[r] = _mm512_fmadd_ps(_mm512_set1_ps(ds[r * kBlock + j]), kj, a[r]);
    }
#pragma GCC unroll 8
    for (int64_t r = 0; r < kBackwardRows; ++r) _mm512_storeu_ps(dq + r * dp + c, a[r]);
  }
}

// The packed inputs of a backward.
struct BackwardProblem {
  int64_t heads = 0, d = 0, dv = 0, dp = 0;  // dp: key channels padded to 16
  int64_t nq_pad = 0, nk_pad = 0, tile_rows = 0, chunk = 0;
  const float *q = nullptr, *dout = nullptr, *kt = nullptr, *vt = nullptr, *k = nullptr, *bias = nullptr,
              *lse = nullptr, *delta = nullptr;
  // [H][nq_pad][d] scaled, [H][nq_pad][dv], [H][blocks][d][64], [H][blocks][dv][64], [H][nk_pad][dp],
  // [nk_pad], [H][nq_pad], [H][nq_pad]
};

// The query tile starting at row q0 over every key: adds to this thread's dkt, dvt (as pb.kt, pb.vt)
// and writes the tile's unscaled dQ into dq [H][T][dp].
MESHATTN_AVX512 void backwardQueryTile(const BackwardProblem& pb, int64_t q0, int64_t rows, float* dkt, float* dvt,
                                       float* dq) {
  alignas(64) float ds[kBackwardRows * kBlock];
  const int64_t T = pb.tile_rows, blocks = pb.nk_pad / kBlock;
  for (int64_t k0 = 0; k0 < pb.nk_pad; k0 += pb.chunk) {
    const int64_t k1 = std::min(pb.nk_pad, k0 + pb.chunk);
    for (int64_t h = 0; h < pb.heads; ++h) {
      for (int64_t r0 = 0; r0 < rows; r0 += kBackwardRows) {
        const int64_t row = h * pb.nq_pad + q0 + r0;
        const float *q = pb.q + row * pb.d, *dout = pb.dout + row * pb.dv;
        for (int64_t j0 = k0; j0 < k1; j0 += kBlock) {
          const int64_t block = h * blocks + j0 / kBlock;
          for (int64_t t = 0; t < kBlock; t += kBackwardKeys) {
            backwardTile(q, pb.d, dout, pb.dv, pb.kt + block * pb.d * kBlock + t, pb.vt + block * pb.dv * kBlock + t,
                         pb.bias + j0 + t, pb.lse + row, pb.delta + row, dvt + block * pb.dv * kBlock + t,
                         dkt + block * pb.d * kBlock + t, ds + t);
          }
          queryGradientTile(ds, pb.k + (h * pb.nk_pad + j0) * pb.dp, pb.dp, dq + (h * T + r0) * pb.dp);
        }
      }
    }
  }
}

// The tile sizes in rows and keys, rounded to the register tiles.
int64_t tileRows(int64_t tile_q, int64_t multiple) { return roundUp(std::max<int64_t>(1, tile_q), multiple); }
int64_t keyChunk(int64_t tile_k, int64_t nk_pad) {
  return std::min(nk_pad, roundUp(std::max<int64_t>(1, tile_k), kBlock));
}

}  // namespace

bool supported() {
  __builtin_cpu_init();
  return __builtin_cpu_supports("x86-64-v4");
}

Forward forward(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, const torch::Tensor& bias,
                float scale, int64_t tile_q, int64_t tile_k) {
  const int64_t heads = q.size(0), nq = q.size(1), nk = k.size(1), d = q.size(2), dv = v.size(2);
  ForwardProblem pb;
  pb.heads = heads, pb.d = d, pb.dvp = roundUp(dv, 16);
  pb.nq_pad = roundUp(nq, kForwardRows), pb.nk_pad = roundUp(nk, kBlock);
  pb.tile_rows = tileRows(tile_q, kForwardRows), pb.chunk = keyChunk(tile_k, pb.nk_pad);
  const torch::Tensor qp = packRows(headViewOf(q), heads, nq, d, pb.nq_pad, d, scale);
  const torch::Tensor kt = packTransposed(headViewOf(k), heads, nk, d, pb.nk_pad);
  const torch::Tensor vp = packRows(headViewOf(v), heads, nk, dv, pb.nk_pad, pb.dvp, 1.0f);
  const torch::Tensor bp = packBias(bias, pb.nk_pad);
  pb.q = qp.data_ptr<float>(), pb.kt = kt.data_ptr<float>(), pb.v = vp.data_ptr<float>(),
  pb.bias = bp.data_ptr<float>();

  torch::Tensor out = headsLast(heads, nq, dv, /*zeroed=*/false);
  torch::Tensor lse = torch::empty({heads, nq}, torch::kFloat32);
  float* out_data = out.data_ptr<float>();
  const int64_t out_head = out.stride(0), out_row = out.stride(1);
  float* lse_data = lse.data_ptr<float>();
  const int64_t T = pb.tile_rows, tiles = (pb.nq_pad + T - 1) / T;
  at::parallel_for(0, tiles, 1, [&](int64_t begin, int64_t end) {
    std::vector<float> m(heads * T), lsum(heads * T * 16), acc(heads * T * pb.dvp);
    for (int64_t item = begin; item < end; ++item) {
      const int64_t q0 = item * T, rows = std::min(T, pb.nq_pad - q0);
      std::fill(m.begin(), m.end(), kMinusInfinity);
      std::fill(lsum.begin(), lsum.end(), 0.0f);
      std::fill(acc.begin(), acc.end(), 0.0f);
      forwardQueryTile(pb, q0, rows, m.data(), lsum.data(), acc.data());
      for (int64_t h = 0; h < heads; ++h) {
        for (int64_t r = 0; r < std::min(rows, nq - q0); ++r) {
          const int64_t state = h * T + r;
          float sum = 0.0f;
          for (int64_t lane = 0; lane < 16; ++lane) sum += lsum[state * 16 + lane];
          const float inverse = 1.0f / sum;
          float* o = out_data + h * out_head + (q0 + r) * out_row;
          for (int64_t c = 0; c < dv; ++c) o[c] = acc[state * pb.dvp + c] * inverse;
          lse_data[h * nq + q0 + r] = m[state] + std::log(sum);
        }
      }
    }
  });
  return {out, lse};
}

Gradients backward(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v, const torch::Tensor& bias,
                   float scale, int64_t tile_q, int64_t tile_k, const torch::Tensor& out, const torch::Tensor& lse,
                   const torch::Tensor& dout) {
  const torch::Tensor dout_r = readable(dout) ? dout : dout.contiguous();
  const int64_t heads = q.size(0), nq = q.size(1), nk = k.size(1), d = q.size(2), dv = v.size(2);
  BackwardProblem pb;
  pb.heads = heads, pb.d = d, pb.dv = dv, pb.dp = roundUp(d, 16);
  pb.nq_pad = roundUp(nq, kBackwardRows), pb.nk_pad = roundUp(nk, kBlock);
  pb.tile_rows = tileRows(tile_q, kBackwardRows), pb.chunk = keyChunk(tile_k, pb.nk_pad);
  const View Q = headViewOf(q), K = headViewOf(k), V = headViewOf(v), O = headViewOf(out), dO = headViewOf(dout_r);
  const torch::Tensor qp = packRows(Q, heads, nq, d, pb.nq_pad, d, scale);
  const torch::Tensor dop = packRows(dO, heads, nq, dv, pb.nq_pad, dv, 1.0f);
  const torch::Tensor kt = packTransposed(K, heads, nk, d, pb.nk_pad);
  const torch::Tensor vt = packTransposed(V, heads, nk, dv, pb.nk_pad);
  const torch::Tensor kp = packRows(K, heads, nk, d, pb.nk_pad, pb.dp, 1.0f);
  const torch::Tensor bp = packBias(bias, pb.nk_pad);
  // lse and delta = rowsum(dO * O) per head, padding rows 0 (their dO is 0: they add nothing).
  torch::Tensor lsep = torch::zeros({heads, pb.nq_pad}, torch::kFloat32);
  torch::Tensor delta = torch::zeros({heads, pb.nq_pad}, torch::kFloat32);
  lsep.narrow(1, 0, nq).copy_(lse);
  {
    float* delta_data = delta.data_ptr<float>();
    at::parallel_for(0, heads * nq, 256, [&](int64_t begin, int64_t end) {
      for (int64_t item = begin; item < end; ++item) {
        const int64_t h = item / nq, i = item % nq;
        const float *g = dO.row(h, i), *o = O.row(h, i);
        float sum = 0.0f;
        for (int64_t c = 0; c < dv; ++c) sum += g[c] * o[c];
        delta_data[h * pb.nq_pad + i] = sum;
      }
    });
  }
  pb.q = qp.data_ptr<float>(), pb.dout = dop.data_ptr<float>(), pb.kt = kt.data_ptr<float>();
  pb.vt = vt.data_ptr<float>(), pb.k = kp.data_ptr<float>(), pb.bias = bp.data_ptr<float>();
  pb.lse = lsep.data_ptr<float>(), pb.delta = delta.data_ptr<float>();

  // dK^T and dV^T: one packed accumulator per thread, summed at the end (no races).
  const int threads = at::get_num_threads();
  std::vector<torch::Tensor> dkt_parts(threads), dvt_parts(threads);
  for (int t = 0; t < threads; ++t) {
    dkt_parts[t] = torch::zeros_like(kt);
    dvt_parts[t] = torch::zeros_like(vt);
  }
  torch::Tensor dq = headsLast(heads, nq, d, /*zeroed=*/false);
  float* dq_data = dq.data_ptr<float>();
  const int64_t dq_head = dq.stride(0), dq_row = dq.stride(1);
  const int64_t T = pb.tile_rows, tiles = (pb.nq_pad + T - 1) / T;
  at::parallel_for(0, tiles, 1, [&](int64_t begin, int64_t end) {
    const int thread = at::get_thread_num();
    float *dkt = dkt_parts[thread].data_ptr<float>(), *dvt = dvt_parts[thread].data_ptr<float>();
    std::vector<float> dq_tile(heads * T * pb.dp);
    for (int64_t item = begin; item < end; ++item) {
      const int64_t q0 = item * T, rows = std::min(T, pb.nq_pad - q0);
      std::fill(dq_tile.begin(), dq_tile.end(), 0.0f);
      backwardQueryTile(pb, q0, rows, dkt, dvt, dq_tile.data());
      for (int64_t h = 0; h < heads; ++h) {
        for (int64_t r = 0; r < std::min(rows, nq - q0); ++r) {
          const float* src = dq_tile.data() + (h * T + r) * pb.dp;
          float* dst = dq_data + h * dq_head + (q0 + r) * dq_row;
          for (int64_t c = 0; c < d; ++c) dst[c] = scale * src[c];
        }
      }
    }
  });
  for (int t = 1; t < threads; ++t) {
    dkt_parts[0].add_(dkt_parts[t]);
    dvt_parts[0].add_(dvt_parts[t]);
  }
  // [H][blocks][C][64] -> [H, N_pad, C] -> the real keys, stored row-major [N, H, C].
  auto unpack = [&](const torch::Tensor& packed, int64_t channels) {
    torch::Tensor rows = packed.transpose(2, 3).reshape({heads, pb.nk_pad, channels}).narrow(1, 0, nk);
    torch::Tensor result = headsLast(heads, nk, channels, /*zeroed=*/false);
    result.copy_(rows);
    return result;
  };
  return {dq, unpack(dkt_parts[0], d), unpack(dvt_parts[0], dv)};
}

}  // namespace meshattn::nn::fused::registers
