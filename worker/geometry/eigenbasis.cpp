#include "worker/geometry/eigenbasis.h"

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>
#include <string>

#include "worker/geometry/connected_components.h"
#include "worker/geometry/dense_eigen.h"
#include "worker/geometry/geometry_error.h"
#include "worker/geometry/scoped_omp_threads.h"
#include "worker/geometry/scratch_buffer.h"
#include "worker/geometry/sparse_cholesky.h"
#include "worker/geometry/tall_skinny_products.h"

namespace meshattn::geometry {
namespace {

// Krylov bases up to this size stay with their thread between calls (scratch_buffer.h), so a
// worker's steady-state eigensolves fault in no new pages.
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
Eigen::MatrixXd orthogonalize(const Eigen::Ref<const Eigen::MatrixXd>& Q, Eigen::MatrixXd& W, int64_t local,
                              double semi_orthogonality = 0.0, bool* skipped = nullptr) {
  Eigen::MatrixXd C = Eigen::MatrixXd::Zero(Q.cols(), W.cols());
  if (skipped) *skipped = false;
  if (Q.cols() == 0) return C;
  local = std::min<int64_t>(local, Q.cols());
  const auto recent = Q.rightCols(local);
  Eigen::MatrixXd H = transposeTimes(recent, W);
  addProduct(W, recent, H, -1.0);
  C.bottomRows(local) += H;
  for (int pass = 0; pass < 2; ++pass) {
    const Eigen::RowVectorXd before = W.colwise().norm();
    H = transposeTimes(Q, W);
    if (pass == 0 && semi_orthogonality > 0.0 && Q.cols() > local) {
      // What the older blocks still hold of W, against W's smallest singular value (the most the
      // normalisation after this can amplify it by): below the bound the new block is kept
      // semi-orthogonal to them without the subtraction's second pass over the basis.
      const Eigen::MatrixXd gram = transposeTimes(W, W);
      const double smallest = std::sqrt(
          std::max(0.0, Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(gram, Eigen::EigenvaluesOnly).eigenvalues()(0)));
      const double older = H.topRows(Q.cols() - local).norm();
      if (smallest > 0.0 && older <= semi_orthogonality * smallest) {
        // The newest blocks' remainders are subtracted exactly, as always.
        const Eigen::MatrixXd newest = H.bottomRows(local);
        addProduct(W, recent, newest, -1.0);
        C.bottomRows(local) += newest;
        if (skipped) *skipped = true;
        break;
      }
    }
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

// Narrow blocks for few eigenpairs: a block Krylov space of m vectors has polynomial degree m/b.
int blockWidth(int k, const EigenbasisOptions& options) {
  return std::clamp(k / 4, std::min(4, options.block_size), options.block_size);
}

// The basis starts at the size most problems need, 4k + 4b (a little above the sizes at which
// k = 128 converges on meshes, docs/performance.md), rounded up to whole blocks.
int64_t initialBasisColumns(int k, int b) { return (4 * int64_t{k} + 4 * b + b - 1) / b * b; }

// The null space of L: one constant per connected component of L's graph (vertices joined by a
// nonzero off-diagonal weight). In the mass-symmetrised space its orthonormal basis is
//   u_c(v) = sqrt(m_v) / sqrt(mass of c)  for v in component c, 0 elsewhere,
// kept as a label and a weight per vertex rather than as #V x #C columns. Block Lanczos cannot
// resolve an eigenvalue of multiplicity above its block width (a 151-piece scan has 151 zero
// modes), so these are deflated: returned exactly, and projected out of every Krylov block.
struct NullSpace {
  std::vector<int32_t> component;  // #V
  Eigen::VectorXd weight;          // #V: u_c(v)
  std::vector<int32_t> by_mass;    // components, largest mass first (ties: first vertex)
  int32_t count = 0;

  NullSpace(const SparseMatrix& L, const Eigen::VectorXd& m) : component(m.size()), weight(m.size()) {
    const int64_t n = m.size();
    DisjointSets sets(n);
    for (int64_t col = 0; col < L.outerSize(); ++col)
      for (SparseMatrix::InnerIterator it(L, col); it; ++it)
        if (it.row() != col && it.value() != 0.0) sets.unite(it.row(), col);
    std::vector<int32_t> label_of_root(n, -1);
    std::vector<double> mass;
    for (int64_t v = 0; v < n; ++v) {
      int32_t& label = label_of_root[sets.find(v)];
      if (label < 0) {
        label = count++;
        mass.push_back(0.0);
      }
      component[v] = label;
      mass[label] += m[v];
    }
    for (int64_t v = 0; v < n; ++v) weight[v] = std::sqrt(m[v] / mass[component[v]]);
    by_mass.resize(count);
    for (int32_t c = 0; c < count; ++c) by_mass[c] = c;
    std::stable_sort(by_mass.begin(), by_mass.end(), [&](int32_t a, int32_t b) { return mass[a] > mass[b]; });
  }

  // W -= U (U^T W) for the symmetrised basis U, in O(#V * cols).
  void projectOut(Eigen::MatrixXd& W) const {
    Eigen::VectorXd c(count);
    for (Eigen::Index j = 0; j < W.cols(); ++j) {
      c.setZero();
      for (Eigen::Index v = 0; v < W.rows(); ++v) c[component[v]] += weight[v] * W(v, j);
      for (Eigen::Index v = 0; v < W.rows(); ++v) W(v, j) -= weight[v] * c[component[v]];
    }
  }

  // The first `k` zero modes (largest components first) as M-orthonormal columns of X from `first`.
  void writeZeroModes(Eigen::MatrixXd& X, int k, const Eigen::VectorXd& sqrt_m) const {
    for (int i = 0; i < k; ++i) {
      const int32_t c = by_mass[i];
      for (Eigen::Index v = 0; v < X.rows(); ++v) X(v, i) = component[v] == c ? weight[v] / sqrt_m[v] : 0.0;
    }
  }
};

// Whether the constants are in L's kernel (every row sums to zero, as for any Laplacian), to
// rounding: then the null space is known and deflated.
bool rowSumsVanish(const SparseMatrix& L) {
  const Eigen::VectorXd sums = L * Eigen::VectorXd::Ones(L.cols());
  const double scale = L.diagonal().cwiseAbs().maxCoeff();
  return sums.cwiseAbs().maxCoeff() <= 1e-10 * std::max(scale, 1e-300);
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

// The Lanczos basis Q (in the thread's retained scratch buffer) and the block tridiagonal
// projection T. They start at the size most problems need (initialBasisColumns) and grow by half
// when a problem needs more.
class KrylovBasis {
 public:
  KrylovBasis(int64_t n, int b, Eigen::Index max_columns, Eigen::Index initial)
      : n_(n),
        b_(b),
        max_columns_(max_columns),
        capacity_(std::min(max_columns, initial)),
        storage_(ScratchSlot::kKrylovBasis, sizeof(double) * n * capacity_, kRetainedBasisBytes),
        Q(storage_.data(), n, capacity_),
        T(Eigen::MatrixXd::Zero(capacity_, capacity_)) {}

  // Room for `columns` vectors, keeping the first `used`.
  void reserve(Eigen::Index columns, Eigen::Index used) {
    if (capacity_ >= columns) return;
    capacity_ = std::min<Eigen::Index>(max_columns_, (capacity_ * 3 / 2 + b_ - 1) / b_ * b_);
    ScratchBuffer grown(ScratchSlot::kKrylovBasis, sizeof(double) * n_ * capacity_, kRetainedBasisBytes);
    std::memcpy(grown.data(), storage_.data(), sizeof(double) * n_ * used);
    storage_.swap(grown);  // the smaller buffer goes back to the thread's slot with `grown`
    new (&Q) Eigen::Map<Eigen::MatrixXd>(storage_.data(), n_, capacity_);  // Eigen's way to re-point a Map
    T.conservativeResizeLike(Eigen::MatrixXd::Zero(capacity_, capacity_));
  }

 private:
  int64_t n_;
  int b_;
  Eigen::Index max_columns_, capacity_;
  ScratchBuffer storage_;

 public:
  Eigen::Map<Eigen::MatrixXd> Q;
  Eigen::MatrixXd T;
};

// Partial reorthogonalisation measures how much of a new block lies in the older blocks (all but
// the two newest, which every step orthogonalises against) through a random sketch of them,
//   Z = sum_i Q_i Xi_i   (#V x p, Xi_i b x p Gaussian with variance 1/p),
// so that |Z^T v| estimates |Q_old^T v| for each new column v: p sketch columns cost two #V x b x p
// products a step instead of a pass over the whole #V x m basis. The estimate is a measurement,
// so it includes the solve's own rounding, which grows along the converged Ritz vectors (Simon's
// omega recurrence, which carries the loss from the tridiagonal coefficients alone, models only
// the products' rounding, and under shift-invert fell behind the measured loss once most of a
// small mesh's wanted pairs had converged). With p = 16, |Z^T v|^2 / |Q_old^T v|^2 is chi^2_16 / 16,
// below 1/9 with probability 4e-6, so three times |Z^T v| is compared with the bound (a miss
// of that size leaves a share of a few times the bound, still far below where Ritz values suffer).
class BasisSketch {
 public:
  static constexpr int kColumns = 16;
  static constexpr double kSafety = 3.0;

  BasisSketch(int64_t n, uint64_t seed) : Z_(Eigen::MatrixXd::Zero(n, kColumns)), rng_(seed) {}

  // Adds a block of the basis (#V x b) to the sketch.
  void add(const Eigen::Ref<const Eigen::MatrixXd>& block) {
    std::normal_distribution<double> normal(0.0, 1.0 / std::sqrt(static_cast<double>(kColumns)));
    Eigen::MatrixXd Xi(block.cols(), kColumns);
    for (Eigen::Index c = 0; c < Xi.cols(); ++c)
      for (Eigen::Index r = 0; r < Xi.rows(); ++r) Xi(r, c) = normal(rng_);
    addProduct(Z_, block, Xi, 1.0);
  }

  // An upper estimate of the largest |Q_old^T v| over the columns v of V.
  double largestShare(const Eigen::MatrixXd& V) const {
    return kSafety * transposeTimes(Z_, V).colwise().norm().maxCoeff();
  }

 private:
  Eigen::MatrixXd Z_;
  std::mt19937_64 rng_;
};

// How the blocks are kept orthogonal: the options' mode and bound, for kPartial the sketch of the
// blocks older than the two newest, and the count of blocks that did not pass over them.
struct Orthogonality {
  Reorthogonalization mode;
  double bound;
  BasisSketch sketch;
  int sketched_blocks = 0;
  int skipped = 0;
};

// W orthogonalised against the newest `local` columns of Q only, twice (classical Gram-Schmidt
// with one re-pass: S Q_j is mostly along Q_j, and one pass would leave rounding of that size).
// Returns the coefficients over all of Q (zero above the local ones).
Eigen::MatrixXd orthogonalizeLocally(const Eigen::Ref<const Eigen::MatrixXd>& Q, Eigen::MatrixXd& W, int64_t local) {
  Eigen::MatrixXd C = Eigen::MatrixXd::Zero(Q.cols(), W.cols());
  local = std::min<int64_t>(local, Q.cols());
  const auto recent = Q.rightCols(local);
  for (int pass = 0; pass < 2; ++pass) {
    const Eigen::MatrixXd H = transposeTimes(recent, W);
    addProduct(W, recent, H, -1.0);
    C.bottomRows(local) += H;
  }
  return C;
}

// On breakdown (an invariant subspace was found) the step continues from fresh directions; the
// coupling to them is what is left of W, i.e. numerically zero.
Eigen::MatrixXd freshBlock(const Eigen::Ref<const Eigen::MatrixXd>& done, const Eigen::MatrixXd& W,
                           const NullSpace* deflate, std::mt19937_64& rng, Eigen::MatrixXd& R) {
  Eigen::MatrixXd fresh = randomBlock(W.rows(), W.cols(), rng);
  if (deflate) deflate->projectOut(fresh);
  orthogonalize(done, fresh, 2 * W.cols());
  if (!cholQR(fresh, R)) throw GeometryError(GeometryErrorKind::kNumerical, "eigenbasis: breakdown");
  R = fresh.transpose() * W;
  return fresh;
}

// The kPartial step after the local orthogonalisation and normalisation W = Q_{j+1} R: when the
// sketch finds more than the bound of Q_{j+1} in the older blocks, Q_{j+1} is orthogonalised
// against the whole basis too, which adds its coefficients over the basis to T's column j
// (S Q_j = Q C + Q_{j+1} R and Q_{j+1} = Q H + V R' give S Q_j = Q (C + H R) + V (R' R)).
void partialReorthogonalization(const Eigen::Ref<const Eigen::MatrixXd>& done, KrylovBasis& basis, int j, int b,
                                Orthogonality& orth, Eigen::MatrixXd& W, Eigen::MatrixXd& R) {
  for (; orth.sketched_blocks + 2 <= j; ++orth.sketched_blocks)
    orth.sketch.add(done.middleCols(int64_t{orth.sketched_blocks} * b, b));
  if (j < 2) return;  // the two newest blocks are the whole basis
  if (orth.sketch.largestShare(W) <= orth.bound) {
    ++orth.skipped;
    return;
  }
  Eigen::MatrixXd V = W, R_again;
  const Eigen::MatrixXd H = orthogonalize(done, V, 2 * b);
  if (!cholQR(V, R_again)) throw GeometryError(GeometryErrorKind::kNumerical, "eigenbasis: breakdown");
  basis.T.block(0, int64_t{j} * b, done.cols(), b) += H * R;
  R = R_again * R;
  W = std::move(V);
}

// One block step: W = S Q_j orthogonalised against the basis, its QR factor R (W = Q_{j+1} R).
Eigen::MatrixXd lanczosBlock(const SparseCholesky& factor, const Eigen::VectorXd& sqrt_m, KrylovBasis& basis, int j,
                             int b, const NullSpace* deflate, std::mt19937_64& rng, Orthogonality& orth,
                             Eigen::MatrixXd& R) {
  Eigen::MatrixXd W = sqrt_m.asDiagonal() * factor.solve(sqrt_m.asDiagonal() * basis.Q.middleCols(j * b, b));
  if (deflate) deflate->projectOut(W);  // round-off would bring the null space back
  const auto done = basis.Q.leftCols((j + 1) * b);
  auto column = basis.T.block(0, j * b, (j + 1) * b, b);
  if (orth.mode == Reorthogonalization::kPartial) {
    column = orthogonalizeLocally(done, W, 2 * b);
    if (!cholQR(W, R)) return freshBlock(done, W, deflate, rng, R);  // orthogonal to the whole basis
    partialReorthogonalization(done, basis, j, b, orth, W, R);
    return W;
  }
  bool skipped = false;
  column = orthogonalize(done, W, 2 * b, orth.mode == Reorthogonalization::kSemi ? orth.bound : 0.0, &skipped);
  orth.skipped += skipped ? 1 : 0;
  if (!cholQR(W, R)) W = freshBlock(done, W, deflate, rng, R);
  return W;
}

// When to run the next Rayleigh-Ritz check. The residual falls faster and faster as the basis
// grows, so extrapolating the last rate overestimates the vectors still needed: rounded up to a
// block, the next check lands on the first converged size or one block after it.
struct CheckSchedule {
  int64_t next_check = 0, last_check_size = 0;
  double last_worst = 0.0;
  bool expect_convergence = false;  // the next check should be the last

  void update(int64_t size, double worst, int b, int k, double tolerance) {
    const int64_t max_step = std::max<int64_t>(2 * b, k / 2);
    int64_t step = std::max<int64_t>(b, k / 4);
    expect_convergence = false;
    if (last_check_size > 0 && worst < last_worst) {
      const double rate = std::log(last_worst / worst) / static_cast<double>(size - last_check_size);
      const double needed = std::ceil(std::log(worst / tolerance) / rate / b) * b;
      step = std::clamp<int64_t>(static_cast<int64_t>(needed), b, max_step);
      expect_convergence = needed <= static_cast<double>(max_step);
    }
    last_check_size = size;
    last_worst = worst;
    next_check = size + step;
  }
};

// Rayleigh-Ritz on the symmetric projection T_m: the `count` smallest of the k largest theta and
// the worst relative residual among them, |B_last Y(last block, i)| / theta_i.
double ritzResidual(const Eigen::MatrixXd& Tm, const Eigen::MatrixXd& R, int64_t size, int k, int64_t count, int b,
                    DenseEigenpairs& ritz) {
  {
    ScopedOmpThreads single(1);  // LAPACK on a few hundred rows: threads cost more than they give
    ritz = symmetricEigen(Tm, size - k, size - k + count - 1);
  }
  const Eigen::MatrixXd coupling = R * ritz.vectors.bottomRows(b);
  double worst = 0.0;
  for (int64_t i = 0; i < count; ++i) worst = std::max(worst, coupling.col(i).norm() / std::abs(ritz.values[i]));
  return worst;
}

// A random orthonormal start block, outside the null space when one is deflated.
Eigen::MatrixXd startBlock(int64_t n, int b, std::mt19937_64& rng, const NullSpace* deflate) {
  Eigen::MatrixXd W = randomBlock(n, b, rng), R;
  if (deflate) deflate->projectOut(W);
  if (!cholQR(W, R)) throw GeometryError(GeometryErrorKind::kNumerical, "eigenbasis: bad start block");
  return W;
}

// The eigenpairs from the converged Ritz pairs of the basis Q (in the mass-symmetrised space).
void ritzPairs(const Eigen::Ref<const Eigen::MatrixXd>& Q, const DenseEigenpairs& ritz, const Eigen::VectorXd& sqrt_m,
               double sigma, Eigenbasis& out) {
  // Ritz vectors, largest theta first = smallest lambda first.
  const Eigen::MatrixXd Y = ritz.vectors.rowwise().reverse();
  out.vectors = Eigen::MatrixXd::Zero(Q.rows(), Y.cols());  // one #V x k allocation, scaled in place
  addProduct(out.vectors, Q, Y, 1.0);
  out.vectors.array().colwise() /= sqrt_m.array();
  // lambda = sigma + 1/theta, ascending because theta was descending. With every residual below
  // the tolerance this is as accurate as a Rayleigh quotient, without an #V x k sparse product.
  out.values = (sigma + ritz.values.reverse().array().inverse()).matrix();
}

// Block Lanczos for the k smallest pairs; with `deflate`, in the complement of L's null space.
Eigenbasis lanczosEigenbasis(const SparseMatrix& L, const Eigen::VectorXd& m, int k, const EigenbasisOptions& options,
                             const Progress& progress, const NullSpace* deflate) {
  const int64_t n = L.rows();
  Eigenbasis out;
  const int b = blockWidth(k, options);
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
  KrylovBasis basis(n, b, static_cast<Eigen::Index>(max_blocks + 1) * b, initialBasisColumns(k, b));
  basis.Q.leftCols(b) = startBlock(n, b, rng, deflate);
  bool converged = false;
  int blocks = 0;
  CheckSchedule schedule;
  DenseEigenpairs ritz;
  Orthogonality orth{
      options.reorthogonalization, options.semi_orthogonality,
      BasisSketch(options.reorthogonalization == Reorthogonalization::kPartial ? n : 0, options.seed + 1)};
  for (int j = 0; j < max_blocks && !converged; ++j) {
    Eigen::MatrixXd R;
    const Eigen::MatrixXd W = lanczosBlock(factor, sqrt_m, basis, j, b, deflate, rng, orth, R);
    out.solves += b;
    basis.reserve((j + 2) * b, (j + 1) * b);
    basis.Q.middleCols((j + 1) * b, b) = W;
    basis.T.block((j + 1) * b, j * b, b, b) = R;
    blocks = j + 1;

    const int64_t size = static_cast<int64_t>(blocks) * b;
    progress.check("eigenpairs", 0.05 + 0.9 * std::min(1.0, static_cast<double>(size) / (3.5 * k)));
    // Rayleigh-Ritz costs O(m^3): it first runs at 3k vectors (below where problems converge, so
    // the first check rarely wastes a solve of T), then where the decay of the residual seen so
    // far predicts convergence.
    if (size < std::min<int64_t>(max_basis, 3 * k) || (size < schedule.next_check && j + 1 < max_blocks)) continue;

    // A check that only steers the schedule computes the kProbePairs slowest pairs (the smallest
    // theta among the wanted ones: convergence runs from the largest theta down), a third of the
    // cost of all k; the decision to stop always rests on all k pairs.
    Eigen::MatrixXd Tm = basis.T.topLeftCorner(size, size);
    Tm = 0.5 * (Tm + Tm.transpose()).eval();
    const bool last = j + 1 == max_blocks;
    const int64_t probe = std::min<int64_t>(k, kProbePairs);
    const bool probing = !schedule.expect_convergence && !last && probe < k;
    double worst = probing ? ritzResidual(Tm, R, size, k, probe, b, ritz) : 0.0;
    const bool full = !probing || worst <= options.tolerance;
    if (full) worst = ritzResidual(Tm, R, size, k, k, b, ritz);
    out.max_residual = worst;
    if (full && (worst <= options.tolerance || last)) {
      converged = worst <= options.tolerance;
      break;
    }
    schedule.update(size, worst, b, k, options.tolerance);
  }
  if (!converged) {
    throw GeometryError(GeometryErrorKind::kNumerical,
                        "eigenbasis: " + std::to_string(k) + " eigenpairs did not converge within a basis of " +
                            std::to_string(static_cast<int64_t>(blocks) * b) + " vectors (worst residual " +
                            std::to_string(out.max_residual) + ")");
  }
  out.basis_size = blocks * b;
  out.skipped_subtractions = orth.skipped;
  ritzPairs(basis.Q.leftCols(out.basis_size), ritz, sqrt_m, sigma, out);
  return out;
}

}  // namespace

int64_t eigenbasisPeakBytes(int64_t n, const EigenbasisOptions& options) {
  const int k = static_cast<int>(std::min<int64_t>(std::max(options.k, 0), n));
  if (k == 0) return 0;
  if (n <= options.dense_below) return 8 * n * n * 3;  // the dense matrix, its eigenvectors, a copy
  const int b = blockWidth(k, options);
  // The basis as grown once by half (as problems that need more than the first size do).
  const int64_t columns = std::min<int64_t>(n, initialBasisColumns(k, b) * 3 / 2);
  return 8 * (n * columns + columns * columns + 6 * n * b + 2 * n * k + 120 * n + 64 * n);
}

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
    NullSpace null_space(L, m);
    if (null_space.count <= 1 && !rowSumsVanish(L)) {
      out = lanczosEigenbasis(L, m, k, options, progress, nullptr);
    } else {
      // The zero modes exactly, one per component, the rest by Lanczos in their complement. A
      // mesh with at least k components gets k zero modes, of its largest components. On one
      // component this returns the constant exactly and leaves Lanczos a spectrum whose largest
      // shifted eigenvalue is 1 / (lambda_2 - sigma) rather than 1 / |sigma|.
      const int zero = std::min<int>(k, null_space.count);
      Eigenbasis rest;
      if (k > zero) rest = lanczosEigenbasis(L, m, k - zero, options, progress, &null_space);
      out.basis_size = rest.basis_size;
      out.solves = rest.solves;
      out.max_residual = rest.max_residual;
      out.factor_nonzeros = rest.factor_nonzeros;
      out.skipped_subtractions = rest.skipped_subtractions;
      out.vectors.resize(n, k);
      null_space.writeZeroModes(out.vectors, zero, m.array().sqrt().matrix());
      out.values = Eigen::VectorXd::Zero(k);
      if (k > zero) {
        out.vectors.rightCols(k - zero) = rest.vectors;
        out.values.tail(k - zero) = rest.values;
      }
    }
  }
  for (Eigen::Index i = 0; i < out.values.size(); ++i) out.values[i] = std::max(out.values[i], 0.0);
  requireFinite(out.values, "eigenvalues");
  requireFinite(out.vectors, "eigenvectors");
  progress.check("eigenpairs", 1.0);
  return out;
}

}  // namespace meshattn::geometry
