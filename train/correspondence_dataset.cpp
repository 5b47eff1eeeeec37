#include "train/correspondence_dataset.h"

#include <filesystem>
#include <optional>
#include <random>

#include "absl/strings/str_cat.h"
#include "train/dataset_file.h"
#include "worker/cache/checksummed_file.h"
#include "worker/cache/content_hash.h"
#include "worker/geometry/heat_geodesics.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::train {

namespace {

constexpr char kMagic[8] = {'M', 'A', 'C', 'O', 'R', 'D', 'S', '2'};

std::string cacheKey(const SkinnedCharacter& c, const CorrespondenceDatasetOptions& o) {
  cache::Sha256 h;
  h.update(kMagic, sizeof kMagic);
  hashInstanceInputs(h, c, o.sampling);
  h.updateValue(int32_t(o.partial));
  h.updateValue(o.max_removed);
  return cache::toHex(h.finish());
}

void putPoints(DatasetWriter& w, const std::vector<SurfacePoint>& points) {
  Eigen::VectorXi faces(Eigen::Index(points.size()));
  Eigen::MatrixXd bary(Eigen::Index(points.size()), 3);
  for (size_t i = 0; i < points.size(); ++i) {
    faces(Eigen::Index(i)) = points[i].face;
    bary.row(Eigen::Index(i)) = points[i].barycentric.transpose();
  }
  w.putMatrix(faces);
  w.putMatrix(bary);
}

void getPoints(DatasetReader& r, std::vector<SurfacePoint>* points) {
  Eigen::VectorXi faces;
  Eigen::MatrixXd bary;
  r.getMatrix(&faces);
  r.getMatrix(&bary);
  if (!r.ok() || bary.rows() != faces.size() || bary.cols() != 3) return;
  points->resize(size_t(faces.size()));
  for (Eigen::Index i = 0; i < faces.size(); ++i) (*points)[size_t(i)] = {faces(i), bary.row(i).transpose()};
}

std::string serialize(const CorrespondenceDataset& d) {
  DatasetWriter w;
  w.putMatrix(d.template_faces);
  w.put(int64_t(d.pairs.size()));
  for (const CorrespondencePair& p : d.pairs) {
    w.put(int32_t(p.index));
    w.put(int32_t(p.split));
    w.put(p.removed_fraction);
    w.putMatrix(p.a.V);
    w.putMatrix(p.a.F);
    w.putMatrix(p.b.V);
    w.putMatrix(p.b.F);
    putPoints(w, p.a_points);
    putPoints(w, p.b_points);
    w.putMatrix(p.a_surface);
  }
  return w.bytes();
}

std::optional<CorrespondenceDataset> deserialize(std::string_view bytes) {
  DatasetReader r(bytes);
  CorrespondenceDataset d;
  r.getMatrix(&d.template_faces);
  const int64_t n = r.get<int64_t>();
  for (int64_t k = 0; r.ok() && k < n; ++k) {
    CorrespondencePair p;
    p.index = r.get<int32_t>();
    p.split = Split(r.get<int32_t>());
    p.removed_fraction = r.get<double>();
    r.getMatrix(&p.a.V);
    r.getMatrix(&p.a.F);
    r.getMatrix(&p.b.V);
    r.getMatrix(&p.b.F);
    getPoints(r, &p.a_points);
    getPoints(r, &p.b_points);
    r.getMatrix(&p.a_surface);
    d.pairs.push_back(std::move(p));
  }
  if (!r.ok() || !r.done()) return std::nullopt;
  return d;
}

// The template points of a partial mesh cut from `remeshed`: the cuts keep vertices, so
// each partial vertex is a vertex of `remeshed` (a one-hot point), whose template point it takes.
std::vector<SurfacePoint> composePartial(const Retriangulation& remeshed, const Retriangulation& partial) {
  std::vector<SurfacePoint> out;
  out.reserve(partial.source.size());
  for (const SurfacePoint& p : partial.source)
    out.push_back(remeshed.source[size_t(nearestSourceVertex(remeshed.mesh, p))]);
  return out;
}

}  // namespace

const char* toString(PartialCut cut) {
  switch (cut) {
    case PartialCut::kNone:
      return "none";
    case PartialCut::kRandomFaces:
      return "random faces";
    case PartialCut::kPatches:
      return "patches";
  }
  return "?";
}

std::vector<const CorrespondencePair*> CorrespondenceDataset::split(Split s) const {
  std::vector<const CorrespondencePair*> out;
  for (const CorrespondencePair& p : pairs)
    if (p.split == s) out.push_back(&p);
  return out;
}

