#include "train/hks_dataset.h"

#include <cctype>
#include <cmath>
#include <filesystem>
#include <map>
#include <optional>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "train/dataset_file.h"
#include "train/retriangulation.h"
#include "worker/cache/checksummed_file.h"
#include "worker/cache/content_hash.h"
#include "worker/geometry/heat_kernel_signature.h"
#include "worker/geometry/mesh_io.h"
#include "worker/geometry/mesh_validation.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::train {

namespace {

constexpr char kMagic[] = "MAHKSDS1";

// One mesh's entry, cached under a key of its file bytes and the options.
std::optional<HksSample> readCached(const std::string& path) {
  absl::StatusOr<std::string> payload = cache::readChecksummedFile(path, kMagic);
  if (!payload.ok()) return std::nullopt;
  DatasetReader r(*payload);
  HksSample s;
  s.split = Split(r.get<int32_t>());
  r.getMatrix(&s.mesh.V);
  r.getMatrix(&s.mesh.F);
  r.getMatrix(&s.hks);
  if (!r.ok() || !r.done()) return std::nullopt;
  return s;
}

bool writeCached(const std::string& path, const HksSample& s) {
  DatasetWriter w;
  w.put(int32_t(s.split));
  w.putMatrix(s.mesh.V);
  w.putMatrix(s.mesh.F);
  w.putMatrix(s.hks);
  return cache::writeChecksummedFile(path, kMagic, w.bytes()).ok();
}

}  // namespace

std::vector<const HksSample*> HksDataset::split(Split s) const {
  std::vector<const HksSample*> out;
  for (const HksSample& x : samples)
    if (x.split == s) out.push_back(&x);
  return out;
}

Split hksSplitOf(const std::string& name, const HksDatasetOptions& o) {
  const cache::Digest d = cache::sha256(name);
  const double u = double((uint32_t(d[0]) << 16) | (uint32_t(d[1]) << 8) | d[2]) / double(1 << 24);
  return u < o.test_fraction                           ? Split::kTest
         : u < o.test_fraction + o.validation_fraction ? Split::kValidation
                                                       : Split::kTrain;
}

std::string hksShapeGroup(const std::string& name) {
  std::string n = absl::AsciiStrToLower(name);
  if (absl::StartsWith(n, "refined_")) n = n.substr(8);
  size_t end = 0;
  while (end < n.size() && n[end] != '_' && n[end] != '-' &&
         !(end > 0 && std::isdigit(static_cast<unsigned char>(n[end])) &&
           std::isalpha(static_cast<unsigned char>(n[end - 1])))) {
    ++end;
  }
  return n.substr(0, end);
}

