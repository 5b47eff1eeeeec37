// Signal targets are data: the dataset's targets do not change with the eigensolver once their
// file exists, the committed targets of the bundled characters are eigenfunctions of their
// templates, and a damaged or foreign file is refused.
#include "train/signal_targets.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "tests/scratch_directory.h"
#include "tests/train/test_characters.h"
#include "train/gltf_loader.h"
#include "train/iqm_loader.h"
#include "train/signals_dataset.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::train {
namespace {

namespace fs = std::filesystem;
using testing::hand;

// max over the columns of |L phi - lambda M phi| / (max(lambda, 1) max |M phi|), and
// max |Phi^T M Phi - I|.
std::pair<double, double> eigenResiduals(const geometry::SurfaceMesh& mesh, const Eigen::MatrixXd& phi) {
  geometry::OperatorOptions o;
  o.vertex_operators = false;
  o.eigen.k = 0;
  const geometry::OperatorSet ops = geometry::computeOperators(mesh, o);
  const Eigen::MatrixXd Mphi = ops.M.asDiagonal() * phi;
  const Eigen::MatrixXd Lphi = ops.L * phi;
  double residual = 0;
  for (Eigen::Index j = 0; j < phi.cols(); ++j) {
    const double lambda = phi.col(j).dot(Lphi.col(j));
    const double scale = std::max(lambda, 1.0) * std::max(1e-300, Mphi.col(j).cwiseAbs().maxCoeff());
    residual = std::max(residual, (Lphi.col(j) - lambda * Mphi.col(j)).cwiseAbs().maxCoeff() / scale);
  }
  const Eigen::MatrixXd gram = phi.transpose() * Mphi;
  return {residual, (gram - Eigen::MatrixXd::Identity(phi.cols(), phi.cols())).cwiseAbs().maxCoeff()};
}

TEST(SignalTargets, OnceWrittenTheyDoNotDependOnTheEigensolverBlockSize) {
  const std::string dir = testing::scratchDirectory("targets");
  absl::StatusOr<SignalTargets> first = signalTargets(dir, hand().rest, 16, 16);
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_TRUE(first->computed);
  EXPECT_EQ(first->sha256.size(), 64u);
  EXPECT_TRUE(fs::exists(signalTargetsPath(dir, hand().rest, 16)));
  for (int block : {8, 16, 32}) {
    absl::StatusOr<SignalTargets> again = signalTargets(dir, hand().rest, 16, block);
    ASSERT_TRUE(again.ok()) << again.status();
    EXPECT_FALSE(again->computed);
    EXPECT_EQ(again->sha256, first->sha256);
    EXPECT_EQ(again->vectors, first->vectors) << "block " << block;  // bit for bit
  }
  // The same through the dataset: every instance's targets, whatever the solver's block size.
  SignalsDatasetOptions o;
  o.signals = 16;
  o.sampling.train = 2;
  o.sampling.validation = 1;
  o.sampling.test = 4;
  o.targets_folder = dir;
  o.eigen_block_size = 16;
  const SignalsDataset a = *buildSignalsDataset(hand(), o);
  o.eigen_block_size = 8;
  const SignalsDataset b = *buildSignalsDataset(hand(), o);
  ASSERT_EQ(a.samples.size(), b.samples.size());
  for (size_t i = 0; i < a.samples.size(); ++i) EXPECT_EQ(a.samples[i].signals, b.samples[i].signals);
  EXPECT_EQ(a.targets_sha256, first->sha256);
}

TEST(SignalTargets, ADamagedOrForeignFileIsRefused) {
  const std::string dir = testing::scratchDirectory("targets_bad");
  ASSERT_TRUE(signalTargets(dir, hand().rest, 8).ok());
  const std::string path = signalTargetsPath(dir, hand().rest, 8);
  {
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(100);
    f.put('\x7f');
  }
  EXPECT_EQ(signalTargets(dir, hand().rest, 8).status().code(), absl::StatusCode::kDataLoss);
  // Another mesh's targets under this mesh's name.
  geometry::SurfaceMesh moved = hand().rest;
  moved.V.array() += 1.0;
  ASSERT_TRUE(signalTargets(dir, moved, 8).ok());
  fs::copy_file(signalTargetsPath(dir, moved, 8), path, fs::copy_options::overwrite_existing);
  absl::StatusOr<SignalTargets> foreign = signalTargets(dir, hand().rest, 8);
  EXPECT_EQ(foreign.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(foreign.status().message().find("another mesh"), std::string::npos);
}

// The committed targets (data/targets) of the bundled characters: present, read not computed,
// and eigenfunctions of their templates, M-orthonormal.
TEST(SignalTargets, CommittedTargetsAreTheTemplatesEigenfunctions) {
  const std::string folder = std::string(MESHATTN_DATA_DIR) + "/targets";
  absl::StatusOr<IqmCharacter> mrfixit = loadIqmCharacter(testing::characterPath("mrfixit/mrfixit.iqm"));
  ASSERT_TRUE(mrfixit.ok()) << mrfixit.status();
  for (const SkinnedCharacter* c : std::vector<const SkinnedCharacter*>{&hand(), &mrfixit->character}) {
    SCOPED_TRACE(c->name);
    ASSERT_TRUE(fs::exists(signalTargetsPath(folder, c->rest, 64)));
    absl::StatusOr<SignalTargets> t = signalTargets(folder, c->rest, 64);
    ASSERT_TRUE(t.ok()) << t.status();
    EXPECT_FALSE(t->computed);
    const auto [residual, orthonormality] = eigenResiduals(c->rest, t->vectors);
    EXPECT_LT(residual, 1e-4);  // a wrong vector would be O(1)
    EXPECT_LT(orthonormality, 1e-8);
  }
}

}  // namespace
}  // namespace meshattn::train
