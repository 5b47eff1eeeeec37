#include "worker/geometry/eigenbasis.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "tests/test_meshes.h"
#include "worker/geometry/dense_eigen.h"
#include "worker/geometry/geometry_error.h"
#include "worker/geometry/icosphere.h"
#include "worker/geometry/mesh_io.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::geometry {
namespace {

OperatorSet operators(const SurfaceMesh& m, int k, int dense_below = 600) {
  OperatorOptions o;
  o.vertex_operators = false;
  o.eigen.k = k;
  o.eigen.dense_below = dense_below;
  return computeOperators(m, o);
}

// Sphere eigenvalues l(l+1) with multiplicity 2l+1: 0, 2 x3, 6 x5, 12 x7.
double sphereEigenvalue(int i) {
  int l = 0;
  while ((l + 1) * (l + 1) <= i) ++l;
  return l * (l + 1.0);
}

TEST(Eigenbasis, ConvergesToSphereSpectrumAtSecondOrder) {
  std::vector<double> errors;
  std::vector<double> h;
  for (int level : {2, 3, 4}) {
    const SurfaceMesh s = icosphere(level);
    const OperatorSet ops = operators(s, 16, /*dense_below=*/0);
    double err = 0;
    for (int i = 0; i < 16; ++i) err = std::max(err, std::abs(ops.eigenbasis.values[i] - sphereEigenvalue(i)));
    errors.push_back(err);
    h.push_back(ops.meanEdgeLength());
  }
  for (size_t i = 1; i < errors.size(); ++i) {
    const double order = std::log(errors[i - 1] / errors[i]) / std::log(h[i - 1] / h[i]);
    EXPECT_GT(order, 1.7) << "level " << i + 2;
    EXPECT_LT(order, 2.5) << "level " << i + 2;
  }
  EXPECT_LT(errors.back(), 0.05);
}

TEST(Eigenbasis, LanczosMatchesDenseSolverAndIsMOrthonormal) {
  const SurfaceMesh s = icosphere(3);  // 642 vertices
  const OperatorSet lanczos = operators(s, 64, /*dense_below=*/0);
  const OperatorSet dense = operators(s, 64, /*dense_below=*/100000);
  EXPECT_GT(lanczos.eigenbasis.basis_size, 0);
  EXPECT_EQ(dense.eigenbasis.basis_size, 0);
  EXPECT_LT((lanczos.eigenbasis.values - dense.eigenbasis.values).cwiseAbs().maxCoeff(), 1e-8);
  const Eigen::MatrixXd& phi = lanczos.eigenbasis.vectors;
  const Eigen::MatrixXd gram = phi.transpose() * lanczos.M.asDiagonal() * phi;
  EXPECT_LT((gram - Eigen::MatrixXd::Identity(64, 64)).cwiseAbs().maxCoeff(), 1e-8);
  const Eigen::MatrixXd residual =
      lanczos.L * phi - lanczos.M.asDiagonal() * phi * lanczos.eigenbasis.values.asDiagonal();
  EXPECT_LT(residual.cwiseAbs().maxCoeff(), 1e-6 * lanczos.eigenbasis.values.maxCoeff());
}

TEST(Eigenbasis, LargeMeshUsesLanczosWithSmallResiduals) {
  const SurfaceMesh s = icosphere(4);  // 2,562 vertices
  const OperatorSet ops = operators(s, 128);
  EXPECT_GT(ops.eigenbasis.basis_size, 128);
  EXPECT_LT(ops.eigenbasis.max_residual, 1e-9);
  const Eigen::MatrixXd& phi = ops.eigenbasis.vectors;
  const Eigen::MatrixXd gram = phi.transpose() * ops.M.asDiagonal() * phi;
  EXPECT_LT((gram - Eigen::MatrixXd::Identity(128, 128)).cwiseAbs().maxCoeff(), 1e-8);
  for (int i = 1; i < 128; ++i) EXPECT_LE(ops.eigenbasis.values[i - 1], ops.eigenbasis.values[i]);
  EXPECT_NEAR(ops.eigenbasis.values[0], 0.0, 1e-8);
}

TEST(Eigenbasis, OneZeroEigenvaluePerComponent) {
  const SurfaceMesh two = testing::testMeshes()[2].mesh;  // two octahedra
  const OperatorSet ops = operators(two, 4);
  EXPECT_NEAR(ops.eigenbasis.values[0], 0.0, 1e-9);
  EXPECT_NEAR(ops.eigenbasis.values[1], 0.0, 1e-9);
  EXPECT_GT(ops.eigenbasis.values[2], 0.1);
}

// `copies` disjoint copies of `piece`, translated apart, copy c scaled by scale(c).
template <typename Scale>
SurfaceMesh disjointCopies(const SurfaceMesh& piece, int copies, Scale scale) {
  SurfaceMesh out;
  out.V.resize(piece.numVertices() * copies, 3);
  out.F.resize(piece.numFaces() * copies, 3);
  for (int c = 0; c < copies; ++c) {
    out.V.middleRows(c * piece.numVertices(), piece.numVertices()) =
        (piece.V * scale(c)).rowwise() + Eigen::RowVector3d(3.0 * c, 0, 0);
    out.F.middleRows(c * piece.numFaces(), piece.numFaces()) =
        piece.F.array() + static_cast<int32_t>(c * piece.numVertices());
  }
  return out;
}

void expectEigenpairs(const OperatorSet& ops, int k) {
  const Eigen::MatrixXd& phi = ops.eigenbasis.vectors;
  ASSERT_EQ(phi.cols(), k);
  const Eigen::MatrixXd gram = phi.transpose() * ops.M.asDiagonal() * phi;
  EXPECT_LT((gram - Eigen::MatrixXd::Identity(k, k)).cwiseAbs().maxCoeff(), 1e-8);
  const Eigen::MatrixXd residual = ops.L * phi - ops.M.asDiagonal() * phi * ops.eigenbasis.values.asDiagonal();
  EXPECT_LT(residual.cwiseAbs().maxCoeff(), 1e-6 * std::max(1.0, ops.eigenbasis.values.maxCoeff()));
  for (int i = 1; i < k; ++i) EXPECT_LE(ops.eigenbasis.values[i - 1], ops.eigenbasis.values[i]);
}

// Partial reorthogonalisation (the default) and the semi-orthogonal basis each leave out the pass
// over the older blocks for some blocks and find the eigenpairs full reorthogonalisation finds,
// M-orthonormal to well below the tests' 1e-8; on the sphere (clusters of equal eigenvalues) and
// on a latitude-longitude sphere (slivers at the poles).
TEST(Eigenbasis, PartialAndSemiOrthogonalBasesMatchFullReorthogonalization) {
  for (const SurfaceMesh& mesh : {icosphere(5), testing::uvSphere(60, 120)}) {
    const OperatorSet base = testing::basicOperators(mesh);
    EigenbasisOptions full;
    full.k = 128;
    full.reorthogonalization = Reorthogonalization::kFull;
    const Eigenbasis reference = computeEigenbasis(base.L, base.M, full);
    EXPECT_EQ(reference.skipped_subtractions, 0);
    for (const Reorthogonalization mode : {Reorthogonalization::kPartial, Reorthogonalization::kSemi}) {
      EigenbasisOptions o = full;
      o.reorthogonalization = mode;
      const Eigenbasis e = computeEigenbasis(base.L, base.M, o);
      SCOPED_TRACE(mode == Reorthogonalization::kPartial ? "partial" : "semi");
      EXPECT_GT(e.skipped_subtractions, 0);
      EXPECT_LE(e.max_residual, o.tolerance);
      ASSERT_EQ(e.values.size(), reference.values.size());
      for (int i = 1; i < e.values.size(); ++i)
        EXPECT_NEAR(e.values[i], reference.values[i], 1e-9 * reference.values[i]) << i;
      const Eigen::MatrixXd gram = e.vectors.transpose() * base.M.asDiagonal() * e.vectors;
      EXPECT_LT((gram - Eigen::MatrixXd::Identity(128, 128)).cwiseAbs().maxCoeff(), 1e-8);
    }
    const Eigen::MatrixXd gram = reference.vectors.transpose() * base.M.asDiagonal() * reference.vectors;
    EXPECT_LT((gram - Eigen::MatrixXd::Identity(128, 128)).cwiseAbs().maxCoeff(), 1e-9);
  }
}

// A bound of 0 leaves the partial mode no block to skip: every block is orthogonalised against the
// whole basis, as with kFull.
TEST(Eigenbasis, PartialReorthogonalizationWithoutABoundSkipsNothing) {
  const OperatorSet base = testing::basicOperators(icosphere(4));
  EigenbasisOptions o;
  o.k = 32;
  o.semi_orthogonality = 0.0;
  const Eigenbasis e = computeEigenbasis(base.L, base.M, o);
  EXPECT_EQ(e.skipped_subtractions, 0);
  EXPECT_LE(e.max_residual, o.tolerance);
}

TEST(Eigenbasis, ManyComponentsAreDeflatedNotSearchedFor) {
  // 12 spheres of different sizes: a zero eigenvalue of multiplicity 12, above the Lanczos block
  // width of 8, then the union of the spheres' spectra (eigenvalues scale with 1 / size^2).
  const SurfaceMesh sphere = icosphere(2);  // 162 vertices each, 1,944 in all: the Lanczos path
  auto scale = [](int c) { return 1.0 + 0.05 * c; };
  const SurfaceMesh many = disjointCopies(sphere, 12, scale);
  const OperatorSet one = operators(sphere, 16, /*dense_below=*/0);
  std::vector<double> expected;
  for (int c = 0; c < 12; ++c)
    for (int i = 0; i < 16; ++i) expected.push_back(one.eigenbasis.values[i] / (scale(c) * scale(c)));
  std::sort(expected.begin(), expected.end());
  const OperatorSet ops = operators(many, 60);
  EXPECT_GT(ops.eigenbasis.basis_size, 0);  // not the dense solver
  expectEigenpairs(ops, 60);
  for (int i = 0; i < 12; ++i) EXPECT_EQ(ops.eigenbasis.values[i], 0.0);
  for (int i = 12; i < 60; ++i) EXPECT_NEAR(ops.eigenbasis.values[i], expected[i], 1e-7 * expected[i]) << i;
}

TEST(Eigenbasis, MoreComponentsThanPairsGivesExactlyTheirZeroModes) {
  const SurfaceMesh many = disjointCopies(icosphere(1), 40, [](int) { return 1.0; });  // 42 vertices each, 1,680 in all
  const OperatorSet ops = operators(many, 16);
  expectEigenpairs(ops, 16);
  EXPECT_EQ(ops.eigenbasis.values, Eigen::VectorXd::Zero(16));
  EXPECT_EQ(ops.eigenbasis.solves, 0);  // nothing left to search for
  // Each mode is constant on one component and zero elsewhere.
  const Eigen::VectorXd& mode = ops.eigenbasis.vectors.col(3);
  int nonzero_pieces = 0;
  for (int c = 0; c < 40; ++c) {
    const Eigen::VectorXd piece = mode.segment(42 * c, 42);
    if (piece.cwiseAbs().maxCoeff() == 0.0) continue;
    ++nonzero_pieces;
    EXPECT_LT(piece.maxCoeff() - piece.minCoeff(), 1e-12);
  }
  EXPECT_EQ(nonzero_pieces, 1);
}

TEST(Eigenbasis, CommittedMeshOfThreeHundredComponentsInRobustMode) {
  absl::StatusOr<LoadedMesh> loaded = readMesh(testing::testDataPath("many_components.obj"));
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  OperatorOptions o;
  o.mode = OperatorMode::kRobust;
  o.eigen.k = 128;
  const OperatorSet ops = computeOperators(loaded->mesh, o);
  expectEigenpairs(ops, 128);
  EXPECT_EQ(ops.eigenbasis.values, Eigen::VectorXd::Zero(128));  // 320 components > k
}

TEST(Eigenbasis, RigidMotionAndTriangulationInvariance) {
  const SurfaceMesh ico = icosphere(4);
  SurfaceMesh moved = ico;
  moved.V = testing::rigidMotion(ico.V, 11);
  const OperatorSet a = operators(ico, 16), b = operators(moved, 16);
  EXPECT_LT((a.eigenbasis.values - b.eigenbasis.values).cwiseAbs().maxCoeff(), 1e-8);
  // A latitude-longitude sphere is a very different triangulation of the same surface.
  const OperatorSet uv = operators(testing::uvSphere(48, 96), 16);
  for (int i = 1; i < 16; ++i) {
    EXPECT_NEAR(uv.eigenbasis.values[i], a.eigenbasis.values[i], 0.02 * a.eigenbasis.values[i]);
  }
}

TEST(Eigenbasis, KIsCappedAndBadOptionsAreRefused) {
  const SurfaceMesh tet = testing::testMeshes()[3].mesh;
  EXPECT_EQ(operators(tet, 10).eigenbasis.values.size(), 4);
  const OperatorSet ops = operators(tet, 0);
  EigenbasisOptions bad;
  bad.k = 0;
  EXPECT_THROW(computeEigenbasis(ops.L, ops.M, bad), GeometryError);
}

TEST(Eigenbasis, CancellationStopsTheSolver) {
  const SurfaceMesh s = icosphere(4);
  OperatorOptions o;
  o.eigen.k = 64;
  Progress p;
  int calls = 0;
  p.is_cancelled = [&] { return ++calls > 3; };
  try {
    computeOperators(s, o, p);
    FAIL() << "expected cancellation";
  } catch (const GeometryError& e) {
    EXPECT_EQ(e.kind(), GeometryErrorKind::kCancelled);
  }
}

}  // namespace
}  // namespace meshattn::geometry
