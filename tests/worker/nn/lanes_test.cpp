#include "worker/nn/lanes.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace meshattn::nn {
namespace {

// lanes.h's e^x over [-87, 87] against the double-precision exponential, 16 arguments at a time.
TEST(Lanes, ExpIsWithinTwoUnitsOfFloatRounding) {
  double worst = 0;
  for (int64_t i = 0; i < 174 * 1000; i += kLanes) {
    Lanes x;
    for (int64_t j = 0; j < kLanes; ++j) x[j] = -87.0f + 0.001f * static_cast<float>(i + j);
    Lanes e = x;
    expInPlace(e);
    for (int64_t j = 0; j < kLanes; ++j) {
      const double exact = std::exp(static_cast<double>(x[j]));
      worst = std::max(worst, std::abs(e[j] - exact) / exact);
    }
  }
  EXPECT_LT(worst, 2.4e-7);  // 2 ulp of float
  EXPECT_GT(worst, 0.0);     // it is a polynomial, not the library's exp
}

TEST(Lanes, ExpUnderflowsToZeroAndSaturatesWithoutInfinity) {
  Lanes x{};
  x[0] = -87.5f;
  x[1] = -1e30f;
  x[2] = -std::numeric_limits<float>::infinity();
  x[3] = 0.0f;
  x[4] = 100.0f;
  x[5] = 88.0f;
  expInPlace(x);
  EXPECT_EQ(x[0], 0.0f);
  EXPECT_EQ(x[1], 0.0f);
  EXPECT_EQ(x[2], 0.0f);
  EXPECT_NEAR(x[3], 1.0f, 1e-7f);
  EXPECT_TRUE(std::isfinite(x[4]));
  EXPECT_NEAR(x[4] / std::exp(88.0), 1.0, 1e-6);
  EXPECT_EQ(x[4], x[5]);
}

// sinCos over [-8192, 8192] (dense near 0, where the quadrant logic switches every pi/4) against
// the double-precision functions.
TEST(Lanes, SinCosAreWithinFloatRoundingOverTheirRange) {
  double worst_sin = 0, worst_cos = 0;
  auto check = [&](const Lanes& x) {
    Lanes s, c;
    sinCos(x, s, c);
    for (int64_t j = 0; j < kLanes; ++j) {
      worst_sin = std::max(worst_sin, std::abs(s[j] - std::sin(static_cast<double>(x[j]))));
      worst_cos = std::max(worst_cos, std::abs(c[j] - std::cos(static_cast<double>(x[j]))));
    }
  };
  for (int64_t i = 0; i < 200000; i += kLanes) {
    Lanes x;
    for (int64_t j = 0; j < kLanes; ++j) x[j] = -20.0f + 0.0002f * static_cast<float>(i + j);
    check(x);
  }
  for (int64_t i = 0; i < 160000; i += kLanes) {
    Lanes x;
    for (int64_t j = 0; j < kLanes; ++j) x[j] = -8192.0f + 0.1024f * static_cast<float>(i + j);
    check(x);
  }
  EXPECT_LT(worst_sin, 2.5e-7);
  EXPECT_LT(worst_cos, 2.5e-7);
}

TEST(Lanes, SoftplusIsWithinThreeUnitsOfFloatRounding) {
  double worst = 0;
  for (int64_t i = 0; i < 160000; i += kLanes) {
    Lanes x;
    for (int64_t j = 0; j < kLanes; ++j) x[j] = -80.0f + 0.001f * static_cast<float>(i + j);
    Lanes y = x;
    softplusInPlace(y);
    for (int64_t j = 0; j < kLanes; ++j) {
      const double exact = std::log1p(std::exp(static_cast<double>(x[j])));
      worst = std::max(worst, std::abs(y[j] - exact) / exact);
    }
  }
  EXPECT_LT(worst, 3.2e-7);
}

TEST(Lanes, SumAndMaxReduceEveryLane) {
  Lanes x;
  for (int64_t j = 0; j < kLanes; ++j) x[j] = static_cast<float>(j * (j % 2 ? 1 : -1));
  EXPECT_EQ(laneSum(x), 8.0f);  // (1 + 3 + ... + 15) - (0 + 2 + ... + 14) = 64 - 56
  EXPECT_EQ(laneMax(x), 15.0f);
  float buffer[kLanes + 1] = {};
  storeLanes(buffer + 1, x);  // unaligned
  Lanes y;
  loadLanes(y, buffer + 1);
  EXPECT_EQ(y[15], 15.0f);
}

}  // namespace
}  // namespace meshattn::nn