namespace {

// The k-fold splits of the samples: shapes dealt round-robin into `folds` folds in the order of
// their names' hashes.
void assignFolds(HksDataset& d, const HksDatasetOptions& o) {
  std::map<std::string, std::string> order;  // hash of the shape -> shape
  for (const HksSample& s : d.samples) {
    const std::string group = hksShapeGroup(s.name);
    order[cache::toHex(cache::sha256(group))] = group;
  }
  std::map<std::string, int> fold_of;
  int next = 0;
  for (const auto& [hash, group] : order) fold_of[group] = next++ % o.folds;
  for (HksSample& s : d.samples) {
    const int fold = fold_of[hksShapeGroup(s.name)];
    s.split = fold == o.fold ? Split::kTest : fold == (o.fold + 1) % o.folds ? Split::kValidation : Split::kTrain;
  }
}

// Why a mesh cannot be an HKS sample ("" when it can).
std::string unusableForHks(const geometry::ValidationReport& report, const HksDatasetOptions& o) {
  if (!report.isClosed()) return "not closed";
  if (!report.isManifold()) return "not manifold";
  if (!report.isOriented()) return "not consistently oriented";
  if (report.connected_components != 1) return absl::StrCat(report.connected_components, " components");
  if (report.zero_area_faces > 0) return "zero-area faces";
  if (report.num_vertices < o.min_vertices) {
    return absl::StrCat(report.num_vertices, " vertices, fewer than ", o.min_vertices);
  }
  return "";
}

std::string cachePath(const std::string& cache_directory, const geometry::SurfaceMesh& mesh,
                      const HksDatasetOptions& o) {
  cache::Sha256 h;
  h.update(kMagic, sizeof kMagic);
  h.update(mesh.V.data(), mesh.V.size() * sizeof(double));
  h.update(mesh.F.data(), mesh.F.size() * sizeof(int32_t));
  h.updateValue(o.eigenpairs).updateValue(o.times).updateValue(o.max_vertices).updateValue(o.min_vertices);
  return (std::filesystem::path(cache_directory) / ("hks-" + cache::toHex(h.finish()) + ".bin")).string();
}

// The sample of a usable mesh: unit area, centred, coarsened to max_vertices, its scaled HKS.
// The error says why it was left out.
absl::StatusOr<HksSample> hksSample(const std::string& name, const geometry::SurfaceMesh& mesh, double area,
                                    const HksDatasetOptions& o) {
  HksSample s;
  s.name = name;
  s.split = hksSplitOf(name, o);
  // Unit area, centred at the area-weighted centroid.
  geometry::SurfaceMesh m = mesh;
  const Eigen::RowVector3d centre = m.V.colwise().mean();
  m.V = (m.V.rowwise() - centre) / std::sqrt(area);
  if (m.numVertices() > o.max_vertices) {
    absl::StatusOr<Retriangulation> small = coarsened(m, double(o.max_vertices) / double(m.numVertices()));
    if (!small.ok()) return small.status();
    m = small->mesh;
    m.V /= std::sqrt(geometry::validateMesh(m).total_area);  // decimation changes the area a little
  }
  geometry::OperatorOptions ops;
  ops.vertex_operators = false;
  ops.eigen.k = o.eigenpairs;
  try {
    const geometry::OperatorSet set = geometry::computeOperators(m, ops);
    const Eigen::VectorXd t = geometry::hksTimes(set.eigenbasis.values, o.times);
    geometry::HksOptions h;
    h.scaled = true;
    s.hks = geometry::heatKernelSignature(set.eigenbasis, t, h).cast<float>();
  } catch (const std::exception& e) {
    return absl::InvalidArgumentError(e.what());
  }
  s.mesh = m;
  return s;
}

}  // namespace

absl::StatusOr<HksDataset> buildHksDataset(const std::vector<std::string>& paths, const HksDatasetOptions& o,
                                           const std::string& cache_directory, const geometry::Progress& progress) {
  if (o.eigenpairs < 2 || o.times < 1 || o.min_vertices < 4 || o.max_vertices < o.min_vertices) {
    return absl::InvalidArgumentError(
        "HKS dataset: need eigenpairs >= 2, times >= 1, 4 <= min_vertices <= max_vertices");
  }
  if (o.folds != 0 && (o.folds < 3 || o.fold < 0 || o.fold >= o.folds)) {
    return absl::InvalidArgumentError(
        absl::StrCat("HKS dataset: folds ", o.folds, " must be 0 or at least 3, and fold ", o.fold, " in [0, folds)"));
  }
  HksDataset d;
  for (size_t k = 0; k < paths.size(); ++k) {
    progress.check("meshes", double(k) / double(std::max<size_t>(1, paths.size())));
    const std::string name = std::filesystem::path(paths[k]).stem().string();
    absl::StatusOr<geometry::LoadedMesh> loaded = geometry::readMesh(paths[k]);
    if (!loaded.ok()) {
      d.skipped.push_back(absl::StrCat(name, ": ", loaded.status().message()));
      continue;
    }
    const std::string key_path = cache_directory.empty() ? "" : cachePath(cache_directory, loaded->mesh, o);
    if (!key_path.empty()) {
      if (std::optional<HksSample> cached = readCached(key_path)) {
        cached->name = name;
        cached->split = hksSplitOf(name, o);
        d.samples.push_back(*std::move(cached));
        continue;
      }
    }
    const geometry::ValidationReport report = geometry::validateMesh(loaded->mesh);
    if (const std::string why = unusableForHks(report, o); !why.empty()) {
      d.skipped.push_back(absl::StrCat(name, ": ", why));
      continue;
    }
    absl::StatusOr<HksSample> s = hksSample(name, loaded->mesh, report.total_area, o);
    if (!s.ok()) {
      d.skipped.push_back(absl::StrCat(name, ": ", s.status().message()));
      continue;
    }
    if (!key_path.empty() && !writeCached(key_path, *s)) {
      return absl::InternalError(absl::StrCat("cannot write the dataset cache ", key_path));
    }
    d.samples.push_back(*std::move(s));
  }
  progress.check("meshes", 1.0);
  if (o.folds > 0) assignFolds(d, o);
  return d;
}

}  // namespace meshattn::train
