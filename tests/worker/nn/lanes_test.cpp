#include "worker/nn/lanes.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace meshattn::nn {
namespace {

// Calls f(x, y) for `count` arguments first, first + step, ... (16 at a time), y = op(x), each
// lane converted to double.
template <typename Op, typename F>
void overRange(float first, float step, int64_t count, const Op& op, const F& f) {
  for (int64_t i = 0; i < count; i += kLanes) {
    Lanes x;
    for (int64_t j = 0; j < kLanes; ++j) x[j] = first + step * static_cast<float>(i + j);
    Lanes y = x;
    op(y);
    for (int64_t j = 0; j < kLanes; ++j) f(static_cast<double>(x[j]), static_cast<double>(y[j]));
  }
}

// lanes.h's e^x over [-87, 87] against the double-precision exponential.
TEST(Lanes, ExpIsWithinTwoUnitsOfFloatRounding) {
  double worst = 0;
  overRange(
      -87.0f, 0.001f, 174 * 1000, [](Lanes& x) { expInPlace(x); },
      [&](double x, double y) { worst = std::max(worst, std::abs(y - std::exp(x)) / std::exp(x)); });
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

TEST(Lanes, ExpKeepsNaN) {
  Lanes x{};
  x[0] = std::numeric_limits<float>::quiet_NaN();
  x[1] = -std::numeric_limits<float>::quiet_NaN();
  expInPlace(x);
  EXPECT_TRUE(std::isnan(x[0]));
  EXPECT_TRUE(std::isnan(x[1]));
  EXPECT_EQ(x[2], 1.0f);
}

// sinCos over [-8192, 8192] (dense near 0, where the quadrant logic switches every pi/4) against
// the double-precision functions.
TEST(Lanes, SinCosAreWithinFloatRoundingOverTheirRange) {
  double worst_sin = 0, worst_cos = 0;
  Lanes cosines{};
  const auto sine = [&](Lanes& x) {
    Lanes s;
    sinCos(x, s, cosines);
    x = s;
  };
  int64_t lane = 0;
  const auto check = [&](double x, double s) {
    worst_sin = std::max(worst_sin, std::abs(s - std::sin(x)));
    worst_cos = std::max(worst_cos, std::abs(cosines[lane] - std::cos(x)));
    lane = (lane + 1) % kLanes;
  };
  overRange(-20.0f, 0.0002f, 200000, sine, check);
  overRange(-8192.0f, 0.1024f, 160000, sine, check);
  EXPECT_LT(worst_sin, 2.5e-7);
  EXPECT_LT(worst_cos, 2.5e-7);
}

TEST(Lanes, SoftplusIsWithinThreeUnitsOfFloatRounding) {
  double worst = 0;
  overRange(
      -80.0f, 0.001f, 160000, [](Lanes& x) { softplusInPlace(x); },
      [&](double x, double y) {
        const double exact = std::log1p(std::exp(x));
        worst = std::max(worst, std::abs(y - exact) / exact);
      });
  EXPECT_LT(worst, 3.2e-7);
}

// The exact GELU, x (1 + erf(x / sqrt 2)) / 2, against double precision over [-12, 12]: absolutely
// everywhere, relatively for x > 0.
TEST(Lanes, GeluIsWithinFloatRoundingOfTheExactGelu) {
  double worst_absolute = 0, worst_relative = 0;
  overRange(
      -12.0f, 0.0001f, 240000, [](Lanes& x) { geluInPlace(x); },
      [&](double x, double y) {
        const double exact = 0.5 * x * std::erfc(-x / std::sqrt(2.0));
        worst_absolute = std::max(worst_absolute, std::abs(y - exact));
        if (x > 0) worst_relative = std::max(worst_relative, std::abs(y - exact) / exact);
      });
  EXPECT_LT(worst_absolute, 4.5e-7);
  EXPECT_LT(worst_relative, 4.5e-7);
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
