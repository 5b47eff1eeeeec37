#include "train/signals_dataset.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <set>

#include "tests/scratch_directory.h"
#include "tests/test_meshes.h"
#include "tests/train/test_characters.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::train {
namespace {

using testing::hand;

SignalsDatasetOptions small() {
  SignalsDatasetOptions o;
  o.signals = 16;
  o.sampling.train = 4;
  o.sampling.validation = 2;
  o.sampling.test = 4;
  return o;
}

TEST(SignalsDataset, TemplateSignalsAreMOrthonormalAndPosedInstancesCarryThemExactly) {
  const SignalsDataset d = *buildSignalsDataset(hand(), small());
  geometry::OperatorOptions o;
  o.vertex_operators = false;
  o.eigen.k = 0;
  const Eigen::VectorXd M = geometry::computeOperators(hand().rest, o).M;
  const Eigen::MatrixXd gram = d.template_signals.transpose() * M.asDiagonal() * d.template_signals;
  EXPECT_LT((gram - Eigen::MatrixXd::Identity(16, 16)).cwiseAbs().maxCoeff(), 1e-8);
  ASSERT_EQ(d.samples.size(), 10u);
  for (const SignalSample& s : d.samples) {
    ASSERT_EQ(s.signals.rows(), s.mesh.numVertices());
    ASSERT_EQ(s.signals.cols(), 16);
    if (s.remeshing == Remeshing::kOriginal) {
      EXPECT_EQ(s.mesh.F, hand().rest.F);
      EXPECT_LT((s.signals.cast<double>() - d.template_signals).cwiseAbs().maxCoeff(), 1e-6);
      EXPECT_GT((s.mesh.V - hand().rest.V).rowwise().norm().maxCoeff(), 1e-4);  // posed, not the rest
    }
  }
  // Every held-out kind appears in the test split.
  std::set<Remeshing> kinds;
  for (const SignalSample* s : d.split(Split::kTest)) kinds.insert(s->remeshing);
  EXPECT_EQ(kinds.size(), 4u);
}

TEST(SignalsDataset, SplitsNeverShareAPose) {
  const SignalsDataset d = *buildSignalsDataset(hand(), small());
  for (const SignalSample* a : d.split(Split::kTrain)) {
    for (Split other : {Split::kValidation, Split::kTest}) {
      for (const SignalSample* b : d.split(other)) EXPECT_GT((a->pose - b->pose).norm(), 1e-6);
    }
  }
}

TEST(SignalsDataset, IsDeterministicAndCachedOnDisk) {
  const std::string dir = testing::scratchDirectory("signals-cache");
  const SignalsDataset a = *buildSignalsDataset(hand(), small(), dir);
  ASSERT_EQ(std::distance(std::filesystem::directory_iterator(dir), std::filesystem::directory_iterator{}), 1);
  const SignalsDataset b = *buildSignalsDataset(hand(), small());       // fresh, no cache
  const SignalsDataset c = *buildSignalsDataset(hand(), small(), dir);  // from the cache
  for (size_t i = 0; i < a.samples.size(); ++i) {
    EXPECT_EQ(a.samples[i].mesh.V, b.samples[i].mesh.V);
    EXPECT_EQ(a.samples[i].mesh.F, c.samples[i].mesh.F);
    EXPECT_EQ(a.samples[i].signals, c.samples[i].signals);
    EXPECT_EQ(a.samples[i].pose, c.samples[i].pose);
  }
  // A corrupt cache file is rebuilt, not returned.
  const auto file = std::filesystem::directory_iterator(dir)->path();
  std::fstream f(file, std::ios::in | std::ios::out | std::ios::binary);
  f.seekp(200);
  f.put('\x55');
  f.close();
  const SignalsDataset rebuilt = *buildSignalsDataset(hand(), small(), dir);
  EXPECT_EQ(rebuilt.samples[0].signals, a.samples[0].signals);
  SignalsDatasetOptions other = small();
  other.sampling.seed = 2;
  EXPECT_NE(buildSignalsDataset(hand(), other)->samples[0].pose, a.samples[0].pose);
}

TEST(SignalsDataset, PairedTestScoresEveryInstanceInEveryKind) {
  SignalsDatasetOptions o = small();
  o.train_remeshing = {Remeshing::kOriginal};
  o.validation_remeshing = {Remeshing::kOriginal};
  o.test_remeshing = {Remeshing::kOriginal, Remeshing::kCoarsened, Remeshing::kIsotropicRemesh};
  o.test_every_remeshing = true;
  const SignalsDataset d = *buildSignalsDataset(hand(), o);
  for (Split split : {Split::kTrain, Split::kValidation}) {
    for (const SignalSample* s : d.split(split)) {
      EXPECT_EQ(s->remeshing, Remeshing::kOriginal) << toString(split);
      EXPECT_EQ(s->mesh.F, hand().rest.F);
    }
  }
  // Each test instance once per kind, all with the instance's pose.
  std::map<int, std::vector<const SignalSample*>> by_instance;
  for (const SignalSample* s : d.split(Split::kTest)) by_instance[s->index].push_back(s);
  ASSERT_EQ(by_instance.size(), 4u);
  for (const auto& [index, samples] : by_instance) {
    ASSERT_EQ(samples.size(), 3u) << index;
    std::set<Remeshing> kinds;
    for (const SignalSample* s : samples) {
      kinds.insert(s->remeshing);
      EXPECT_EQ(s->pose, samples[0]->pose) << index;
      ASSERT_EQ(s->signals.rows(), s->mesh.numVertices());
    }
    EXPECT_EQ(kinds.size(), 3u) << index;
    // The independent re-meshing: about as many vertices, few of them where the posed hand's are.
    const SignalSample* original = samples[0];
    for (const SignalSample* s : samples) {
      if (s->remeshing != Remeshing::kIsotropicRemesh) continue;
      EXPECT_NEAR(double(s->mesh.numVertices()) / double(original->mesh.numVertices()), 1.0, 0.35) << index;
      int64_t shared = 0;
      for (int64_t v = 0; v < s->mesh.numVertices(); ++v) {
        shared += (original->mesh.V.rowwise() - s->mesh.V.row(v)).rowwise().norm().minCoeff() < 1e-9;
      }
      EXPECT_LT(double(shared), 0.2 * double(s->mesh.numVertices())) << index << ": " << shared << " shared";
      // The transferred signals are interpolations of the template's: within their range.
      EXPECT_LE(s->signals.cwiseAbs().maxCoeff(), original->signals.cwiseAbs().maxCoeff() * (1 + 1e-6)) << index;
    }
  }
  // Cycled, the same options give one sample per test instance and another cache key.
  SignalsDatasetOptions cycled = o;
  cycled.test_every_remeshing = false;
  EXPECT_EQ(buildSignalsDataset(hand(), cycled)->split(Split::kTest).size(), 4u);
}

TEST(SignalsDataset, BadOptionsAreRefused) {
  SignalsDatasetOptions o = small();
  o.signals = 0;
  EXPECT_EQ(buildSignalsDataset(hand(), o).status().code(), absl::StatusCode::kInvalidArgument);
  o = small();
  o.test_remeshing.clear();
  EXPECT_EQ(buildSignalsDataset(hand(), o).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace meshattn::train
