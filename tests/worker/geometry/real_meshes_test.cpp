// Every mesh of CGAL 5.5.1's data set and assimp 5.2.5's OFF/PLY/STL/OBJ test models (including the
// deliberately invalid ones) either computes correct-looking operators or is refused with a clear
// error naming the problem. Fetched by scripts/fetch-test-data (pinned, SHA-256 checked).
#include <gtest/gtest.h>

#include <filesystem>

#include "tests/test_meshes.h"
#include "worker/geometry/geometry_error.h"
#include "worker/geometry/mesh_io.h"
#include "worker/geometry/mesh_validation.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::geometry {
namespace {

namespace fs = std::filesystem;

std::vector<std::string> meshFiles(const std::string& folder) {
  std::vector<std::string> files;
  const fs::path root = testing::externalDataPath(folder);
  if (!fs::exists(root)) return files;
  for (const auto& entry : fs::recursive_directory_iterator(root)) {
    if (!entry.is_regular_file()) continue;
    if (formatFromPath(entry.path().string()).ok()) files.push_back(entry.path().string());
  }
  std::sort(files.begin(), files.end());
  return files;
}

void checkOperators(const OperatorSet& ops, const std::string& file) {
  EXPECT_TRUE(Eigen::MatrixXd(ops.M).allFinite()) << file;
  EXPECT_GT(ops.M.minCoeff(), -1e-300) << file;
  EXPECT_LT((ops.L * Eigen::VectorXd::Ones(ops.num_vertices)).cwiseAbs().maxCoeff(),
            1e-8 * std::max(1.0, ops.L.diagonal().cwiseAbs().maxCoeff()))
      << file;
  EXPECT_TRUE(ops.eigenbasis.values.allFinite()) << file;
  EXPECT_GE(ops.eigenbasis.values.minCoeff(), 0.0) << file;
}

struct Outcome {
  int computed_strict = 0, computed_robust = 0, refused = 0;
};

Outcome runAll(const std::vector<std::string>& files) {
  Outcome outcome;
  for (const std::string& file : files) {
    SCOPED_TRACE(file);
    MeshReadOptions read;
    read.weld = true;
    absl::StatusOr<LoadedMesh> loaded = readMesh(file, read);
    if (!loaded.ok()) {
      // A refusal must say what is wrong, with the file named.
      EXPECT_NE(loaded.status().code(), absl::StatusCode::kInternal);
      EXPECT_NE(std::string(loaded.status().message()).find(fs::path(file).filename().string()), std::string::npos)
          << loaded.status();
      std::cout << "  refused " << fs::path(file).filename().string() << ": " << loaded.status().message() << "\n";
      ++outcome.refused;
      continue;
    }
    const ValidationReport report = validateMesh(loaded->mesh);
    OperatorOptions options;
    options.eigen.k = 16;
    options.vertex_operators = true;
    const absl::Status strict_ok = checkForOperators(report, OperatorMode::kStrict);
    if (strict_ok.ok()) {
      try {
        checkOperators(computeOperators(loaded->mesh, options), file);
        ++outcome.computed_strict;
        continue;
      } catch (const GeometryError& e) {
        // Only a numerical degeneracy the validator's thresholds let through may fall to robust mode.
        EXPECT_NE(e.kind(), GeometryErrorKind::kNonFinite) << e.what();
      }
    }
    const absl::Status robust_ok = checkForOperators(report, OperatorMode::kRobust);
    if (!robust_ok.ok()) {
      EXPECT_EQ(robust_ok.code(), absl::StatusCode::kInvalidArgument);
      EXPECT_FALSE(robust_ok.message().empty());
      std::cout << "  refused " << fs::path(file).filename().string() << ": " << robust_ok.message() << "\n";
      ++outcome.refused;
      continue;
    }
    options.mode = OperatorMode::kRobust;
    try {
      checkOperators(computeOperators(loaded->mesh, options), file);
      ++outcome.computed_robust;
    } catch (const GeometryError& e) {
      EXPECT_NE(e.kind(), GeometryErrorKind::kNonFinite) << e.what();
      EXPECT_FALSE(std::string(e.what()).empty());
      std::cout << "  refused " << fs::path(file).filename().string() << ": " << e.what() << "\n";
      ++outcome.refused;
    }
  }
  return outcome;
}

TEST(RealMeshes, EveryCgalMeshComputesOrIsRefusedClearly) {
  const std::vector<std::string> files = meshFiles("cgal");
  ASSERT_GE(files.size(), 100u) << "run scripts/fetch-test-data first";
  const Outcome o = runAll(files);
  std::cout << "CGAL: " << o.computed_strict << " strict, " << o.computed_robust << " robust, " << o.refused
            << " refused of " << files.size() << "\n";
  EXPECT_EQ(o.computed_strict + o.computed_robust + o.refused, static_cast<int>(files.size()));
}

TEST(RealMeshes, CgalClosedManifoldMeshesComputeInStrictMode) {
  for (const std::string name : {"armadillo.off", "camel.off", "cow.off", "elephant.off", "elk.off", "fandisk.off",
                                 "femur.off", "knot1.off", "triceratops.off"}) {
    SCOPED_TRACE(name);
    absl::StatusOr<LoadedMesh> loaded = readMesh(testing::externalDataPath("cgal/" + name));
    ASSERT_TRUE(loaded.ok()) << loaded.status();
    const ValidationReport r = validateMesh(loaded->mesh);
    EXPECT_TRUE(r.isClosed() && r.isManifold() && r.isOriented()) << r.summary();
    OperatorOptions o;
    o.eigen.k = 16;
    checkOperators(computeOperators(loaded->mesh, o), name);
  }
  EXPECT_EQ(validateMesh(readMesh(testing::externalDataPath("cgal/elk.off"))->mesh).genus, 1);
  EXPECT_EQ(validateMesh(readMesh(testing::externalDataPath("cgal/femur.off"))->mesh).genus, 2);
}

TEST(RealMeshes, AssimpModelsIncludingInvalidOnes) {
  const std::vector<std::string> files = meshFiles("assimp");
  ASSERT_GE(files.size(), 10u) << "run scripts/fetch-test-data first";
  const Outcome o = runAll(files);
  std::cout << "assimp: " << o.computed_strict << " strict, " << o.computed_robust << " robust, " << o.refused
            << " refused of " << files.size() << "\n";
  EXPECT_GE(o.refused, 3);  // empty.obj, empty.off, empty.ply at least
}

}  // namespace
}  // namespace meshattn::geometry
