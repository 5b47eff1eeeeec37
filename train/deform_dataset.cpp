#include "train/deform_dataset.h"

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <optional>
#include <random>

#include "absl/strings/str_cat.h"
#include "train/dataset_file.h"
#include "worker/cache/checksummed_file.h"
#include "worker/cache/content_hash.h"

namespace meshattn::train {

namespace {

constexpr char kMagic[] = "MADEFDS1";

std::string cacheKey(const SkinnedCharacter& c, const DeformDatasetOptions& o) {
  cache::Sha256 h;
  h.update(kMagic, sizeof kMagic);
  hashInstanceInputs(h, c, o.sampling);
  h.updateValue(o.arbitrary_source);
  return cache::toHex(h.finish());
}

std::string serialize(const DeformDataset& d) {
  DatasetWriter w;
  w.put(int64_t(d.samples.size()));
  for (const DeformSample& s : d.samples) {
    w.put(int32_t(s.index));
    w.put(int32_t(s.split));
    w.putMatrix(s.source.V);
    w.putMatrix(s.source.F);
    w.putMatrix(s.source_pose);
    w.putMatrix(s.target_pose);
    w.putMatrix(s.target);
  }
  return w.bytes();
}

std::optional<std::vector<DeformSample>> deserialize(std::string_view bytes) {
  DatasetReader r(bytes);
  std::vector<DeformSample> out;
  const int64_t n = r.get<int64_t>();
  for (int64_t k = 0; r.ok() && k < n; ++k) {
    DeformSample s;
    s.index = r.get<int32_t>();
    s.split = Split(r.get<int32_t>());
    r.getMatrix(&s.source.V);
    r.getMatrix(&s.source.F);
    r.getMatrix(&s.source_pose);
    r.getMatrix(&s.target_pose);
    r.getMatrix(&s.target);
    out.push_back(std::move(s));
  }
  if (!r.ok() || !r.done()) return std::nullopt;
  return out;
}

}  // namespace

std::vector<const DeformSample*> DeformDataset::split(Split s) const {
  std::vector<const DeformSample*> out;
  for (const DeformSample& x : samples)
    if (x.split == s) out.push_back(&x);
  return out;
}

std::vector<char> fingerVertices(const SkinnedCharacter& c) {
  std::vector<char> finger_joint(size_t(c.numJoints()), 0);
  for (int j = 0; j < c.numJoints(); ++j) {
    std::string n = c.joints[size_t(j)].name;
    std::transform(n.begin(), n.end(), n.begin(), [](unsigned char ch) { return char(std::tolower(ch)); });
    finger_joint[size_t(j)] = n.find("finger") != std::string::npos || n.find("thumb") != std::string::npos;
  }
  std::vector<char> out(size_t(c.rest.numVertices()), 0);
  for (int64_t i = 0; i < c.rest.numVertices(); ++i) {
    double best = -1;
    int dominant = -1;
    for (Eigen::SparseMatrix<double, Eigen::RowMajor>::InnerIterator it(c.weights, i); it; ++it) {
      if (it.value() > best) best = it.value(), dominant = int(it.col());
    }
    out[size_t(i)] = dominant >= 0 && finger_joint[size_t(dominant)];
  }
  return out;
}

absl::StatusOr<DeformDataset> buildDeformDataset(const SkinnedCharacter& c, const DeformDatasetOptions& o,
                                                 const std::string& cache_directory,
                                                 const geometry::Progress& progress) {
  const InstanceSampling& sampling = o.sampling;
  if (sampling.train < 0 || sampling.validation < 0 || sampling.test < 0) {
    return absl::InvalidArgumentError("split sizes must be non-negative");
  }
  DeformDataset d;
  d.finger_vertices = fingerVertices(c);
  std::string path;
  if (!cache_directory.empty()) {
    path = (std::filesystem::path(cache_directory) / ("deform-" + cacheKey(c, o) + ".bin")).string();
    if (absl::StatusOr<std::string> payload = cache::readChecksummedFile(path, kMagic); payload.ok()) {
      if (std::optional<std::vector<DeformSample>> cached = deserialize(*payload)) {
        d.samples = *std::move(cached);
        return d;
      }
    }
  }
  const int total = sampling.total();
  for (int i = 0; i < total; ++i) {
    progress.check("pairs", double(i) / double(std::max(1, total)));
    std::mt19937_64 rng = sampling.rng(i, 0xDEF0u);
    DeformSample s;
    s.index = i;
    s.split = sampling.splitOf(i);
    const Instance instance = drawInstance(c, sampling, rng);
    const SkinnedCharacter& shaped = instance.shaped;
    s.target_pose = instance.pose;
    s.source_pose = o.arbitrary_source ? randomPose(shaped, rng, sampling.pose) : Pose::Zero(c.numJoints(), 3);
    absl::StatusOr<geometry::Vertices> source = poseVertices(shaped, s.source_pose);
    absl::StatusOr<geometry::Vertices> target = poseVertices(shaped, s.target_pose);
    if (!source.ok()) return source.status();
    if (!target.ok()) return target.status();
    s.source = geometry::SurfaceMesh{*source, c.rest.F};
    s.target = *target;
    d.samples.push_back(std::move(s));
  }
  progress.check("pairs", 1.0);
  if (!path.empty() && !cache::writeChecksummedFile(path, kMagic, serialize(d)).ok()) {
    return absl::InternalError(absl::StrCat("cannot write the dataset cache ", path));
  }
  return d;
}

}  // namespace meshattn::train
