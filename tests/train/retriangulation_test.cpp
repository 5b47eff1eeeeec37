// Re-triangulations with ground truth: every new vertex's source point maps back onto the source
// surface (exactly, to round-off), counts behave as designed, results are deterministic, and
// transferred eigenfunctions stay M-orthonormal on the new mesh within a stated tolerance.
#include "train/retriangulation.h"

#include <gtest/gtest.h>

#include <array>
#include <set>

#include "tests/test_meshes.h"
#include "worker/geometry/edge_lengths.h"
#include "worker/geometry/eigenbasis.h"
#include "worker/geometry/icosphere.h"
#include "worker/geometry/mesh_validation.h"

namespace meshattn::train {
namespace {

using geometry::SurfaceMesh;

void expectOnSource(const SurfaceMesh& s, const Retriangulation& r, const std::string& what) {
  ASSERT_EQ(int64_t(r.source.size()), r.mesh.numVertices()) << what;
  const double tol = 1e-12 * geometry::boundingBox(s.V).diagonal();
  for (size_t i = 0; i < r.source.size(); ++i) {
    const SurfacePoint& p = r.source[i];
    ASSERT_GE(p.face, 0) << what << " vertex " << i;
    ASSERT_LT(p.face, s.numFaces()) << what;
    EXPECT_GE(p.barycentric.minCoeff(), -1e-14) << what;
    EXPECT_NEAR(p.barycentric.sum(), 1.0, 1e-12) << what;
    EXPECT_LT((evaluate(s, p) - r.mesh.V.row(Eigen::Index(i))).norm(), tol) << what << " vertex " << i;
  }
  const geometry::ValidationReport rep = geometry::validateMesh(r.mesh);
  EXPECT_TRUE(rep.isUsable()) << what;
  EXPECT_EQ(rep.non_manifold_edges, 0) << what;
  EXPECT_EQ(rep.inconsistently_oriented_edges, 0) << what;
}

std::vector<std::pair<std::string, SurfaceMesh>> closedMeshes() {
  std::vector<std::pair<std::string, SurfaceMesh>> out;
  for (const auto& m : testing::testMeshes())
    if (m.closed && m.mesh.numVertices() > 100) out.push_back({m.name, m.mesh});
  out.push_back({"uv-sphere", testing::uvSphere(16, 24)});
  return out;
}

TEST(Retriangulation, EveryKindMapsBackOntoTheSource) {
  for (const auto& [name, s] : closedMeshes()) {
    const Retriangulation sub = subdivided(s);
    expectOnSource(s, sub, name + " subdivided");
    EXPECT_EQ(sub.mesh.numFaces(), 4 * s.numFaces());
    absl::StatusOr<Retriangulation> coarse = coarsened(s, 0.5);
    ASSERT_TRUE(coarse.ok()) << coarse.status();
    expectOnSource(s, *coarse, name + " coarsened");
    EXPECT_NEAR(double(coarse->mesh.numVertices()) / double(s.numVertices()), 0.5, 0.05) << name;
    absl::StatusOr<Retriangulation> variable = variableDensity(s);
    ASSERT_TRUE(variable.ok()) << variable.status();
    expectOnSource(s, *variable, name + " variable density");
    const Retriangulation remeshed = randomRemesh(s, 11);
    expectOnSource(s, remeshed, name + " random remesh");
    EXPECT_GT(remeshed.mesh.numVertices(), s.numVertices()) << name;
    for (double fraction : {0.0, 0.1, 0.3}) {
      const Retriangulation partial = removePatches(s, fraction, 5);
      expectOnSource(s, partial, name + " partial");
      EXPECT_EQ(geometry::validateMesh(partial.mesh).connected_components, 1) << name;
      EXPECT_LE(partial.mesh.numFaces(), int64_t(double(s.numFaces()) * (1.0 - fraction)) + 1) << name;
      EXPECT_GE(partial.mesh.numFaces(), int64_t(double(s.numFaces()) * (1.0 - fraction) * 0.5)) << name;
    }
  }
}

TEST(Retriangulation, RandomFaceRemovalTakesTheExactCountAndKeepsOneComponent) {
  for (const auto& [name, s] : closedMeshes()) {
    for (double fraction : {0.0, 0.1, 0.3}) {
      const Retriangulation partial = removeRandomFaces(s, fraction, 5);
      const std::string what = name + " random faces " + std::to_string(fraction);
      ASSERT_EQ(int64_t(partial.source.size()), partial.mesh.numVertices()) << what;
      for (size_t i = 0; i < partial.source.size(); ++i) {
        EXPECT_LT((evaluate(s, partial.source[i]) - partial.mesh.V.row(Eigen::Index(i))).norm(), 1e-12) << what;
      }
      const geometry::ValidationReport rep = geometry::validateMesh(partial.mesh);
      EXPECT_EQ(rep.connected_components, 1) << what;
      EXPECT_EQ(rep.non_manifold_edges, 0) << what;
      const int64_t removed = std::llround(fraction * double(s.numFaces()));
      // Exactly `removed` faces drawn; the largest component holds nearly all of the rest.
      EXPECT_LE(partial.mesh.numFaces(), s.numFaces() - removed) << what;
      EXPECT_GE(partial.mesh.numFaces(), int64_t(0.95 * double(s.numFaces() - removed))) << what;
      if (fraction == 0.0) {
        EXPECT_EQ(partial.mesh.F, s.F) << what;
      }
    }
  }
  const SurfaceMesh s = testing::uvSphere(12, 16);
  // Uniform: over many seeds every face is removed about as often as the fraction says.
  std::vector<int> hits(size_t(s.numFaces()), 0);
  const int trials = 400;
  for (int seed = 0; seed < trials; ++seed) {
    const Retriangulation r = removeRandomFaces(s, 0.25, uint64_t(seed));
    std::set<std::array<int32_t, 3>> kept;
    for (int64_t f = 0; f < r.mesh.numFaces(); ++f) {
      std::array<int32_t, 3> corners;
      for (int c = 0; c < 3; ++c) corners[size_t(c)] = nearestSourceVertex(s, r.source[size_t(r.mesh.F(f, c))]);
      kept.insert(corners);
    }
    for (int64_t f = 0; f < s.numFaces(); ++f)
      if (!kept.count({s.F(f, 0), s.F(f, 1), s.F(f, 2)})) ++hits[size_t(f)];
  }
  for (int h : hits) {
    EXPECT_GT(h, trials * 0.25 * 0.6);  // 100 expected; a binomial s.d. of 8.7
    EXPECT_LT(h, trials * 0.25 * 1.4 + 10);
  }
  EXPECT_EQ(removeRandomFaces(s, 0.2, 9).mesh.F, removeRandomFaces(s, 0.2, 9).mesh.F);
  EXPECT_NE(removeRandomFaces(s, 0.2, 9).mesh.F, removeRandomFaces(s, 0.2, 10).mesh.F);
  EXPECT_THROW(removeRandomFaces(s, 1.0, 1), std::invalid_argument);
  EXPECT_THROW(removeRandomFaces(s, -0.1, 1), std::invalid_argument);
}

// Vertices of `r` within 1e-9 of the bounding box diagonal from a vertex of `s`.
int64_t sourceVerticesKept(const SurfaceMesh& s, const Retriangulation& r) {
  const double tol = 1e-9 * geometry::boundingBox(s.V).diagonal();
  int64_t kept = 0;
  for (int64_t i = 0; i < r.mesh.numVertices(); ++i) {
    const int32_t v = nearestSourceVertex(s, r.source[size_t(i)]);
    kept += (s.V.row(v) - r.mesh.V.row(i)).norm() < tol;
  }
  return kept;
}

TEST(Retriangulation, IsotropicRemeshIsAnIndependentMeshingOfTheSameSurface) {
  auto meshes = closedMeshes();
  for (const auto& m : testing::testMeshes())
    if (!m.closed && m.mesh.numVertices() > 50) meshes.push_back({m.name, m.mesh});
  for (const auto& [name, s] : meshes) {
    for (double factor : {1.0, 0.7}) {
      const std::string what = name + " isotropic x" + std::to_string(factor);
      absl::StatusOr<Retriangulation> r = isotropicRemesh(s, {factor, 5});
      ASSERT_TRUE(r.ok()) << what << ": " << r.status();
      expectOnSource(s, *r, what);  // every vertex exactly at its ground-truth point
      const geometry::ValidationReport before = geometry::validateMesh(s), after = geometry::validateMesh(r->mesh);
      EXPECT_EQ(after.connected_components, before.connected_components) << what;
      EXPECT_EQ(after.boundary_loops, before.boundary_loops) << what;
      EXPECT_EQ(after.genus, before.genus) << what;
      EXPECT_EQ(after.zero_area_faces, 0) << what;
      // Edges near the target length, so about 1/factor^2 times the vertices.
      EXPECT_NEAR(geometry::faceEdgeLengths(r->mesh.V, r->mesh.F).mean() /
                      (factor * geometry::faceEdgeLengths(s.V, s.F).mean()),
                  1.0, 0.2)
          << what;
      const double ratio = double(r->mesh.numVertices()) / double(s.numVertices()) * factor * factor;
      EXPECT_GT(ratio, 0.6) << what;
      EXPECT_LT(ratio, 1.6) << what;
      // Interior vertices left their source places: only the source's boundary vertices (kept)
      // and a few that smoothing returned to a vertex are source vertices.
      const int64_t kept = sourceVerticesKept(s, *r) - before.boundary_edges;  // a loop has as many vertices as edges
      EXPECT_LT(double(kept), 0.05 * double(r->mesh.numVertices())) << what << ": " << kept << " kept";
    }
  }
  const SurfaceMesh s = testing::uvSphere(12, 16);
  EXPECT_EQ(isotropicRemesh(s)->mesh.F, isotropicRemesh(s)->mesh.F);
  EXPECT_EQ(isotropicRemesh(s)->mesh.V, isotropicRemesh(s)->mesh.V);
  EXPECT_EQ(isotropicRemesh(s, {0.0, 5}).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(isotropicRemesh(s, {1.0, 0}).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(isotropicRemesh(SurfaceMesh{}).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(Retriangulation, IsotropicRemeshNeverProjectsAcrossAGap) {
  // Two unit spheres touching at a point: near it the global closest point of a moved vertex can
  // lie on the other sphere (12 faces straddle them with a global projection); each new face must
  // stay on the sphere it came from.
  const SurfaceMesh one = geometry::icosphere(3);
  SurfaceMesh two;
  two.V.resize(2 * one.numVertices(), 3);
  two.V << one.V, one.V.rowwise() + Eigen::RowVector3d(2.0, 0, 0);
  two.F.resize(2 * one.numFaces(), 3);
  two.F << one.F, one.F.array() + int32_t(one.numVertices());
  absl::StatusOr<Retriangulation> r = isotropicRemesh(two);
  ASSERT_TRUE(r.ok()) << r.status();
  expectOnSource(two, *r, "two spheres");
  const int64_t half = one.numFaces();
  for (int64_t f = 0; f < r->mesh.numFaces(); ++f) {
    const bool first = r->source[size_t(r->mesh.F(f, 0))].face < half;
    for (int c = 1; c < 3; ++c) EXPECT_EQ(r->source[size_t(r->mesh.F(f, c))].face < half, first) << "face " << f;
  }
}

TEST(Retriangulation, VariableDensityIsCoarseOnOneSideAndFineOnTheOther) {
  const SurfaceMesh s = testing::uvSphere(24, 32);
  const Retriangulation v = *variableDensity(s);
  // The principal axis of this sphere's vertices is z; count vertices per half.
  int64_t low = 0, high = 0, low_src = 0, high_src = 0;
  const double median = 0.0;
  for (int64_t i = 0; i < v.mesh.numVertices(); ++i) (v.mesh.V(i, 2) > median ? high : low) += 1;
  for (int64_t i = 0; i < s.numVertices(); ++i) (s.V(i, 2) > median ? high_src : low_src) += 1;
  EXPECT_NE((high > high_src), (low > low_src));  // one half gained vertices, the other lost them
}

TEST(Retriangulation, IsDeterministic) {
  const SurfaceMesh s = testing::uvSphere(12, 16);
  EXPECT_EQ(randomRemesh(s, 3).mesh.F, randomRemesh(s, 3).mesh.F);
  EXPECT_NE(randomRemesh(s, 3).mesh.F, randomRemesh(s, 4).mesh.F);
  EXPECT_EQ(removePatches(s, 0.2, 9).mesh.F, removePatches(s, 0.2, 9).mesh.F);
  EXPECT_EQ(coarsened(s)->mesh.F, coarsened(s)->mesh.F);
}

TEST(Retriangulation, TransferredEigenfunctionsStayMOrthonormal) {
  const SurfaceMesh s = testing::uvSphere(24, 32);
  geometry::EigenbasisOptions o;
  o.k = 16;
  const geometry::OperatorSet ops = testing::basicOperators(s);
  const geometry::Eigenbasis basis = geometry::computeEigenbasis(ops.L, ops.M, o);
  for (const auto& [what, r] :
       std::vector<std::pair<std::string, Retriangulation>>{{"subdivided", subdivided(s)},
                                                            {"coarsened", *coarsened(s)},
                                                            {"variable", *variableDensity(s)},
                                                            {"remeshed", randomRemesh(s, 2)},
                                                            {"isotropic", *isotropicRemesh(s)}}) {
    const Eigen::MatrixXd phi = transfer(s, r, basis.vectors);
    const Eigen::VectorXd M = testing::basicOperators(r.mesh).M;
    const Eigen::MatrixXd gram = phi.transpose() * M.asDiagonal() * phi;
    const double error = (gram - Eigen::MatrixXd::Identity(16, 16)).cwiseAbs().maxCoeff();
    EXPECT_LT(error, 0.1) << what;  // the stated tolerance: 0.1 for the first 16 modes
    RecordProperty(what + "_gram_error", std::to_string(error));
  }
}

}  // namespace
}  // namespace meshattn::train