absl::StatusOr<CorrespondenceDataset> buildCorrespondenceDataset(const SkinnedCharacter& c,
                                                                 const CorrespondenceDatasetOptions& o,
                                                                 const std::string& cache_directory,
                                                                 const geometry::Progress& progress) {
  const InstanceSampling& sampling = o.sampling;
  if (sampling.train < 0 || sampling.validation < 0 || sampling.test < 0) {
    return absl::InvalidArgumentError("split sizes must be non-negative");
  }
  if (!(o.max_removed >= 0.0 && o.max_removed < 0.9)) {
    return absl::InvalidArgumentError(absl::StrCat("max_removed ", o.max_removed, " is outside [0, 0.9)"));
  }
  std::string path;
  if (!cache_directory.empty()) {
    path = (std::filesystem::path(cache_directory) / ("correspondence-" + cacheKey(c, o) + ".bin")).string();
    if (absl::StatusOr<std::string> payload = cache::readChecksummedFile(path, std::string_view(kMagic, sizeof kMagic));
        payload.ok()) {
      if (std::optional<CorrespondenceDataset> cached = deserialize(*payload)) return *std::move(cached);
    }
  }
  CorrespondenceDataset d;
  d.template_faces = c.rest.F;
  const int total = sampling.total();
  for (int i = 0; i < total; ++i) {
    progress.check("pairs", double(i) / double(std::max(1, total)));
    std::mt19937_64 rng = sampling.rng(i, 0xC022u);
    CorrespondencePair p;
    p.index = i;
    p.split = sampling.splitOf(i);
    const Instance first = drawInstance(c, sampling, rng);
    const Instance second = drawInstance(c, sampling, rng);
    absl::StatusOr<geometry::Vertices> va = poseVertices(first.shaped, first.pose);
    absl::StatusOr<geometry::Vertices> vb = poseVertices(second.shaped, second.pose);
    if (!va.ok()) return va.status();
    if (!vb.ok()) return vb.status();
    const uint64_t seed_a = rng(), seed_b = rng(), seed_cut = rng();
    const double fraction = std::uniform_real_distribution<double>(0.0, o.max_removed)(rng);
    const Retriangulation ra = randomRemesh({*va, c.rest.F}, seed_a);
    const Retriangulation rb = randomRemesh({*vb, c.rest.F}, seed_b);
    p.a = ra.mesh;
    p.a_points = ra.source;
    p.a_surface = *va;
    if (o.partial != PartialCut::kNone) {
      const Retriangulation cut = o.partial == PartialCut::kPatches ? removePatches(rb.mesh, fraction, seed_cut)
                                                                    : removeRandomFaces(rb.mesh, fraction, seed_cut);
      p.b = cut.mesh;
      p.b_points = composePartial(rb, cut);
      p.removed_fraction = 1.0 - double(cut.mesh.numFaces()) / double(rb.mesh.numFaces());
    } else {
      p.b = rb.mesh;
      p.b_points = rb.source;
    }
    d.pairs.push_back(std::move(p));
  }
  progress.check("pairs", 1.0);
  if (!path.empty() && !cache::writeChecksummedFile(path, std::string_view(kMagic, sizeof kMagic), serialize(d)).ok()) {
    return absl::InternalError(absl::StrCat("cannot write the dataset cache ", path));
  }
  return d;
}

Eigen::VectorXd geodesicErrors(const geometry::SurfaceMesh& surface, const std::vector<SurfacePoint>& truth,
                               const std::vector<SurfacePoint>& predicted) {
  if (truth.size() != predicted.size()) {
    throw std::invalid_argument(
        absl::StrCat("geodesicErrors: ", truth.size(), " true points but ", predicted.size(), " predicted"));
  }
  geometry::OperatorOptions o;
  o.vertex_operators = false;
  o.eigen.k = 0;
  const geometry::OperatorSet ops = geometry::computeOperators(surface, o);
  const geometry::HeatGeodesicSolver solver(ops.L, ops.M, ops.G, ops.face_areas, ops.meanEdgeLength());
  std::vector<int64_t> sources(static_cast<size_t>(surface.numVertices()));
  for (size_t i = 0; i < sources.size(); ++i) sources[i] = int64_t(i);
  Eigen::MatrixXd D = solver.distances(sources);  // D(v, s): from source s to v
  D = (0.5 * (D + D.transpose())).eval();         // the heat method is nearly, not exactly, symmetric
  const double scale = 1.0 / std::sqrt(ops.face_areas.sum());
  Eigen::VectorXd errors(Eigen::Index(truth.size()));
  for (size_t i = 0; i < truth.size(); ++i) {
    double d = 0;
    for (int a = 0; a < 3; ++a) {
      for (int b = 0; b < 3; ++b) {
        d += truth[i].barycentric(a) * predicted[i].barycentric(b) *
             D(surface.F(truth[i].face, a), surface.F(predicted[i].face, b));
      }
    }
    // Both points on one face: the straight segment is the geodesic.
    if (truth[i].face == predicted[i].face) {
      d = (evaluate(surface, truth[i]) - evaluate(surface, predicted[i])).norm();
    }
    errors(Eigen::Index(i)) = std::max(0.0, d) * scale;
  }
  return errors;
}

Eigen::VectorXd geodesicErrors(const CorrespondenceDataset& dataset, const CorrespondencePair& pair,
                               const std::vector<int64_t>& match) {
  if (match.size() != pair.b_points.size()) {
    throw std::invalid_argument(
        absl::StrCat("geodesicErrors: ", match.size(), " matches for ", pair.b_points.size(), " vertices of B"));
  }
  std::vector<SurfacePoint> predicted;
  predicted.reserve(match.size());
  for (int64_t m : match) {
    if (m < 0 || m >= int64_t(pair.a_points.size())) {
      throw std::invalid_argument(absl::StrCat("geodesicErrors: match ", m, " is not a vertex of A"));
    }
    predicted.push_back(pair.a_points[size_t(m)]);
  }
  return geodesicErrors(geometry::SurfaceMesh{pair.a_surface, dataset.template_faces}, pair.b_points, predicted);
}

}  // namespace meshattn::train
