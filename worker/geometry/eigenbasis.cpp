#include "worker/geometry/eigenbasis.h"

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>
#include <string>

#include "worker/geometry/dense_eigen.h"
#include "worker/geometry/geometry_error.h"
#include "worker/geometry/scoped_omp_threads.h"
#include "worker/geometry/scratch_buffer.h"
#include "worker/geometry/sparse_cholesky.h"
#include "worker/geometry/tall_skinny_products.h"

namespace meshattn::geometry {
namespace {

// Krylov bases up to this size stay with their thread between calls (scratch_buffer.h): 37 MB at
// 10k vertices took 0.06-0.1 s of first-touch page faults per call when allocated anew.
constexpr size_t kRetainedBasisBytes = size_t{512} << 20;

// Ritz pairs computed by a Rayleigh-Ritz check that only steers the schedule.
constexpr int64_t kProbePairs = 16;

Eigen::VectorXd positiveMass(const Eigen::VectorXd& M) {
  Eigen::VectorXd m = M;
  const double floor = 1e-8 * std::max(M.mean(), 1e-300);
  for (Eigen::Index i = 0; i < m.size(); ++i) m[i] = std::max(m[i], floor);
  return m;
}

Eigen::MatrixXd randomBlock(int64_t n, int64_t b, std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  Eigen::MatrixXd X(n, b);
  for (Eigen::Index j = 0; j < X.cols(); ++j)
    for (Eigen::Index i = 0; i < X.rows(); ++i) X(i, j) = normal(rng);
  return X;
}

// Block Gram-Schmidt of W against the orthonormal columns of Q; returns the coefficients C with
// W_in = Q C + W_out. The newest `local` columns (the previous two Lanczos blocks, which carry almost
// all of W) go first; then one pass over all of Q; a second full pass runs only when that pass
// removed most of some column (the DGKS criterion), so most blocks cost one pass instead of two.
Eigen::MatrixXd orthogonalize(const Eigen::Ref<const Eigen::MatrixXd>& Q, Eigen::MatrixXd& W, int64_t local) {
  Eigen::MatrixXd C = Eigen::MatrixXd::Zero(Q.cols(), W.cols());
  if (Q.cols() == 0) return C;
  local = std::min<int64_t>(local, Q.cols());
  const auto recent = Q.rightCols(local);
  Eigen::MatrixXd H = transposeTimes(recent, W);
  addProduct(W, recent, H, -1.0);
  C.bottomRows(local) += H;
  for (int pass = 0; pass < 2; ++pass) {
    const Eigen::RowVectorXd before = W.colwise().norm();
    H = transposeTimes(Q, W);
    addProduct(W, Q, H, -1.0);
    C += H;
    const Eigen::RowVectorXd after = W.colwise().norm();
    if ((after.array() >= 0.5 * before.array()).all()) break;
  }
  return C;
}

// Orthonormalises W in place by Cholesky QR and returns R with W_in = W_out R. The Gram matrix is
// scaled to unit diagonal first, so that the rank test does not depend on the columns' scales
// (they span many orders of magnitude under shift-invert). One pass leaves W orthonormal to about
// eps * cond(U)^2; a second runs only for ill-conditioned blocks. Returns false when W is
// numerically rank deficient.
bool cholQR(Eigen::MatrixXd& W, Eigen::MatrixXd& R) {
  R = Eigen::MatrixXd::Identity(W.cols(), W.cols());
  for (int pass = 0; pass < 2; ++pass) {
    const Eigen::MatrixXd G = transposeTimes(W, W);
    const Eigen::VectorXd d = G.diagonal().cwiseSqrt();
    if (!(d.minCoeff() > 0.0) || !d.allFinite()) return false;
    const Eigen::VectorXd inverse = d.cwiseInverse();
    const Eigen::MatrixXd normalised = inverse.asDiagonal() * G * inverse.asDiagonal();
    Eigen::LLT<Eigen::MatrixXd> llt(normalised);
    if (llt.info() != Eigen::Success) return false;
    const Eigen::MatrixXd U = llt.matrixU();
    if (!(U.diagonal().minCoeff() > 1e-7)) return false;
    // W D^-1 U^-1 as one small GEMM in place (a right-side triangular solve does not reach BLAS-3).
    const Eigen::MatrixXd Uinv = U.triangularView<Eigen::Upper>().solve(Eigen::MatrixXd::Identity(U.rows(), U.cols()));
    multiplyInPlace(W, inverse.asDiagonal() * Uinv);
    R = U * d.asDiagonal() * R;
    if (U.diagonal().minCoeff() > 1e-2) break;
  }
  return true;
}

Eigenbasis denseEigenbasis(const SparseMatrix& L, const Eigen::VectorXd& m, int k) {
  const Eigen::VectorXd inv_sqrt = m.array().rsqrt();
  const Eigen::MatrixXd A = inv_sqrt.asDiagonal() * Eigen::MatrixXd(L) * inv_sqrt.asDiagonal();
  DenseEigenpairs pairs = symmetricEigen(A, 0, k - 1);
  Eigenbasis out;
  out.values = pairs.values;
  out.vectors = inv_sqrt.asDiagonal() * pairs.vectors;
  return out;
}

}  // namespace

Eigenbasis computeEigenbasis(const SparseMatrix& L, const Eigen::VectorXd& M, const EigenbasisOptions& options,
                             const Progress& progress) {
  const int64_t n = L.rows();
  if (L.cols() != n || M.size() != n) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument, "eigenbasis: L is " + std::to_string(n) + " x " +
                                                                 std::to_string(L.cols()) + " but M has " +
                                                                 std::to_string(M.size()) + " entries");
  }
  if (options.k < 1) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument,
                        "eigenbasis: k must be at least 1, got " + std::to_string(options.k));
  }
  if (options.block_size < 1) {
    throw GeometryError(GeometryErrorKind::kInvalidArgument, "eigenbasis: block_size must be at least 1");
  }
  const int k = static_cast<int>(std::min<int64_t>(options.k, n));
  const Eigen::VectorXd m = positiveMass(M);
  progress.check("eigenpairs", 0.0);

  Eigenbasis out;
  if (n <= options.dense_below || n <= 2 * static_cast<int64_t>(k) + 2 * options.block_size) {
    out = denseEigenbasis(L, m, k);
  } else {
    // Narrow blocks for few eigenpairs: a block Krylov space of m vectors has polynomial degree m/b.
    const int b = std::clamp(k / 4, std::min(4, options.block_size), options.block_size);
    int64_t max_basis = options.max_basis > 0 ? options.max_basis : std::max<int64_t>(8 * k, k + 32 * b);
    max_basis = std::min<int64_t>(max_basis, n - b);
    const int max_blocks = static_cast<int>(max_basis / b);

    // Shift below the spectrum: sigma = -1e-6 * (average diagonal of M^-1 L), a tiny fraction of
    // every nonzero eigenvalue yet enough to make L - sigma M positive definite.
    const double scale = (L.diagonal().array() / m.array()).mean();
    const double sigma = -1e-6 * scale;
    SparseMatrix K = L;
    K.diagonal() -= sigma * m;
    SparseCholesky factor(K);
    out.factor_nonzeros = factor.factorNonzeros();
    const Eigen::VectorXd sqrt_m = m.array().sqrt();
    progress.check("eigenpairs", 0.05);

    std::mt19937_64 rng(options.seed);
    // The basis Q and the projection T start at the size most problems need (4k + 4b: 440-472
    // vectors were used at k = 128 on spheres) and grow by half when a problem needs more; Q lives
    // in the thread's retained scratch buffer.
    const Eigen::Index max_columns = static_cast<Eigen::Index>(max_blocks + 1) * b;
    Eigen::Index capacity = std::min<Eigen::Index>(max_columns, (4 * k + 4 * b + b - 1) / b * b);
    ScratchBuffer storage(ScratchSlot::kKrylovBasis, sizeof(double) * n * capacity, kRetainedBasisBytes);
    Eigen::Map<Eigen::MatrixXd> Q(storage.data(), n, capacity);
    Eigen::MatrixXd T = Eigen::MatrixXd::Zero(capacity, capacity);
    {
      Eigen::MatrixXd W = randomBlock(n, b, rng), R;
      if (!cholQR(W, R)) throw GeometryError(GeometryErrorKind::kNumerical, "eigenbasis: bad start block");
      Q.leftCols(b) = W;
    }
    bool converged = false;
    int blocks = 0;
    int64_t next_check = 0;
    int64_t last_check_size = 0;
    double last_worst = 0.0;
    bool expect_convergence = false;
    Eigen::MatrixXd ritz_vectors;
    Eigen::VectorXd ritz_values;
    for (int j = 0; j < max_blocks && !converged; ++j) {
      // W = S Q_j
      Eigen::MatrixXd W = sqrt_m.asDiagonal() * factor.solve(sqrt_m.asDiagonal() * Q.middleCols(j * b, b));

      out.solves += b;
      const auto basis = Q.leftCols((j + 1) * b);
      T.block(0, j * b, (j + 1) * b, b) = orthogonalize(basis, W, 2 * b);

      Eigen::MatrixXd R;
      if (!cholQR(W, R)) {
        // Breakdown (an invariant subspace was found): continue from fresh directions. The
        // coupling to them is what is left of W, i.e. numerically zero.
        Eigen::MatrixXd fresh = randomBlock(n, b, rng);
        orthogonalize(basis, fresh, 2 * b);
        if (!cholQR(fresh, R)) throw GeometryError(GeometryErrorKind::kNumerical, "eigenbasis: breakdown");
        R = fresh.transpose() * W;
        W = fresh;
      }
      if (capacity < (j + 2) * b) {
        capacity = std::min<Eigen::Index>(max_columns, (capacity * 3 / 2 + b - 1) / b * b);
        ScratchBuffer grown(ScratchSlot::kKrylovBasis, sizeof(double) * n * capacity, kRetainedBasisBytes);
        std::memcpy(grown.data(), storage.data(), sizeof(double) * n * (j + 1) * b);
        storage.swap(grown);  // the smaller buffer goes back to the thread's slot with `grown`
        new (&Q) Eigen::Map<Eigen::MatrixXd>(storage.data(), n, capacity);  // Eigen's way to re-point a Map
        T.conservativeResizeLike(Eigen::MatrixXd::Zero(capacity, capacity));
      }
      Q.middleCols((j + 1) * b, b) = W;
      T.block((j + 1) * b, j * b, b, b) = R;
      blocks = j + 1;

      const int64_t size = static_cast<int64_t>(blocks) * b;
      progress.check("eigenpairs", 0.05 + 0.9 * std::min(1.0, static_cast<double>(size) / (3.5 * k)));
      // Rayleigh-Ritz costs O(m^3): it runs at 3k vectors (k = 128 needed 3.6-4.5k on spheres), then
      // where the decay of the residual seen so far predicts convergence.
      if (size < std::min<int64_t>(max_basis, 3 * k) || (size < next_check && j + 1 < max_blocks)) continue;

      // Rayleigh-Ritz on the symmetric projection T_m (m = size). A check that only steers the
      // schedule computes the kProbePairs slowest pairs (the smallest theta among the wanted ones:
      // convergence runs from the largest theta down), a third of the cost of all k; the decision
      // to stop always rests on all k pairs.
      Eigen::MatrixXd Tm = T.topLeftCorner(size, size);
      Tm = 0.5 * (Tm + Tm.transpose()).eval();
      DenseEigenpairs ritz;
      const auto worstResidual = [&](int64_t count) {
        {
          ScopedOmpThreads single(1);  // LAPACK on a few hundred rows: 15-20% faster on one thread here
          ritz = symmetricEigen(Tm, size - k, size - k + count - 1);  // the `count` smallest of the k largest theta
        }
        // Residual of pair i: |B_last Y(last block, i)|.
        const Eigen::MatrixXd coupling = R * ritz.vectors.bottomRows(b);
        double worst = 0.0;
        for (int64_t i = 0; i < count; ++i) worst = std::max(worst, coupling.col(i).norm() / std::abs(ritz.values[i]));
        return worst;
      };
      const bool last = j + 1 == max_blocks;
      const int64_t probe = std::min<int64_t>(k, kProbePairs);
      const bool probing = !expect_convergence && !last && probe < k;
      double worst = probing ? worstResidual(probe) : 0.0;
      const bool full = !probing || worst <= options.tolerance;
      if (full) worst = worstResidual(k);
      out.max_residual = worst;

      if (full && (worst <= options.tolerance || last)) {
        converged = worst <= options.tolerance;
        ritz_vectors = ritz.vectors;
        ritz_values = ritz.values;
        break;
      }
      // The residual falls faster and faster as the basis grows, so extrapolating the last rate
      // overestimates the vectors still needed: rounded up to a block, the next check lands on the
      // first converged size or one block after it.
      const int64_t max_step = std::max<int64_t>(2 * b, k / 2);
      int64_t step = std::max<int64_t>(b, k / 4);
      expect_convergence = false;
      if (last_check_size > 0 && worst < last_worst) {
        const double rate = std::log(last_worst / worst) / static_cast<double>(size - last_check_size);
        const double needed = std::ceil(std::log(worst / options.tolerance) / rate / b) * b;
        step = std::clamp<int64_t>(static_cast<int64_t>(needed), b, max_step);
        expect_convergence = needed <= static_cast<double>(max_step);  // the next check should be the last
      }
      last_check_size = size;
      last_worst = worst;
      next_check = size + step;
    }
    if (!converged) {
      throw GeometryError(GeometryErrorKind::kNumerical,
                          "eigenbasis: " + std::to_string(k) + " eigenpairs did not converge within a basis of " +
                              std::to_string(static_cast<int64_t>(blocks) * b) + " vectors (worst residual " +
                              std::to_string(out.max_residual) + ")");
    }
    out.basis_size = blocks * b;
    // Ritz vectors, largest theta first = smallest lambda first.
    const Eigen::MatrixXd Y = ritz_vectors.rowwise().reverse();
    out.vectors = Eigen::MatrixXd::Zero(n, k);  // one #V x k allocation, scaled in place
    addProduct(out.vectors, Q.leftCols(out.basis_size), Y, 1.0);
    out.vectors.array().colwise() /= sqrt_m.array();
    // lambda = sigma + 1/theta, ascending because theta was descending. With every residual below
    // the tolerance this is as accurate as a Rayleigh quotient, without an #V x k sparse product.
    out.values = (sigma + ritz_values.reverse().array().inverse()).matrix();
  }
  for (Eigen::Index i = 0; i < out.values.size(); ++i) out.values[i] = std::max(out.values[i], 0.0);
  requireFinite(out.values, "eigenvalues");
  requireFinite(out.vectors, "eigenvectors");
  progress.check("eigenpairs", 1.0);
  return out;
}

}  // namespace meshattn::geometry
