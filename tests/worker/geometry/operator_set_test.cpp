#include "worker/geometry/operator_set.h"

#include <gtest/gtest.h>

#include <stdexcept>
#include <vector>

#include "bench/peak_memory.h"
#include "tests/test_meshes.h"
#include "worker/geometry/geometry_error.h"
#include "worker/geometry/icosphere.h"

namespace meshattn::geometry {
namespace {

TEST(OperatorSet, ShapesAndFiniteness) {
  for (const auto& [name, mesh, closed] : testing::testMeshes()) {
    SCOPED_TRACE(name);
    OperatorOptions o;
    o.eigen.k = 8;
    const OperatorSet ops = computeOperators(mesh, o);
    const int64_t nv = mesh.numVertices(), nf = mesh.numFaces();
    EXPECT_EQ(ops.L.rows(), nv);
    EXPECT_EQ(ops.M.size(), nv);
    EXPECT_EQ(ops.G.rows(), 2 * nf);
    EXPECT_EQ(ops.G.cols(), nv);
    EXPECT_EQ(ops.frames.basis_x.rows(), nv);
    EXPECT_EQ(ops.vertex_gradient.grad_x.rows(), nv);
    EXPECT_EQ(ops.eigenbasis.vectors.rows(), nv);
    EXPECT_EQ(ops.eigenbasis.vectors.cols(), std::min<int64_t>(8, nv));
    EXPECT_GT(ops.bytes(), 0);
  }
}

TEST(OperatorSet, RefusesBrokenMeshesWithNamedElements) {
  SurfaceMesh m = icosphere(1);
  m.F(3, 1) = -4;
  try {
    computeOperators(m);
    FAIL();
  } catch (const GeometryError& e) {
    EXPECT_EQ(e.kind(), GeometryErrorKind::kInvalidMesh);
    EXPECT_EQ(std::string(e.what()), "face 3 references vertex -4 but the mesh has 42 vertices");
    EXPECT_EQ(toStatus(e).code(), absl::StatusCode::kInvalidArgument);
  }
  m = icosphere(1);
  m.V(2, 0) = std::numeric_limits<double>::infinity();
  EXPECT_THROW(computeOperators(m), GeometryError);
}

// The estimate the service reserves bounds what a computation allocates, and is not so loose that
// it would refuse what fits: measured with the allocator's statistics (bench/peak_memory.h).
TEST(OperatorSet, PeakMemoryEstimateBoundsTheMeasuredPeak) {
  for (const auto& [level, k] : {std::pair{5, 64}, std::pair{5, 128}, std::pair{6, 32}}) {
    const SurfaceMesh sphere = icosphere(level);
    OperatorOptions o;
    o.eigen.k = k;
    bench::PeakMemory memory;
    const OperatorSet ops = computeOperators(sphere, o);
    const double measured = memory.stopMegabytes() * (1 << 20);
    const double estimate = static_cast<double>(estimateOperatorPeakBytes(sphere.numVertices(), sphere.numFaces(), o));
    SCOPED_TRACE(::testing::Message() << sphere.numVertices() << " vertices, k = " << k << ": measured " << measured
                                      << ", estimated " << estimate);
    EXPECT_GE(estimate, measured);
    EXPECT_LE(estimate, 4 * measured);
  }
}

void expectSame(const OperatorSet& a, const OperatorSet& b) {
  EXPECT_EQ(a.num_vertices, b.num_vertices);
  EXPECT_EQ(a.faces, b.faces);
  EXPECT_EQ(a.edge_lengths, b.edge_lengths);
  EXPECT_EQ(a.face_areas, b.face_areas);
  EXPECT_EQ(a.mollification_epsilon, b.mollification_epsilon);
  EXPECT_EQ((a.L - b.L).norm(), 0.0);
  EXPECT_EQ(a.M, b.M);
  EXPECT_EQ((a.G - b.G).norm(), 0.0);
  EXPECT_EQ(a.frames.normal, b.frames.normal);
  EXPECT_EQ(a.frames.basis_x, b.frames.basis_x);
  EXPECT_EQ(a.frames.basis_y, b.frames.basis_y);
  EXPECT_EQ((a.vertex_gradient.grad_x - b.vertex_gradient.grad_x).norm(), 0.0);
  EXPECT_EQ((a.vertex_gradient.grad_y - b.vertex_gradient.grad_y).norm(), 0.0);
  EXPECT_EQ(a.eigenbasis.values, b.eigenbasis.values);
  EXPECT_EQ(a.eigenbasis.vectors, b.eigenbasis.vectors);
}

// The tiers computed one by one and merged are the set computed at once, and each tier holds only
// its own fields.
TEST(OperatorSet, TiersMergeIntoTheWholeSet) {
  for (const auto& [name, mesh, closed] : testing::testMeshes()) {
    SCOPED_TRACE(name);
    OperatorOptions o;
    o.mode = OperatorMode::kRobust;
    o.eigen.k = 8;
    const OperatorSet whole = computeOperators(mesh, o);
    OperatorSet merged = computeOperatorTier(OperatorTier::kIntrinsic, mesh, o, nullptr);
    EXPECT_EQ(merged.frames.basis_x.size(), 0);
    EXPECT_EQ(merged.vertex_gradient.grad_x.size(), 0);
    EXPECT_EQ(merged.eigenbasis.vectors.size(), 0);
    OperatorSet vertex = computeOperatorTier(OperatorTier::kVertex, mesh, o, &merged);
    OperatorSet eigen = computeOperatorTier(OperatorTier::kEigenpairs, mesh, o, &merged);
    EXPECT_EQ(vertex.L.nonZeros(), 0);
    EXPECT_EQ(vertex.eigenbasis.values.size(), 0);
    EXPECT_EQ(eigen.M.size(), 0);
    EXPECT_EQ(eigen.frames.normal.size(), 0);
    EXPECT_GT(eigen.timings.eigenpairs, 0.0);
    EXPECT_EQ(eigen.timings.laplacian, 0.0);
    moveOperatorTier(OperatorTier::kEigenpairs, std::move(eigen), merged);
    moveOperatorTier(OperatorTier::kVertex, std::move(vertex), merged);
    expectSame(merged, whole);
    // Split again: each part's bytes add up to the whole's.
    int64_t bytes = 0;
    OperatorSet rebuilt;
    for (OperatorTier tier : operatorTiers(o)) {
      OperatorSet part = operatorTierOf(tier, whole);
      bytes += part.bytes();
      moveOperatorTier(tier, std::move(part), rebuilt);
    }
    EXPECT_EQ(bytes, whole.bytes());
    expectSame(rebuilt, whole);
  }
}

TEST(OperatorSet, TiersFollowTheOptions) {
  OperatorOptions o;
  o.eigen.k = 0;
  o.vertex_operators = false;
  EXPECT_EQ(operatorTiers(o), std::vector<OperatorTier>{OperatorTier::kIntrinsic});
  o.eigen.k = 4;
  EXPECT_EQ(operatorTiers(o), (std::vector<OperatorTier>{OperatorTier::kIntrinsic, OperatorTier::kEigenpairs}));
  o.vertex_operators = true;
  EXPECT_EQ(operatorTiers(o),
            (std::vector<OperatorTier>{OperatorTier::kIntrinsic, OperatorTier::kVertex, OperatorTier::kEigenpairs}));
  EXPECT_STREQ(tierName(OperatorTier::kVertex), "vertex");
  // The vertex and eigenpair tiers are built on the intrinsic one, of the same mesh.
  const SurfaceMesh mesh = icosphere(1);
  try {
    computeOperatorTier(OperatorTier::kEigenpairs, mesh, o, nullptr);
    ADD_FAILURE() << "no intrinsic tier accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "the eigenpairs operators need the mesh's intrinsic tier");
  }
  const OperatorSet other = computeOperatorTier(OperatorTier::kIntrinsic, icosphere(2), o, nullptr);
  EXPECT_THROW(computeOperatorTier(OperatorTier::kVertex, mesh, o, &other), std::invalid_argument);
}

TEST(OperatorSet, ProgressIsReportedPerStage) {
  std::vector<std::string> stages;
  Progress p;
  p.report = [&](std::string_view stage, double) {
    if (stages.empty() || stages.back() != stage) stages.emplace_back(stage);
  };
  OperatorOptions o;
  o.eigen.k = 8;
  computeOperators(icosphere(2), o, p);
  const std::vector<std::string> expected = {"laplacian",        "mass",       "face_gradient",
                                             "frames_gradients", "eigenpairs", "done"};
  EXPECT_EQ(stages, expected);
}

}  // namespace
}  // namespace meshattn::geometry
