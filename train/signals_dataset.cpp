#include "train/signals_dataset.h"

#include <algorithm>
#include <filesystem>
#include <optional>
#include <random>

#include "absl/strings/str_cat.h"
#include "train/dataset_file.h"
#include "train/retriangulation.h"
#include "train/signal_targets.h"
#include "worker/cache/checksummed_file.h"
#include "worker/cache/content_hash.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::train {

namespace {

constexpr char kMagic[8] = {'M', 'A', 'S', 'I', 'G', 'D', 'S', '1'};

std::string cacheKey(const SkinnedCharacter& c, const SignalsDatasetOptions& o, const SignalTargets& targets) {
  cache::Sha256 h;
  h.update(kMagic, sizeof kMagic);
  h.update(targets.vectors.data(), sizeof(double) * size_t(targets.vectors.size()));
  hashInstanceInputs(h, c, o.sampling);
  h.updateValue(o.signals);
  for (Remeshing r : o.train_remeshing) h.updateValue(int(r));
  h.updateValue(-1);
  for (Remeshing r : o.test_remeshing) h.updateValue(int(r));
  if (!o.validation_remeshing.empty() || o.test_every_remeshing) {  // keys of older caches unchanged
    h.updateValue(-2);
    for (Remeshing r : o.validation_remeshing) h.updateValue(int(r));
    h.updateValue(o.test_every_remeshing);
  }
  // The independent re-meshing's algorithm version: a change to its output must change the key.
  constexpr int kIsotropicRemeshVersion = 3;  // 3: projected near each vertex's source face
  for (const auto* kinds : {&o.train_remeshing, &o.validation_remeshing, &o.test_remeshing}) {
    if (std::find(kinds->begin(), kinds->end(), Remeshing::kIsotropicRemesh) != kinds->end()) {
      h.updateValue(kIsotropicRemeshVersion);
      break;
    }
  }
  return cache::toHex(h.finish());
}

std::string serialize(const SignalsDataset& d) {
  DatasetWriter w;
  w.putMatrix(d.template_signals);
  w.put(int64_t(d.samples.size()));
  for (const SignalSample& s : d.samples) {
    w.put(int32_t(s.index));
    w.put(int32_t(s.split));
    w.put(int32_t(s.remeshing));
    w.putMatrix(s.mesh.V);
    w.putMatrix(s.mesh.F);
    w.putMatrix(s.signals);
    w.putMatrix(s.pose);
  }
  return w.bytes();
}

std::optional<SignalsDataset> deserialize(std::string_view bytes) {
  DatasetReader r(bytes);
  SignalsDataset d;
  r.getMatrix(&d.template_signals);
  const int64_t n = r.get<int64_t>();
  for (int64_t k = 0; r.ok() && k < n; ++k) {
    SignalSample s;
    s.index = r.get<int32_t>();
    s.split = Split(r.get<int32_t>());
    s.remeshing = Remeshing(r.get<int32_t>());
    r.getMatrix(&s.mesh.V);
    r.getMatrix(&s.mesh.F);
    r.getMatrix(&s.signals);
    r.getMatrix(&s.pose);
    d.samples.push_back(std::move(s));
  }
  if (!r.ok() || !r.done()) return std::nullopt;
  return d;
}

absl::StatusOr<Retriangulation> remesh(const geometry::SurfaceMesh& posed, Remeshing kind, uint64_t seed) {
  switch (kind) {
    case Remeshing::kOriginal:
      return identity(posed);
    case Remeshing::kCoarsened:
      return coarsened(posed, 0.5);
    case Remeshing::kSubdivided:
      return subdivided(posed);
    case Remeshing::kVariableDensity:
      return variableDensity(posed);
    case Remeshing::kRandomRemesh:
      return randomRemesh(posed, seed);
    case Remeshing::kIsotropicRemesh:
      return isotropicRemesh(posed);
  }
  return absl::InvalidArgumentError("unknown re-triangulation kind");
}

const std::vector<Remeshing>& kindsOf(const SignalsDatasetOptions& o, Split split) {
  if (split == Split::kTrain) return o.train_remeshing;
  if (split == Split::kValidation && !o.validation_remeshing.empty()) return o.validation_remeshing;
  return o.test_remeshing;
}

}  // namespace

