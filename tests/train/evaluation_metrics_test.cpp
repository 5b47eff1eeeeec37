#include "train/evaluation_metrics.h"

#include <gtest/gtest.h>

#include <cmath>

namespace meshattn::train {
namespace {

TEST(EvaluationMetrics, PsnrOfAKnownError) {
  Eigen::MatrixXd truth = Eigen::MatrixXd::Random(50, 4);
  truth(0, 0) = -1.0;
  truth(1, 1) = 1.0;  // range exactly 2
  const Eigen::MatrixXd prediction = truth.array() + 0.1;
  EXPECT_NEAR(meanSquaredError(prediction, truth), 0.01, 1e-12);
  EXPECT_NEAR(psnr(prediction, truth), 10.0 * std::log10(4.0 / 0.01), 1e-9);  // 26.02 dB
  EXPECT_TRUE(std::isinf(psnr(truth, truth)));
  EXPECT_THROW(psnr(prediction.topRows(3), truth), std::invalid_argument);
}

TEST(EvaluationMetrics, BandPsnrOfKnownErrorsPerBand) {
  // 6 columns in 3 bands of 2; errors 0.1, 0.2 and 0 per band; the peak is the whole truth's range 2.
  Eigen::MatrixXd truth = Eigen::MatrixXd::Random(40, 6) * 0.5;
  truth(0, 5) = -1.0;
  truth(1, 5) = 1.0;  // the extremes in the last band: each band still uses the whole range
  Eigen::MatrixXd prediction = truth;
  prediction.middleCols(0, 2).array() += 0.1;
  prediction.middleCols(2, 2).array() -= 0.2;
  const std::vector<double> db = bandPsnr(prediction, truth, 3);
  ASSERT_EQ(db.size(), 3u);
  EXPECT_NEAR(db[0], 10.0 * std::log10(4.0 / 0.01), 1e-9);
  EXPECT_NEAR(db[1], 10.0 * std::log10(4.0 / 0.04), 1e-9);
  EXPECT_TRUE(std::isinf(db[2]));
  // One band is the whole: the same as psnr.
  EXPECT_NEAR(bandPsnr(prediction, truth, 1)[0], psnr(prediction, truth), 1e-12);
  EXPECT_THROW(bandPsnr(prediction, truth, 4), std::invalid_argument);  // 6 columns, 4 bands
  EXPECT_THROW(bandPsnr(prediction, truth, 0), std::invalid_argument);
  EXPECT_THROW(bandPsnr(prediction.leftCols(4), truth, 2), std::invalid_argument);
}

TEST(EvaluationMetrics, ChamferAndHausdorffOfShiftedCopies) {
  // A 10 x 10 grid of spacing 1 and its copy shifted by 0.1: each point's nearest is its own copy.
  Eigen::MatrixXd A(100, 3);
  for (int i = 0; i < 100; ++i) A.row(i) << i % 10, i / 10, 0.0;
  Eigen::MatrixXd B = A;
  B.col(2).array() += 0.1;
  PointSetDistances d = pointSetDistances(A, B);
  EXPECT_NEAR(d.chamfer, 0.1, 1e-12);
  EXPECT_NEAR(d.hausdorff, 0.1, 1e-12);
  // One outlier moved by 5 sets the Hausdorff distance to its distance to the grid.
  B.row(0) << -5.0, 0.0, 0.1;
  d = pointSetDistances(A, B);
  EXPECT_NEAR(d.hausdorff, std::sqrt(25.0 + 0.01), 1e-9);
  EXPECT_THROW(pointSetDistances(A, Eigen::MatrixXd(0, 3)), std::invalid_argument);
}

TEST(EvaluationMetrics, VertexMseOverAllVerticesAndASubset) {
  const Eigen::MatrixXd T = Eigen::MatrixXd::Zero(4, 3);
  Eigen::MatrixXd P = T;
  P(0, 0) = 2.0;  // squared distance 4 on vertex 0 only
  EXPECT_DOUBLE_EQ(vertexMse(P, T), 1.0);
  EXPECT_DOUBLE_EQ(vertexMse(P, T, {1, 1, 0, 0}), 2.0);
  EXPECT_DOUBLE_EQ(vertexMse(P, T, {0, 1, 1, 0}), 0.0);
  EXPECT_TRUE(std::isnan(vertexMse(P, T, {0, 0, 0, 0})));
  EXPECT_THROW(vertexMse(P, T, {1}), std::invalid_argument);
}

// The area-weighted MSE is a quadrature: uniform masses give the per-vertex mean, and a mesh
// whose first half is meshed three times as densely (three vertices of a third of the mass each)
// scores the same error field as the uniform mesh, where the per-vertex mean counts that half 3x.
TEST(EvaluationMetrics, AreaWeightedErrorIsAQuadratureOverTheSurface) {
  Eigen::MatrixXd T = Eigen::MatrixXd::Zero(4, 2), P = T;
  P.row(0).setConstant(1.0);  // error 1 in both channels on the first half (vertex 0)
  const Eigen::VectorXd uniform = Eigen::VectorXd::Constant(4, 0.25);
  EXPECT_DOUBLE_EQ(areaMeanSquaredError(P, T, uniform), meanSquaredError(P, T));
  EXPECT_DOUBLE_EQ(areaMeanSquaredError(P, T, 7.0 * uniform), meanSquaredError(P, T));  // scale-free
  // Two halves of equal area; the first half at three vertices, the second at one.
  Eigen::MatrixXd Td = Eigen::MatrixXd::Zero(4, 2), Pd = Td;
  Pd.topRows(3).setConstant(1.0);
  Eigen::VectorXd dense(4);
  dense << 1.0 / 6, 1.0 / 6, 1.0 / 6, 0.5;
  Eigen::MatrixXd T2 = Eigen::MatrixXd::Zero(2, 2), P2 = T2;
  P2.row(0).setConstant(1.0);
  EXPECT_DOUBLE_EQ(areaMeanSquaredError(Pd, Td, dense),
                   areaMeanSquaredError(P2, T2, Eigen::VectorXd::Constant(2, 0.5)));
  EXPECT_DOUBLE_EQ(areaMeanSquaredError(Pd, Td, dense), 0.5);
  EXPECT_DOUBLE_EQ(meanSquaredError(Pd, Td), 0.75);  // the per-vertex mean depends on the meshing
  T.col(0) << 0.0, 1.0, 2.0, 3.0;                    // range 3
  P = T;
  P(3, 1) = 1.0;
  EXPECT_NEAR(areaPsnr(P, T, uniform), 10.0 * std::log10(9.0 / (0.25 / 2.0)), 1e-12);
  EXPECT_THROW(areaMeanSquaredError(P, T, Eigen::VectorXd::Ones(3)), std::invalid_argument);
  EXPECT_THROW(areaMeanSquaredError(P, T, Eigen::VectorXd::Zero(4)), std::invalid_argument);
  EXPECT_THROW(areaMeanSquaredError(P, T, -uniform), std::invalid_argument);
}

TEST(EvaluationMetrics, StudentQuantilesAndIntervals) {
  // Tabulated t(0.975, dof) (any statistics table): the expansion is within 1e-5 above 10.
  EXPECT_NEAR(studentT975(1), 12.706205, 1e-6);
  EXPECT_NEAR(studentT975(2), 4.302653, 1e-6);
  EXPECT_NEAR(studentT975(10), 2.228139, 1e-6);
  EXPECT_NEAR(studentT975(11), 2.200985, 1e-5);
  EXPECT_NEAR(studentT975(31), 2.039513, 1e-5);
  EXPECT_NEAR(studentT975(100), 1.983972, 1e-5);
  EXPECT_NEAR(studentT975(100000), 1.959988, 1e-5);
  EXPECT_THROW(studentT975(0), std::invalid_argument);
  // 1, 2, 3: mean 2, s.d. 1, half-width t(0.975, 2) / sqrt(3).
  const MeanInterval m = meanInterval95({1, 2, 3});
  EXPECT_EQ(m.count, 3);
  EXPECT_NEAR(m.mean, 2.0, 1e-15);
  EXPECT_NEAR(m.half_width, 4.302653 / std::sqrt(3.0), 1e-6);
  EXPECT_TRUE(std::isnan(meanInterval95({5}).half_width));
  EXPECT_EQ(meanInterval95({5}).mean, 5.0);
  EXPECT_TRUE(std::isnan(meanInterval95({}).mean));
}

}  // namespace
}  // namespace meshattn::train
