// Lanes: 16 floats as one GCC vector, and the elementwise functions the vectorised kernels share.
//
// Code over Lanes is compiled inside functions with
//   __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
// and the clones lower it to one AVX-512, two AVX2 or four SSE registers; the loader picks the best
// the CPU has (a plain "avx2" clone would have no fused multiply-add). The same source is the
// portable path: the "default" clone runs on any x86-64.
//
// Functions take their vector by reference (in place): a vector argument by value would change
// the calling convention between the clones.
#pragma once

#include <cstdint>
#include <cstring>

namespace meshattn::nn {

typedef float Lanes __attribute__((vector_size(64), aligned(4)));
typedef int32_t LaneBits __attribute__((vector_size(64), aligned(4)));
constexpr int64_t kLanes = 16;

inline void loadLanes(Lanes& v, const float* p) { std::memcpy(&v, p, sizeof v); }  // unaligned

inline void storeLanes(float* p, const Lanes& v) { std::memcpy(p, &v, sizeof v); }

inline float laneSum(const Lanes& v) {
  float s = 0.0f;
  for (int64_t i = 0; i < kLanes; ++i) s += v[i];
  return s;
}

inline float laneMax(const Lanes& v) {
  float m = v[0];
  for (int64_t i = 1; i < kLanes; ++i) m = v[i] > m ? v[i] : m;
  return m;
}

// x = e^x on 16 lanes, within 2e-7 relative of the correctly rounded value: e^x = 2^n e^r with
// n = round(x log2 e), |r| <= ln(2)/2 and a degree-7 Taylor polynomial for e^r (truncation below
// 1e-9). Adding 1.5 * 2^23 rounds x log2(e) to n, held in the low mantissa bits. Arguments are
// clamped to [-87.3, 88]: e^x is 0 below -87.3 (where it leaves float's normal range) and
// saturates at e^88 above (2^n must stay a normal float: n <= 127). NaN stays NaN (the clamps
// compare so that a NaN lane keeps its value).
inline void expInPlace(Lanes& x) {
  const Lanes zero{};
  const LaneBits underflow = x < -87.3f;
  Lanes c = x > 88.0f ? zero + 88.0f : x;
  c = c < -87.3f ? zero - 87.3f : c;
  const Lanes shifted = c * 1.44269504088896341f + 12582912.0f;
  const Lanes n = shifted - 12582912.0f;
  const Lanes r = (c - n * 0.693145751953125f) - n * 1.42860682030941723212e-6f;  // ln 2 in two parts
  Lanes e = zero + 1.0f / 5040.0f;
  e = e * r + 1.0f / 720.0f;
  e = e * r + 1.0f / 120.0f;
  e = e * r + 1.0f / 24.0f;
  e = e * r + 1.0f / 6.0f;
  e = e * r + 0.5f;
  e = e * r + 1.0f;
  e = e * r + 1.0f;
  e *= (Lanes)((((LaneBits)shifted) - 0x4b400000 + 127) << 23);  // 2^n
  x = (Lanes)((LaneBits)e & ~underflow);
}

// (s, c) = (sin x, cos x) on 16 lanes for |x| <= 8192, within 2 ulp of float: x is reduced by
// multiples of pi/2 in three parts (Cody-Waite, exact below 8192) to |r| <= pi/4, where the
// minimax polynomials of Cephes' sinf and cosf apply. Callers keep larger arguments off this path.
inline void sinCos(const Lanes& x, Lanes& s, Lanes& c) {
  const Lanes zero{};
  const LaneBits sign_bit = LaneBits{} + static_cast<int32_t>(0x80000000u);
  const LaneBits x_sign = (LaneBits)x & sign_bit;
  const Lanes a = (Lanes)((LaneBits)x & ~sign_bit);
  // j = the even integer nearest |x| 4/pi from above (Cephes: (j + 1) & ~1).
  LaneBits j = __builtin_convertvector(a * 1.27323954473516f, LaneBits);
  j = (j + 1) & ~1;
  const Lanes y = __builtin_convertvector(j, Lanes);
  const Lanes r = ((a - y * 0.78515625f) - y * 2.4187564849853515625e-4f) - y * 3.77489497744594108e-8f;
  const Lanes r2 = r * r;
  Lanes sin_r = zero - 1.9515295891e-4f;
  sin_r = sin_r * r2 + 8.3321608736e-3f;
  sin_r = sin_r * r2 - 1.6666654611e-1f;
  sin_r = sin_r * r2 * r + r;
  Lanes cos_r = zero + 2.443315711809948e-5f;
  cos_r = cos_r * r2 - 1.388731625493765e-3f;
  cos_r = cos_r * r2 + 4.166664568298827e-2f;
  cos_r = cos_r * r2 * r2 - 0.5f * r2 + 1.0f;
  // Quadrant j in {0, 2, 4, 6}: sin = (sin_r, cos_r, -sin_r, -cos_r), cos = (cos_r, -sin_r, -cos_r, sin_r).
  const LaneBits swap = (j & 2) != 0;
  const Lanes s_abs = swap ? cos_r : sin_r, c_abs = swap ? sin_r : cos_r;
  const LaneBits s_flip = ((j & 4) != 0) & sign_bit;
  const LaneBits c_flip = (((j & 4) != 0) ^ swap) & sign_bit;
  s = (Lanes)((LaneBits)s_abs ^ s_flip ^ x_sign);  // sine is odd
  c = (Lanes)((LaneBits)c_abs ^ c_flip);
}

// x = log(1 + e^x) (softplus) on 16 lanes, within 3.2e-7 relative: max(x, 0) + log1p(e^{-|x|}),
// log1p(e) for e in (0, 1] as log(u) e / (u - 1) with u = 1 + e (which cancels the rounding of u)
// and log(u) = 2 atanh(t), t = (u - 1) / (u + 1) <= 1/3, by its odd series to t^17.
inline void softplusInPlace(Lanes& x) {
  const Lanes zero{};
  Lanes e = (Lanes)((LaneBits)x | static_cast<int32_t>(0x80000000u));  // -|x|
  expInPlace(e);
  const Lanes u = 1.0f + e, w = u - 1.0f;
  const Lanes t = w / (u + 1.0f), t2 = t * t;
  Lanes series = zero + 1.0f / 17.0f;
  series = series * t2 + 1.0f / 15.0f;
  series = series * t2 + 1.0f / 13.0f;
  series = series * t2 + 1.0f / 11.0f;
  series = series * t2 + 1.0f / 9.0f;
  series = series * t2 + 1.0f / 7.0f;
  series = series * t2 + 1.0f / 5.0f;
  series = series * t2 + 1.0f / 3.0f;
  series = series * t2 + 1.0f;
  const Lanes log_u = 2.0f * t * series;
  const Lanes w_safe = w != 0.0f ? w : zero + 1.0f;
  const Lanes log1p = w != 0.0f ? log_u * e / w_safe : e;
  x = (x > 0.0f ? x : zero) + log1p;
}

// x = gelu(x) = x Phi(x) = x erfc(-x / sqrt 2) / 2 on 16 lanes (the exact GELU, not the tanh
// form), within 4.5e-7 absolute, and relative for x > 0 (the far negative tail, where gelu is
// below 1e-6, only absolutely: the rounding of z^2 is relative there): erfc(z), z = |x| / sqrt 2, as
// t e^{-z^2 + P(t)} with t = 1 / (1 + z / 2) and the degree-9 polynomial P of Numerical Recipes'
// erfcc (fractional error below 1.2e-7 for every z >= 0); Phi(x) = 1 - erfc(z) / 2 for x >= 0.
inline void geluInPlace(Lanes& x) {
  const Lanes zero{};
  const Lanes z = (Lanes)((LaneBits)x & 0x7fffffff) * 0.70710678118654752f;
  const Lanes t = 1.0f / (1.0f + 0.5f * z);
  Lanes p = zero + 0.17087277f;
  p = p * t - 0.82215223f;
  p = p * t + 1.48851587f;
  p = p * t - 1.13520398f;
  p = p * t + 0.27886807f;
  p = p * t - 0.18628806f;
  p = p * t + 0.09678418f;
  p = p * t + 0.37409196f;
  p = p * t + 1.00002368f;
  p = p * t - 1.26551223f;
  Lanes e = p - z * z;
  expInPlace(e);
  const Lanes half_erfc = 0.5f * t * e;
  const Lanes phi = x >= 0.0f ? 1.0f - half_erfc : half_erfc;
  x = x * phi;
}

}  // namespace meshattn::nn
