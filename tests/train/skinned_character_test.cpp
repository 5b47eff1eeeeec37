// The skinned characters meshattn trains on: the WebXR hand (GLB) and mrfixit (IQM) from
// scripts/fetch-data, against their known joint counts and bind poses, and LBS invariants.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "tests/test_meshes.h"
#include "train/gltf_loader.h"
#include "train/iqm_loader.h"
#include "worker/geometry/mesh_validation.h"

namespace meshattn::train {
namespace {

std::string characterPath(const std::string& relative) { return std::string(MESHATTN_CHARACTERS_DIR) + "/" + relative; }

const SkinnedCharacter& hand() {
  static const SkinnedCharacter c = [] {
    absl::StatusOr<SkinnedCharacter> h = loadGlbCharacter(characterPath("hand/left.glb"));
    EXPECT_TRUE(h.ok()) << h.status() << " (run scripts/fetch-data)";
    return h.ok() ? *h : SkinnedCharacter{};
  }();
  return c;
}

const IqmCharacter& mrfixit() {
  static const IqmCharacter c = [] {
    absl::StatusOr<IqmCharacter> m = loadIqmCharacter(characterPath("mrfixit/mrfixit.iqm"));
    EXPECT_TRUE(m.ok()) << m.status() << " (run scripts/fetch-data)";
    return m.ok() ? *m : IqmCharacter{};
  }();
  return c;
}

double diagonal(const geometry::Vertices& V) { return geometry::boundingBox(V).diagonal(); }

TEST(GlbLoader, TheHandHasItsKnownJointsAndVertices) {
  const SkinnedCharacter& h = hand();
  ASSERT_EQ(h.numJoints(), 25);
  EXPECT_EQ(h.rest.numVertices(), 1159);  // 1,360 in the file, split by UV seams
  EXPECT_EQ(h.rest.numFaces(), 2314);
  EXPECT_EQ(h.joints[0].parent, -1);
  EXPECT_GE(h.jointIndex("index-finger-tip"), 0);
  EXPECT_TRUE(validateCharacter(h).ok());
  const geometry::ValidationReport r = geometry::validateMesh(h.rest);
  EXPECT_EQ(r.connected_components, 1);
  EXPECT_TRUE(r.isClosed());
  EXPECT_EQ(r.genus, 0);
}

TEST(GlbLoader, BothHandsLoadAndBadFilesAreRefused) {
  absl::StatusOr<SkinnedCharacter> right = loadGlbCharacter(characterPath("hand/right.glb"));
  ASSERT_TRUE(right.ok()) << right.status();
  EXPECT_EQ(right->numJoints(), 25);
  std::ifstream in(characterPath("hand/left.glb"), std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  const std::string bytes = s.str();
  EXPECT_EQ(glbCharacterFromBytes(bytes.substr(0, bytes.size() / 2), "half").status().code(),
            absl::StatusCode::kInvalidArgument);
  const absl::Status magic = glbCharacterFromBytes("not a glb at all, really not", "x").status();
  EXPECT_EQ(magic.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(magic.message().find("magic"), std::string::npos);
  EXPECT_EQ(loadGlbCharacter("/nonexistent.glb").status().code(), absl::StatusCode::kNotFound);
}

TEST(Lbs, TheZeroPoseReturnsTheRestMesh) {
  for (const SkinnedCharacter* c : {&hand(), &mrfixit().character}) {
    absl::StatusOr<geometry::Vertices> V = poseVertices(*c, Pose::Zero(c->numJoints(), 3));
    ASSERT_TRUE(V.ok()) << V.status();
    EXPECT_LT((*V - c->rest.V).cwiseAbs().maxCoeff(), 1e-9 * diagonal(c->rest.V)) << c->name;
  }
}

TEST(Lbs, RotatingTheRootIsRigid) {
  const SkinnedCharacter& h = hand();
  Pose pose = Pose::Zero(h.numJoints(), 3);
  pose.row(0) << 0.3, -0.4, 0.5;
  const geometry::Vertices V = *poseVertices(h, pose);
  for (int64_t i = 0; i + 37 < h.rest.numVertices(); i += 37) {
    // Bind matrices are float32 in the file: rigid to float precision.
    EXPECT_NEAR((V.row(i) - V.row(i + 37)).norm(), (h.rest.V.row(i) - h.rest.V.row(i + 37)).norm(),
                1e-6 * diagonal(h.rest.V));
  }
  EXPECT_GT((V - h.rest.V).rowwise().norm().maxCoeff(), 1e-3 * diagonal(h.rest.V));
}

TEST(Lbs, AFingerJointMovesOnlyItsSkinnedVertices) {
  const SkinnedCharacter& h = hand();
  const int j = h.jointIndex("index-finger-phalanx-proximal");
  ASSERT_GE(j, 0);
  Pose pose = Pose::Zero(h.numJoints(), 3);
  pose.row(j) << 0.0, 0.0, 0.8;
  const geometry::Vertices V = *poseVertices(h, pose);
  // Joints whose transform changes: j and its descendants.
  std::vector<char> moved(size_t(h.numJoints()), 0);
  for (int q = 0; q < h.numJoints(); ++q)
    moved[size_t(q)] = q == j || (h.joints[size_t(q)].parent >= 0 && moved[size_t(h.joints[size_t(q)].parent)]);
  int64_t moving = 0;
  for (int64_t i = 0; i < h.rest.numVertices(); ++i) {
    double w = 0;
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(h.weights, i); it; ++it) {
      if (moved[size_t(it.col())]) w += it.value();
    }
    const double d = (V.row(i) - h.rest.V.row(i)).norm();
    if (w == 0) {
      EXPECT_LT(d, 1e-12) << "vertex " << i;
    }
    moving += d > 1e-6;
  }
  EXPECT_GT(moving, 20);
}

TEST(Lbs, JointLimitsClampAndBadPosesAreRefused) {
  const SkinnedCharacter& h = hand();
  Pose pose = Pose::Zero(h.numJoints(), 3);
  pose.row(3) << 10.0, 0, 0;
  EXPECT_NEAR(clampToLimits(h, pose).row(3).norm(), h.joints[3].limit_radians, 1e-12);
  Pose at_limit = pose;
  at_limit.row(3) << h.joints[3].limit_radians, 0, 0;
  EXPECT_LT((*poseVertices(h, pose) - *poseVertices(h, at_limit)).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_EQ(poseVertices(h, Pose::Zero(3, 3)).status().code(), absl::StatusCode::kInvalidArgument);
  pose(0, 0) = std::nan("");
  EXPECT_EQ(poseVertices(h, pose).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(IqmLoader, MrfixitHasItsJointsAnimationAndOutwardFaces) {
  const IqmCharacter& m = mrfixit();
  EXPECT_EQ(m.character.numJoints(), 75);
  EXPECT_EQ(m.character.rest.numFaces(), 2988);
  EXPECT_EQ(m.character.rest.numVertices(), 1504);
  ASSERT_EQ(m.animations.size(), 1u);
  EXPECT_EQ(m.animations[0].local.size(), 101u);
  double volume = 0;
  const auto& R = m.character.rest;
  for (Eigen::Index t = 0; t < R.F.rows(); ++t)
    volume += R.V.row(R.F(t, 0)).dot(R.V.row(R.F(t, 1)).cross(R.V.row(R.F(t, 2))));
  EXPECT_GT(volume, 0);
  EXPECT_EQ(iqmCharacterFromBytes("INTERQUAKEMODEL", "short").status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(LargestPiece, KeepsTheBiggestComponentWithItsWeights) {
  // One-piece characters come back unchanged.
  EXPECT_EQ(largestPiece(hand()).rest.F, hand().rest.F);
  EXPECT_EQ(largestPiece(mrfixit().character).rest.V, mrfixit().character.rest.V);
  // The hand beside a small tetrahedron weighted to the last joint: the hand is kept, exactly.
  SkinnedCharacter two = hand();
  const int64_t n = two.rest.numVertices();
  two.rest.V.conservativeResize(n + 4, 3);
  two.rest.V.bottomRows(4) << 1, 0, 0, 2, 0, 0, 1, 1, 0, 1, 0, 1;
  const geometry::Faces F = two.rest.F;
  two.rest.F.resize(F.rows() + 4, 3);
  two.rest.F.topRows(F.rows()) = F;
  two.rest.F.bottomRows(4) << n, n + 2, n + 1, n, n + 1, n + 3, n + 1, n + 2, n + 3, n, n + 3, n + 2;
  Eigen::SparseMatrix<double, Eigen::RowMajor> W(n + 4, two.numJoints());
  std::vector<Eigen::Triplet<double>> entries;
  for (int64_t v = 0; v < n; ++v)
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(hand().weights, v); it; ++it)
      entries.emplace_back(v, it.col(), it.value());
  for (int64_t v = n; v < n + 4; ++v) entries.emplace_back(v, two.numJoints() - 1, 1.0);
  W.setFromTriplets(entries.begin(), entries.end());
  two.weights = W;
  ASSERT_TRUE(validateCharacter(two).ok()) << validateCharacter(two);
  const SkinnedCharacter kept = largestPiece(two);
  EXPECT_EQ(kept.rest.V, hand().rest.V);
  EXPECT_EQ(kept.rest.F, hand().rest.F);
  EXPECT_TRUE(kept.weights.isApprox(hand().weights));
  EXPECT_TRUE(validateCharacter(kept).ok());
}

TEST(IqmLoader, FrankiesBodyIsItsLargestPiece) {
  absl::StatusOr<IqmCharacter> f = loadIqmCharacter(characterPath("frankie/Frankie.iqm"));
  ASSERT_TRUE(f.ok()) << f.status() << " (run scripts/fetch-data)";
  EXPECT_EQ(f->character.numJoints(), 52);
  const geometry::ValidationReport whole = geometry::validateMesh(f->character.rest);
  EXPECT_GT(whole.connected_components, 1);  // body, tail, eyes
  const SkinnedCharacter body = largestPiece(f->character);
  ASSERT_TRUE(validateCharacter(body).ok()) << validateCharacter(body);
  const geometry::ValidationReport piece = geometry::validateMesh(body.rest);
  EXPECT_EQ(piece.connected_components, 1);
  EXPECT_EQ(piece.non_manifold_edges, 0);
  EXPECT_GT(body.rest.numVertices(), f->character.rest.numVertices() / 2);
  RecordProperty("body_vertices", std::to_string(body.rest.numVertices()));
  // A pose moves the body smoothly: no vertex travels farther than the rotated limbs allow.
  Pose pose = Pose::Zero(body.numJoints(), 3);
  pose.row(body.numJoints() / 2) << 0.3, 0.0, 0.0;
  absl::StatusOr<geometry::Vertices> V = poseVertices(body, pose);
  ASSERT_TRUE(V.ok()) << V.status();
  EXPECT_LT((*V - body.rest.V).rowwise().norm().maxCoeff(), diagonal(body.rest.V));
}

TEST(IqmLoader, RecordedFramesBecomePosesThatReproduceThem) {
  const IqmCharacter& m = mrfixit();
  const SkinnedCharacter& c = m.character;
  const double diag = diagonal(c.rest.V);
  double worst = 0, moved = 0;
  for (int f = 0; f < int(m.animations[0].local.size()); f += 10) {
    const geometry::Vertices recorded = frameVertices(c, m.animations[0], f);
    const geometry::Vertices posed = *poseVertices(c, framePose(c, m.animations[0], f));
    // Translations of the recording are dropped: compare shapes after removing the mean.
    const Eigen::RowVector3d a = recorded.colwise().mean(), b = posed.colwise().mean();
    worst = std::max(worst, ((recorded.rowwise() - a) - (posed.rowwise() - b)).rowwise().norm().maxCoeff());
    moved = std::max(moved, (recorded - c.rest.V).rowwise().norm().maxCoeff());
  }
  EXPECT_GT(moved, 1e-3 * diag);  // the animation moves the character
  EXPECT_LT(worst, 1e-3 * diag);  // and the pose vectors reproduce it (measured 1e-4)
  RecordProperty("worst_relative_error", std::to_string(worst / diag));
}

}  // namespace
}  // namespace meshattn::train
