#include "worker/geometry/sparse_cholesky.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>

#include "tests/test_meshes.h"
#include "worker/geometry/geometry_error.h"
#include "worker/geometry/icosphere.h"
#include "worker/geometry/operator_set.h"
#include "worker/geometry/supernodal_solve.h"

namespace meshattn::geometry {
namespace {

// L + M: SPD on every mesh, whatever its components.
SparseMatrix shifted(const SurfaceMesh& mesh) {
  const OperatorSet ops = testing::basicOperators(mesh);
  SparseMatrix A = ops.L;
  A.diagonal() += ops.M;
  return A;
}

// Every column count the kernel's lane groups meet: one group, partial groups, 2, 3 -> 4 and 8.
TEST(SparseCholesky, SolveMatchesTheDenseFactorForEveryWidth) {
  for (const auto& [name, mesh, closed] : testing::testMeshes()) {
    SCOPED_TRACE(name);
    const SparseMatrix A = shifted(mesh);
    const SparseCholesky factor(A);
    const Eigen::LLT<Eigen::MatrixXd> dense{Eigen::MatrixXd(A)};
    for (int m : {1, 3, 8, 9, 17, 24, 33, 64, 65, 130}) {
      SCOPED_TRACE(m);
      const Eigen::MatrixXd B = Eigen::MatrixXd::Random(A.rows(), m);
      const Eigen::MatrixXd X = factor.solve(B);
      const Eigen::MatrixXd expected = dense.solve(B);
      EXPECT_LT((X - expected).cwiseAbs().maxCoeff(), 1e-11 * std::max(1.0, expected.cwiseAbs().maxCoeff()));
    }
  }
}

TEST(SparseCholesky, ResidualOnALargerMeshAndThreadCountsAgreeExactly) {
  const SurfaceMesh mesh = icosphere(4);  // 2,562 vertices: supernodes of many sizes
  const SparseMatrix A = shifted(mesh);
  const Eigen::MatrixXd B = Eigen::MatrixXd::Random(A.rows(), 128);
  SparseCholeskyOptions one, two, narrow;
  one.solve_threads = 1;
  two.solve_threads = 2;
  narrow.solve_chunk = 16;
  const Eigen::MatrixXd X1 = SparseCholesky(A, one).solve(B);
  const Eigen::MatrixXd X2 = SparseCholesky(A, two).solve(B);
  const Eigen::MatrixXd X16 = SparseCholesky(A, narrow).solve(B);
  EXPECT_LT((A * X1 - B).cwiseAbs().maxCoeff(), 1e-12 * B.cwiseAbs().maxCoeff() * A.diagonal().maxCoeff());
  // The same chunks on one thread or two: the same arithmetic, bit for bit.
  EXPECT_EQ((X1 - X2).cwiseAbs().maxCoeff(), 0.0);
  // Narrower chunks sum in another order (more partial sums per lane group): equal to rounding.
  EXPECT_LT((X1 - X16).cwiseAbs().maxCoeff(), 1e-13 * X1.cwiseAbs().maxCoeff());
}

TEST(SparseCholesky, ConcurrentSolvesOnOneFactorAgree) {
  const SparseMatrix A = shifted(icosphere(3));
  const SparseCholesky factor(A);
  const Eigen::MatrixXd B = Eigen::MatrixXd::Random(A.rows(), 8);
  const Eigen::MatrixXd expected = factor.solve(B);
  std::vector<Eigen::MatrixXd> results(4);
#pragma omp parallel for num_threads(4)
  for (int t = 0; t < 4; ++t) results[t] = factor.solve(B);
  for (const auto& X : results) EXPECT_EQ((X - expected).cwiseAbs().maxCoeff(), 0.0);
}

TEST(SparseCholesky, BadInputsGiveTypedErrors) {
  const SparseMatrix A = shifted(icosphere(1));
  const SparseCholesky factor(A);
  try {
    (void)factor.solve(Eigen::MatrixXd::Zero(A.rows() + 1, 2));
    FAIL() << "expected a GeometryError";
  } catch (const GeometryError& e) {
    EXPECT_EQ(e.kind(), GeometryErrorKind::kInvalidArgument);
    EXPECT_NE(std::string(e.what()).find("rows"), std::string::npos) << e.what();
  }
  SparseMatrix indefinite = A;
  indefinite.coeffRef(3, 3) = -1.0;
  EXPECT_THROW(SparseCholesky{indefinite}, GeometryError);
  EXPECT_EQ(factor.solve(Eigen::MatrixXd::Zero(A.rows(), 0)).cols(), 0);
}

// For 2 to 8 threads: the cut's groups are whole subtrees that only update their own rows or the
// top's, the top comes after every group, each supernode is listed once, and more threads never
// promise less.
TEST(SupernodalSolve, TheSplitsCutTheTreeIntoIndependentSubtreesForEveryThreadCount) {
  const SparseMatrix A = shifted(icosphere(5));  // 10,242 unknowns: above the split threshold
  const SparseCholesky factor(A);
  const SupernodalFactor& f = factor.supernodal();
  ASSERT_NE(f.splits, nullptr);
  ASSERT_EQ(f.splits->size(), size_t(kSupernodalMaxTreeThreads + 1));
  std::vector<int64_t> super_of(f.n);
  for (int64_t s = 0; s < f.supernodes; ++s)
    for (int64_t c = f.first_column[s]; c < f.first_column[s + 1]; ++c) super_of[c] = s;
  double previous = 1.0;
  for (int t = 2; t <= kSupernodalMaxTreeThreads; ++t) {
    SCOPED_TRACE(t);
    const SupernodalSplit& split = (*f.splits)[t];
    ASSERT_GE(split.groups.size(), 2u);
    EXPECT_LE(split.groups.size(), size_t(t));
    EXPECT_GE(split.parallel_fraction, 0.6);
    EXPECT_LE(split.parallel_fraction, 1.0);
    EXPECT_GE(split.speedup, 1.25);
    EXPECT_GE(split.speedup, previous * 0.999);
    previous = split.speedup;
    const int top = static_cast<int>(split.groups.size());
    std::vector<int> owner(f.supernodes, -1);
    const auto mark = [&](const std::vector<std::pair<int64_t, int64_t>>& ranges, int who) {
      for (const auto& [s0, s1] : ranges)
        for (int64_t s = s0; s < s1; ++s) {
          EXPECT_EQ(owner[s], -1) << "supernode " << s << " listed twice";
          owner[s] = who;
        }
    };
    for (int g = 0; g < top; ++g) {
      EXPECT_FALSE(split.groups[g].empty());
      mark(split.groups[g], g);
    }
    mark(split.top, top);
    for (int64_t s = 0; s < f.supernodes; ++s) ASSERT_NE(owner[s], -1) << "supernode " << s << " not listed";
    for (int64_t s = 0; s < f.supernodes; ++s) {
      for (int64_t p = f.row_start[s]; p < f.row_start[s + 1]; ++p) {
        const int64_t u = super_of[f.rows[p]];
        if (owner[s] == top) {
          EXPECT_EQ(owner[u], top);
        } else {
          EXPECT_TRUE(owner[u] == owner[s] || owner[u] == top) << s << " -> " << u;
        }
      }
    }
  }
  // splitForThreads is the same cut.
  const SupernodalSplit three = splitForThreads(f, 3);
  EXPECT_EQ(three.groups, (*f.splits)[3].groups);
  EXPECT_EQ(three.top, (*f.splits)[3].top);
  EXPECT_TRUE(splitForThreads(f, 1).groups.empty());
}

TEST(SupernodalSolve, TwoToEightThreadsOnTheTreeMatchOneThread) {
  const SparseMatrix A = shifted(icosphere(5));
  const SparseCholesky factor(A);
  for (int m : {1, 8, 24}) {
    SCOPED_TRACE(m);
    const Eigen::MatrixXd B = Eigen::MatrixXd::Random(A.rows(), m);
    Eigen::MatrixXd one(A.rows(), m), many(A.rows(), m);
    supernodalSolve(factor.supernodal(), B, one, 1);
    EXPECT_LT((A * one - B).cwiseAbs().maxCoeff(), 1e-11 * B.cwiseAbs().maxCoeff() * A.diagonal().maxCoeff());
    for (int threads : {2, 3, 4, 5, 8, 16}) {
      SCOPED_TRACE(threads);
      supernodalSolve(factor.supernodal(), B, many, threads);
      EXPECT_LT((one - many).cwiseAbs().maxCoeff(), 1e-13 * one.cwiseAbs().maxCoeff());
    }
  }
}

TEST(SupernodalSolve, TheSplitSolveIsRightInsideAnotherParallelRegion) {
  // Nested parallelism is off by default: the inner team then has one thread, which must take
  // every group.
  const SparseMatrix A = shifted(icosphere(5));
  const SparseCholesky factor(A);
  const Eigen::MatrixXd B = Eigen::MatrixXd::Random(A.rows(), 8);
  Eigen::MatrixXd expected(A.rows(), 8);
  supernodalSolve(factor.supernodal(), B, expected, 1);
  std::vector<Eigen::MatrixXd> results(2, Eigen::MatrixXd(A.rows(), 8));
#pragma omp parallel for num_threads(2)
  for (int t = 0; t < 2; ++t) supernodalSolve(factor.supernodal(), B, results[t], 2 + 2 * t);
  for (const auto& X : results) EXPECT_LT((X - expected).cwiseAbs().maxCoeff(), 1e-13 * expected.cwiseAbs().maxCoeff());
}

TEST(SupernodalSolve, RefusesMoreThan64ColumnsAndMismatchedShapes) {
  SupernodalFactor empty;
  empty.n = 4;
  Eigen::MatrixXd B = Eigen::MatrixXd::Zero(4, kSupernodalSolveMaxColumns + 1), X = B;
  EXPECT_THROW(supernodalSolve(empty, B, X), GeometryError);
  Eigen::MatrixXd narrow = Eigen::MatrixXd::Zero(4, 2), wrong = Eigen::MatrixXd::Zero(5, 2);
  EXPECT_THROW(supernodalSolve(empty, narrow, wrong), GeometryError);
}

}  // namespace
}  // namespace meshattn::geometry
