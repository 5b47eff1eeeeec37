#include "worker/geometry/tall_skinny_products.h"

#include <gtest/gtest.h>
#include <omp.h>

#include <Eigen/Dense>
#include <tuple>
#include <vector>

#include "worker/geometry/geometry_error.h"

namespace meshattn::geometry {
namespace {

double relativeError(const Eigen::MatrixXd& got, const Eigen::MatrixXd& expected) {
  return (got - expected).cwiseAbs().maxCoeff() / std::max(1.0, expected.cwiseAbs().maxCoeff());
}

// Shapes around every tile and remainder boundary: rows around multiples of 8 and 24 and the
// 1024-row block, columns of Q around the 3-column tile, columns of W around 8, 4 and 1.
std::vector<std::tuple<int, int, int>> shapes() {
  std::vector<std::tuple<int, int, int>> out;
  for (int n : {1, 7, 8, 23, 24, 25, 1023, 1025, 5000})
    for (int p : {1, 2, 3, 4, 7})
      for (int b : {1, 3, 4, 8, 13, 17}) out.emplace_back(n, p, b);
  out.emplace_back(20000, 64, 16);  // large enough to run on several threads
  return out;
}

TEST(TallSkinnyProducts, TransposeTimesMatchesEigen) {
  for (const auto& [n, p, b] : shapes()) {
    SCOPED_TRACE(testing::Message() << n << " x " << p << " by " << b);
    const Eigen::MatrixXd Q = Eigen::MatrixXd::Random(n, p), W = Eigen::MatrixXd::Random(n, b);
    const Eigen::MatrixXd expected = Q.transpose() * W;
    EXPECT_LT(relativeError(transposeTimes(Q, W), expected), 1e-13 * n);
  }
}

TEST(TallSkinnyProducts, AddProductMatchesEigenAndAddsToW) {
  for (const auto& [n, p, b] : shapes()) {
    SCOPED_TRACE(testing::Message() << n << " x " << p << " by " << b);
    const Eigen::MatrixXd Q = Eigen::MatrixXd::Random(n, p), H = Eigen::MatrixXd::Random(p, b);
    const Eigen::MatrixXd W0 = Eigen::MatrixXd::Random(n, b);
    Eigen::MatrixXd W = W0;
    addProduct(W, Q, H, -0.5);
    EXPECT_LT(relativeError(W, W0 - 0.5 * Q * H), 1e-14 * p);
  }
}

TEST(TallSkinnyProducts, MultiplyInPlaceMatchesEigen) {
  for (const auto& [n, p, b] : shapes()) {
    (void)p;
    SCOPED_TRACE(testing::Message() << n << " by " << b);
    const Eigen::MatrixXd W0 = Eigen::MatrixXd::Random(n, b), T = Eigen::MatrixXd::Random(b, b);
    Eigen::MatrixXd W = W0;
    multiplyInPlace(W, T);
    EXPECT_LT(relativeError(W, W0 * T), 1e-14 * b);
  }
}

TEST(TallSkinnyProducts, StridedViewsAndThreadCountsGiveTheSameResult) {
  // Column blocks of a wider matrix (outer stride > rows) and row ranges (inner offsets).
  const Eigen::MatrixXd big = Eigen::MatrixXd::Random(3001, 40);
  const auto Q = big.block(5, 3, 2990, 21);
  const auto W = big.block(5, 30, 2990, 9);
  const Eigen::MatrixXd expected = Eigen::MatrixXd(Q).transpose() * Eigen::MatrixXd(W);
  const int saved = omp_get_max_threads();
  omp_set_num_threads(1);
  const Eigen::MatrixXd one = transposeTimes(Q, W);
  omp_set_num_threads(2);
  const Eigen::MatrixXd two = transposeTimes(Q, W);
  omp_set_num_threads(saved);
  EXPECT_LT(relativeError(one, expected), 1e-12);
  EXPECT_LT(relativeError(two, expected), 1e-12);

  Eigen::MatrixXd target = Eigen::MatrixXd::Random(3001, 30);
  const Eigen::MatrixXd before = target;
  const Eigen::MatrixXd H = Eigen::MatrixXd::Random(21, 9);
  addProduct(target.block(5, 2, 2990, 9), Q, H, 1.0);
  Eigen::MatrixXd reference = before;
  reference.block(5, 2, 2990, 9) += Eigen::MatrixXd(Q) * H;
  EXPECT_LT(relativeError(target, reference), 1e-12);  // rows and columns outside the view untouched
}

TEST(TallSkinnyProducts, MismatchedShapesGiveTypedErrors) {
  Eigen::MatrixXd Q = Eigen::MatrixXd::Zero(10, 3), W = Eigen::MatrixXd::Zero(9, 2), H = Eigen::MatrixXd::Zero(2, 2);
  EXPECT_THROW(transposeTimes(Q, W), GeometryError);
  Eigen::MatrixXd W10 = Eigen::MatrixXd::Zero(10, 2);
  EXPECT_THROW(addProduct(W10, Q, H, 1.0), GeometryError);  // H has 2 rows, Q 3 columns
  EXPECT_THROW(multiplyInPlace(W10, Eigen::MatrixXd::Zero(3, 3)), GeometryError);
  EXPECT_EQ(transposeTimes(Eigen::MatrixXd::Zero(10, 0), W10).rows(), 0);
}

}  // namespace
}  // namespace meshattn::geometry