const char* toString(Remeshing k) {
  switch (k) {
    case Remeshing::kOriginal:
      return "original";
    case Remeshing::kCoarsened:
      return "coarsened";
    case Remeshing::kSubdivided:
      return "subdivided";
    case Remeshing::kVariableDensity:
      return "variable_density";
    case Remeshing::kRandomRemesh:
      return "random_remesh";
    case Remeshing::kIsotropicRemesh:
      return "isotropic_remesh";
  }
  return "?";
}

std::vector<const SignalSample*> SignalsDataset::split(Split s) const {
  std::vector<const SignalSample*> out;
  for (const SignalSample& x : samples)
    if (x.split == s) out.push_back(&x);
  return out;
}

absl::StatusOr<SignalsDataset> buildSignalsDataset(const SkinnedCharacter& c, const SignalsDatasetOptions& o,
                                                   const std::string& cache_directory,
                                                   const geometry::Progress& progress) {
  if (o.signals < 1 || o.signals >= c.rest.numVertices()) {
    return absl::InvalidArgumentError(absl::StrCat("signals must be in [1, ", c.rest.numVertices() - 1, ")"));
  }
  const InstanceSampling& sampling = o.sampling;
  if (sampling.train < 0 || sampling.validation < 0 || sampling.test < 0 || o.train_remeshing.empty() ||
      o.test_remeshing.empty()) {
    return absl::InvalidArgumentError("split sizes must be non-negative and the re-triangulation lists non-empty");
  }
  absl::StatusOr<SignalTargets> targets = signalTargets(o.targets_folder, c.rest, o.signals, o.eigen_block_size);
  if (!targets.ok()) return targets.status();
  std::string path;
  if (!cache_directory.empty()) {
    path = (std::filesystem::path(cache_directory) / ("signals-" + cacheKey(c, o, *targets) + ".bin")).string();
    if (absl::StatusOr<std::string> payload = cache::readChecksummedFile(path, std::string_view(kMagic, sizeof kMagic));
        payload.ok()) {
      if (std::optional<SignalsDataset> cached = deserialize(*payload)) {
        cached->targets_sha256 = targets->sha256;
        return *std::move(cached);
      }
    }  // missing, truncated or corrupt: rebuilt below
  }
  SignalsDataset d;
  d.template_signals = targets->vectors;
  d.targets_sha256 = targets->sha256;
  const int total = sampling.total();
  for (int i = 0; i < total; ++i) {
    progress.check("instances", double(i) / double(std::max(1, total)));
    std::mt19937_64 rng = sampling.rng(i, 0x5157u);
    const Split split = sampling.splitOf(i);
    const std::vector<Remeshing>& kinds = kindsOf(o, split);
    const Instance instance = drawInstance(c, sampling, rng);
    absl::StatusOr<geometry::Vertices> V = poseVertices(instance.shaped, instance.pose);
    if (!V.ok()) return V.status();
    const geometry::SurfaceMesh posed{*V, c.rest.F};
    const uint64_t remesh_seed = rng();
    std::vector<Remeshing> chosen = {kinds[size_t(i) % kinds.size()]};
    if (split == Split::kTest && o.test_every_remeshing) chosen = kinds;
    for (Remeshing kind : chosen) {
      SignalSample s;
      s.index = i;
      s.split = split;
      s.remeshing = kind;
      s.pose = instance.pose;
      absl::StatusOr<Retriangulation> r = remesh(posed, kind, remesh_seed);
      if (!r.ok()) return absl::Status(r.status().code(), absl::StrCat("instance ", i, ": ", r.status().message()));
      s.mesh = r->mesh;
      s.signals = transfer(posed, *r, d.template_signals).cast<float>();
      d.samples.push_back(std::move(s));
    }
  }
  progress.check("instances", 1.0);
  if (!path.empty() && !cache::writeChecksummedFile(path, std::string_view(kMagic, sizeof kMagic), serialize(d)).ok()) {
    return absl::InternalError(absl::StrCat("cannot write the dataset cache ", path));
  }
  return d;
}

}  // namespace meshattn::train
