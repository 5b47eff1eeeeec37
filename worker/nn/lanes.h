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
// saturates at e^88 above (2^n must stay a normal float: n <= 127).
inline void expInPlace(Lanes& x) {
  const Lanes zero{};
  const LaneBits underflow = x < -87.3f;
  Lanes c = x < 88.0f ? x : zero + 88.0f;
  c = c > -87.3f ? c : zero - 87.3f;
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

}  // namespace meshattn::nn
