#include "worker/geometry/kernel_path.h"

#include <gtest/gtest.h>
#include <omp.h>

#include <Eigen/Dense>
#include <string>

#include "tests/test_meshes.h"
#include "worker/geometry/eigenbasis.h"
#include "worker/geometry/icosphere.h"
#include "worker/geometry/operator_set.h"
#include "worker/geometry/sparse_cholesky.h"
#include "worker/geometry/tall_skinny_products.h"

namespace meshattn::geometry {
namespace {

TEST(KernelPath, NamesRoundTripAndScopesRestore) {
  for (const KernelPath path : {KernelPath::kFast, KernelPath::kReference}) {
    EXPECT_EQ(parseKernelPath(kernelPathName(path)), path);
  }
  EXPECT_EQ(parseKernelPath("fastest"), std::nullopt);
  EXPECT_EQ(parseKernelPath(""), std::nullopt);
  const KernelPath before = kernelPath();
  {
    const ScopedKernelPath reference(KernelPath::kReference);
    EXPECT_EQ(kernelPath(), KernelPath::kReference);
    {
      const ScopedKernelPath fast(KernelPath::kFast);
      EXPECT_EQ(kernelPath(), KernelPath::kFast);
    }
    EXPECT_EQ(kernelPath(), KernelPath::kReference);
  }
  EXPECT_EQ(kernelPath(), before);
}

// Runs `fn` under `path` at `threads` OpenMP threads.
template <typename Fn>
auto under(KernelPath path, int threads, Fn&& fn) {
  const ScopedKernelPath scoped(path);
  const int saved = omp_get_max_threads();
  omp_set_num_threads(threads);
  auto result = fn();
  omp_set_num_threads(saved);
  return result;
}

double relativeDifference(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  return (a - b).cwiseAbs().maxCoeff() / std::max(b.cwiseAbs().maxCoeff(), 1e-300);
}

// The supernodal solve (column chunks over the threads; for one chunk the elimination tree cut
// for 2, 3 and 4 threads) equals CHOLMOD's own solve at every thread count.
TEST(KernelPath, TheSolveEqualsCholmodsAtOneToFourThreads) {
  const OperatorSet ops = testing::basicOperators(icosphere(5));  // 10,242 unknowns: the tree is cut
  SparseMatrix A = ops.L;
  A.diagonal() += ops.M;
  const SparseCholesky factor(A);
  ASSERT_NE(factor.supernodal().splits, nullptr);
  for (const int m : {1, 8, 24, 100}) {
    SCOPED_TRACE(m);
    const Eigen::MatrixXd B = Eigen::MatrixXd::Random(A.rows(), m);
    const Eigen::MatrixXd expected = under(KernelPath::kReference, 1, [&] { return factor.solve(B); });
    EXPECT_LT((A * expected - B).cwiseAbs().maxCoeff(), 1e-10 * B.cwiseAbs().maxCoeff() * A.diagonal().maxCoeff());
    for (int threads = 1; threads <= 4; ++threads) {
      SCOPED_TRACE(threads);
      EXPECT_LT(relativeDifference(under(KernelPath::kFast, threads, [&] { return factor.solve(B); }), expected),
                1e-12);
      EXPECT_LT(relativeDifference(under(KernelPath::kReference, threads, [&] { return factor.solve(B); }), expected),
                1e-12);
    }
  }
}

TEST(KernelPath, TallSkinnyProductsEqualBlasAtOneToFourThreads) {
  const Eigen::MatrixXd Q = Eigen::MatrixXd::Random(10'007, 40), W = Eigen::MatrixXd::Random(10'007, 8);
  const Eigen::MatrixXd H = Eigen::MatrixXd::Random(40, 8), T = Eigen::MatrixXd::Random(8, 8);
  auto all = [&] {
    Eigen::MatrixXd C = transposeTimes(Q, W);
    Eigen::MatrixXd added = W;
    addProduct(added, Q, H, -0.5);
    Eigen::MatrixXd times = W;
    multiplyInPlace(times, T);
    return std::make_tuple(C, added, times);
  };
  const auto [C, added, times] = under(KernelPath::kReference, 1, all);
  EXPECT_LT(relativeDifference(C, Q.transpose() * W), 1e-13);  // the reference is the plain product
  for (int threads = 1; threads <= 4; ++threads) {
    SCOPED_TRACE(threads);
    const auto [c, a, t] = under(KernelPath::kFast, threads, all);
    EXPECT_LT(relativeDifference(c, C), 1e-12);
    EXPECT_LT(relativeDifference(a, added), 1e-12);
    EXPECT_LT(relativeDifference(t, times), 1e-12);
  }
}

// The whole eigensolve (its solves and products) on either path and at any thread count finds
// the same spectrum.
TEST(KernelPath, TheEigenbasisIsTheSameOnBothPathsAtOneToFourThreads) {
  const OperatorSet ops = testing::basicOperators(icosphere(4));
  EigenbasisOptions o;
  o.k = 24;
  const Eigenbasis expected = under(KernelPath::kReference, 1, [&] { return computeEigenbasis(ops.L, ops.M, o); });
  for (const KernelPath path : {KernelPath::kFast, KernelPath::kReference}) {
    for (int threads = 1; threads <= 4; ++threads) {
      SCOPED_TRACE(std::string(kernelPathName(path)) + ", " + std::to_string(threads) + " threads");
      const Eigenbasis got = under(path, threads, [&] { return computeEigenbasis(ops.L, ops.M, o); });
      ASSERT_EQ(got.values.size(), expected.values.size());
      EXPECT_LT((got.values - expected.values).cwiseAbs().maxCoeff(), 1e-8 * expected.values.maxCoeff());
      EXPECT_LE(got.max_residual, o.tolerance);
    }
  }
}

}  // namespace
}  // namespace meshattn::geometry
