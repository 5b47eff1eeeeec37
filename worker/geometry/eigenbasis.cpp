#include "worker/geometry/eigenbasis.h"

#include <omp.h>
#include <sys/mman.h>

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "worker/geometry/dense_eigen.h"
#include "worker/geometry/geometry_error.h"
#include "worker/geometry/sparse_cholesky.h"

namespace meshattn::geometry {
namespace {

// Asks the kernel to back a large buffer with 2 MiB pages: the Krylov basis is written one block
// at a time, and on a virtual machine every 4 KiB first-touch fault costs microseconds.
void adviseHugePages(double* data, size_t count) {
  constexpr uintptr_t kHuge = uintptr_t{2} << 20;
  const uintptr_t begin = (reinterpret_cast<uintptr_t>(data) + kHuge - 1) & ~(kHuge - 1);
  const uintptr_t end = (reinterpret_cast<uintptr_t>(data + count)) & ~(kHuge - 1);
  if (end > begin) ::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
}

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

// Tall-skinny products split by rows over the threads, one BLAS thread each: OpenBLAS does not
// split the long inner dimension of Q^T W, and the row split ran 40% faster at 41k x 576 x 16.
// `fn(thread, first_row, rows)` runs once per thread on its share of n rows.
template <typename Fn>
int forRowShares(Eigen::Index n, Fn&& fn) {
  const int threads = std::max(1, omp_get_max_threads());
#pragma omp parallel num_threads(threads)
  {
    const int t = omp_get_thread_num();
    const Eigen::Index r0 = n * t / threads, r1 = n * (t + 1) / threads;
    omp_set_num_threads(1);  // this thread's BLAS calls run single-threaded
    fn(t, r0, r1 - r0);
  }
  return threads;
}

// Q^T W.
Eigen::MatrixXd transposeTimes(const Eigen::Ref<const Eigen::MatrixXd>& Q, const Eigen::Ref<const Eigen::MatrixXd>& W) {
  std::vector<Eigen::MatrixXd> parts(std::max(1, omp_get_max_threads()));
  const int threads = forRowShares(Q.rows(), [&](int t, Eigen::Index r0, Eigen::Index rows) {
    parts[t].noalias() = Q.middleRows(r0, rows).transpose() * W.middleRows(r0, rows);
  });
  for (int t = 1; t < threads; ++t) parts[0] += parts[t];
  return parts[0];
}

// W += scale * Q H.
void addProduct(Eigen::MatrixXd& W, const Eigen::Ref<const Eigen::MatrixXd>& Q, const Eigen::MatrixXd& H, double scale) {
  forRowShares(Q.rows(), [&](int, Eigen::Index r0, Eigen::Index rows) {
    W.middleRows(r0, rows).noalias() += scale * (Q.middleRows(r0, rows) * H);
  });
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

// Orthonormalises W in place (Cholesky QR, twice, on column-normalised W so that the rank test is
// independent of the columns' scales, which span many orders of magnitude under shift-invert) and
// returns R with W_in = W_out R. Returns false when W is numerically rank deficient.
bool cholQR(Eigen::MatrixXd& W, Eigen::MatrixXd& R) {
  R = Eigen::MatrixXd::Identity(W.cols(), W.cols());
  for (int pass = 0; pass < 2; ++pass) {
    const Eigen::VectorXd d = W.colwise().norm().transpose();
    if (!(d.minCoeff() > 0.0) || !d.allFinite()) return false;
    W = W * d.cwiseInverse().asDiagonal();
    Eigen::MatrixXd G = transposeTimes(W, W);
    Eigen::LLT<Eigen::MatrixXd> llt(G);
    if (llt.info() != Eigen::Success) return false;
    Eigen::MatrixXd U = llt.matrixU();
    if (!(U.diagonal().minCoeff() > 1e-7)) return false;
    // W U^-1 as a GEMM with the small inverse (a right-side triangular solve does not reach BLAS-3).
    const Eigen::MatrixXd Uinv = U.triangularView<Eigen::Upper>().solve(Eigen::MatrixXd::Identity(U.rows(), U.cols()));
    Eigen::MatrixXd product = Eigen::MatrixXd::Zero(W.rows(), W.cols());
    addProduct(product, W, Uinv, 1.0);  // W U^-1
    W = std::move(product);
    R = U * d.asDiagonal() * R;
    // One pass leaves W orthonormal to about eps * cond(U)^2; a second runs only for ill-conditioned blocks.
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
    throw GeometryError(GeometryErrorKind::kInvalidArgument, "eigenbasis: k must be at least 1, got " +
                                                                 std::to_string(options.k));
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
    int64_t max_basis = options.max_basis > 0 ? options.max_basis
                                              : std::max<int64_t>(8 * k, k + 32 * b);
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
    Eigen::MatrixXd Q(n, static_cast<Eigen::Index>(max_blocks + 1) * b);
    adviseHugePages(Q.data(), static_cast<size_t>(Q.size()));
    Eigen::MatrixXd T = Eigen::MatrixXd::Zero(Q.cols(), Q.cols());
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
      Q.middleCols((j + 1) * b, b) = W;
      T.block((j + 1) * b, j * b, b, b) = R;
      blocks = j + 1;

      const int64_t size = static_cast<int64_t>(blocks) * b;
      progress.check("eigenpairs", 0.05 + 0.9 * std::min(1.0, static_cast<double>(size) / (2.5 * k)));
      // Rayleigh-Ritz costs O(m^3): it runs at 2k vectors, then where the geometric decay of the
      // residual seen so far predicts convergence (one block early, to be safe).
      if (size < std::min<int64_t>(max_basis, 5 * k / 2) || (size < next_check && j + 1 < max_blocks)) continue;

      // Rayleigh-Ritz on the symmetric projection T_m (m = size).
      Eigen::MatrixXd Tm = T.topLeftCorner(size, size);
      Tm = 0.5 * (Tm + Tm.transpose()).eval();
      DenseEigenpairs ritz = symmetricEigen(Tm, size - k, size - 1);  // the k largest theta
      // Residual of pair i: |B_last Y(last block, i)|.
      const Eigen::MatrixXd coupling = R * ritz.vectors.bottomRows(b);
      double worst = 0.0;
      for (int i = 0; i < k; ++i) {
        const double theta = ritz.values[i];
        worst = std::max(worst, coupling.col(i).norm() / std::abs(theta));
      }
      out.max_residual = worst;
     
      if (worst <= options.tolerance || j + 1 == max_blocks) {
        converged = worst <= options.tolerance;
        ritz_vectors = ritz.vectors;
        ritz_values = ritz.values;
        break;
      }
      const int64_t min_step = std::max<int64_t>(b, k / 4), max_step = std::max<int64_t>(2 * b, k / 2);
      int64_t step = min_step;
      if (last_check_size > 0 && worst < last_worst) {
        const double rate = std::log(last_worst / worst) / static_cast<double>(size - last_check_size);
        const double needed = std::log(worst / options.tolerance) / rate;
        step = std::clamp<int64_t>(static_cast<int64_t>(needed) - b, min_step, max_step);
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
    const Eigen::MatrixXd Y = ritz_vectors.rowwise().reverse();  // materialised: the GEMM below goes to BLAS
    out.vectors.noalias() = Q.leftCols(out.basis_size) * Y;  // one #V x k allocation, scaled in place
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
