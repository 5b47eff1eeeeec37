#include "train/evaluation_metrics.h"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace meshattn::train {
namespace {

void requireSameShape(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, const char* what) {
  if (a.rows() != b.rows() || a.cols() != b.cols() || a.size() == 0) {
    throw std::invalid_argument(std::string(what) + ": prediction is " + std::to_string(a.rows()) + " x " +
                                std::to_string(a.cols()) + " but truth is " + std::to_string(b.rows()) + " x " +
                                std::to_string(b.cols()) + " (both must be equal and non-empty)");
  }
}

// For each row of A, the distance to the nearest row of B (by blocks of squared-distance GEMMs).
Eigen::VectorXd nearestDistances(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B) {
  Eigen::VectorXd out(A.rows());
  const Eigen::VectorXd b2 = B.rowwise().squaredNorm();
  constexpr Eigen::Index kBlock = 512;
  for (Eigen::Index s = 0; s < A.rows(); s += kBlock) {
    const Eigen::Index n = std::min(kBlock, A.rows() - s);
    const Eigen::MatrixXd block = A.middleRows(s, n);
    Eigen::MatrixXd d2 = (-2.0 * block * B.transpose()).rowwise() + b2.transpose();
    d2.colwise() += block.rowwise().squaredNorm();
    for (Eigen::Index i = 0; i < n; ++i) out(s + i) = std::sqrt(std::max(0.0, d2.row(i).minCoeff()));
  }
  return out;
}

double psnrOf(double mse, double peak) {
  if (mse == 0.0) return std::numeric_limits<double>::infinity();
  return 10.0 * std::log10(peak * peak / mse);
}

}  // namespace

double meanSquaredError(const Eigen::MatrixXd& prediction, const Eigen::MatrixXd& truth) {
  requireSameShape(prediction, truth, "meanSquaredError");
  return (prediction - truth).squaredNorm() / double(truth.size());
}

double psnr(const Eigen::MatrixXd& prediction, const Eigen::MatrixXd& truth) {
  return psnrOf(meanSquaredError(prediction, truth), truth.maxCoeff() - truth.minCoeff());
}

double areaMeanSquaredError(const Eigen::MatrixXd& prediction, const Eigen::MatrixXd& truth,
                            const Eigen::VectorXd& mass) {
  requireSameShape(prediction, truth, "areaMeanSquaredError");
  if (mass.size() != truth.rows() || mass.minCoeff() < 0 || !(mass.sum() > 0)) {
    throw std::invalid_argument("areaMeanSquaredError: " + std::to_string(mass.size()) + " masses for " +
                                std::to_string(truth.rows()) + " rows; they must be non-negative with a positive sum");
  }
  const Eigen::VectorXd per_vertex = (prediction - truth).rowwise().squaredNorm();
  return mass.dot(per_vertex) / (mass.sum() * double(truth.cols()));
}

double areaPsnr(const Eigen::MatrixXd& prediction, const Eigen::MatrixXd& truth, const Eigen::VectorXd& mass) {
  return psnrOf(areaMeanSquaredError(prediction, truth, mass), truth.maxCoeff() - truth.minCoeff());
}

std::vector<double> bandPsnr(const Eigen::MatrixXd& prediction, const Eigen::MatrixXd& truth, int bands) {
  requireSameShape(prediction, truth, "bandPsnr");
  if (bands <= 0 || truth.cols() % bands != 0) {
    throw std::invalid_argument("bandPsnr: " + std::to_string(truth.cols()) + " columns do not split into " +
                                std::to_string(bands) + " equal bands");
  }
  const double peak = truth.maxCoeff() - truth.minCoeff();
  const Eigen::Index width = truth.cols() / bands;
  std::vector<double> out;
  for (int b = 0; b < bands; ++b) {
    const auto error = prediction.middleCols(b * width, width) - truth.middleCols(b * width, width);
    out.push_back(psnrOf(error.squaredNorm() / double(truth.rows() * width), peak));
  }
  return out;
}

PointSetDistances pointSetDistances(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B) {
  if (A.rows() == 0 || B.rows() == 0 || A.cols() != B.cols()) {
    throw std::invalid_argument("pointSetDistances: point sets are " + std::to_string(A.rows()) + " x " +
                                std::to_string(A.cols()) + " and " + std::to_string(B.rows()) + " x " +
                                std::to_string(B.cols()) + " (both non-empty, same dimension)");
  }
  const Eigen::VectorXd ab = nearestDistances(A, B), ba = nearestDistances(B, A);
  return {0.5 * (ab.mean() + ba.mean()), std::max(ab.maxCoeff(), ba.maxCoeff())};
}

double vertexMse(const Eigen::MatrixXd& P, const Eigen::MatrixXd& T, const std::vector<char>& subset) {
  requireSameShape(P, T, "vertexMse");
  if (!subset.empty() && subset.size() != size_t(P.rows())) {
    throw std::invalid_argument("vertexMse: subset has " + std::to_string(subset.size()) + " entries for " +
                                std::to_string(P.rows()) + " vertices");
  }
  double sum = 0;
  int64_t n = 0;
  for (Eigen::Index i = 0; i < P.rows(); ++i) {
    if (!subset.empty() && !subset[size_t(i)]) continue;
    sum += (P.row(i) - T.row(i)).squaredNorm();
    ++n;
  }
  return n ? sum / double(n) : std::numeric_limits<double>::quiet_NaN();
}

double studentT975(int64_t dof) {
  if (dof < 1) throw std::invalid_argument("studentT975: degrees of freedom must be at least 1");
  static constexpr double kTable[] = {12.706205, 4.302653, 3.182446, 2.776445, 2.570582,
                                      2.446912,  2.364624, 2.306004, 2.262157, 2.228139};
  if (dof <= 10) return kTable[dof - 1];
  const double z = 1.959963984540054, v = double(dof), z2 = z * z;
  const double z3 = z2 * z, z5 = z3 * z2, z7 = z5 * z2, z9 = z7 * z2;
  return z + (z3 + z) / (4 * v) + (5 * z5 + 16 * z3 + 3 * z) / (96 * v * v) +
         (3 * z7 + 19 * z5 + 17 * z3 - 15 * z) / (384 * v * v * v) +
         (79 * z9 + 776 * z7 + 1482 * z5 - 1920 * z3 - 945 * z) / (92160 * v * v * v * v);
}

MeanInterval meanInterval95(const std::vector<double>& values) {
  MeanInterval r;
  r.count = int64_t(values.size());
  if (values.empty()) {
    r.mean = r.half_width = std::numeric_limits<double>::quiet_NaN();
    return r;
  }
  for (double x : values) r.mean += x / double(values.size());
  if (values.size() < 2) {
    r.half_width = std::numeric_limits<double>::quiet_NaN();
    return r;
  }
  double squares = 0;
  for (double x : values) squares += (x - r.mean) * (x - r.mean);
  const double sd = std::sqrt(squares / double(values.size() - 1));
  r.half_width = studentT975(r.count - 1) * sd / std::sqrt(double(r.count));
  return r;
}

}  // namespace meshattn::train
