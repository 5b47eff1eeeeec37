// The evaluation metrics of the paper's tables, on plain arrays.
//
// - meanSquaredError: mean over all entries of (prediction - truth)^2;
// - psnr: 10 log10(peak^2 / MSE), peak the truth's range (max - min over all entries), so a
//   signal and its prediction scaled together keep their PSNR; +inf for an exact prediction;
// - areaMeanSquaredError / areaPsnr: the same with each vertex weighted by its lumped mass (its
//   share of the area), a quadrature of the squared error over the surface: unlike the per-vertex
//   mean it does not change when one half of a surface is meshed more densely than the other;
// - bandPsnr: the PSNR of each of `bands` equal contiguous groups of columns (eigenfunctions in
//   order of frequency), each against the peak of the whole truth, so a band's dB and the whole's
//   compare directly and a gap between two models in one band is their MSE ratio there;
// - chamfer / hausdorff between point sets (the vertices of two meshes): symmetric mean and max of
//   the nearest-neighbour distances, in the points' units (not squared);
// - vertexMse: mean over vertices of the squared distance between matching rows, optionally over a
//   subset (the finger vertices).
// Mismatched shapes throw std::invalid_argument naming both.
#pragma once

#include <Eigen/Core>
#include <vector>

namespace meshattn::train {

double meanSquaredError(const Eigen::MatrixXd& prediction, const Eigen::MatrixXd& truth);
double psnr(const Eigen::MatrixXd& prediction, const Eigen::MatrixXd& truth);
// mass: #V, non-negative with a positive sum (std::invalid_argument otherwise).
double areaMeanSquaredError(const Eigen::MatrixXd& prediction, const Eigen::MatrixXd& truth,
                            const Eigen::VectorXd& mass);
double areaPsnr(const Eigen::MatrixXd& prediction, const Eigen::MatrixXd& truth, const Eigen::VectorXd& mass);
// [bands] dB. `bands` must divide the column count (std::invalid_argument otherwise).
std::vector<double> bandPsnr(const Eigen::MatrixXd& prediction, const Eigen::MatrixXd& truth, int bands);

struct PointSetDistances {
  double chamfer = 0;    // (mean_a min_b |a - b| + mean_b min_a |a - b|) / 2
  double hausdorff = 0;  // max(max_a min_b |a - b|, max_b min_a |a - b|)
};
// A: #A x 3, B: #B x 3, neither empty.
PointSetDistances pointSetDistances(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B);

// P, T: #V x 3. `subset` (0/1 per vertex) empty: every vertex. NaN for an empty subset.
double vertexMse(const Eigen::MatrixXd& P, const Eigen::MatrixXd& T, const std::vector<char>& subset = {});

// The two-sided 95% quantile of Student's t with `dof` >= 1 degrees of freedom: tabulated to 1e-6
// up to 10, Cornish-Fisher's expansion about the normal quantile above (within 1e-5 there).
double studentT975(int64_t dof);

// The mean of paired differences and the half-width of its 95% interval, t s / sqrt(n) with the
// sample standard deviation s (NaN half-width for fewer than 2 values, NaN mean for none).
struct MeanInterval {
  double mean = 0, half_width = 0;
  int64_t count = 0;
};
MeanInterval meanInterval95(const std::vector<double>& values);

}  // namespace meshattn::train
