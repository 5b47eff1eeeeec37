#include "worker/geometry/operator_set.h"

#include <gtest/gtest.h>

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
