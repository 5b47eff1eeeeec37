#include "train/evaluation_protocols.h"

#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <numeric>
#include <random>
#include <set>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "train/correspondence_dataset.h"
#include "train/deform_dataset.h"
#include "train/evaluation_metrics.h"
#include "train/iqm_loader.h"
#include "train/training_record.h"
#include "worker/geometry/mesh_io.h"
#include "worker/tasks/nearest_neighbors.h"

namespace meshattn::train {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Row = ResultsTable::Row;

json matrixJson(const Eigen::MatrixXd& m) {
  json rows = json::array();
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    json r = json::array();
    for (Eigen::Index j = 0; j < m.cols(); ++j) r.push_back(m(i, j));
    rows.push_back(r);
  }
  return rows;
}

// DIR/<name>.json, spaces in the name ("test 56 original") made dashes.
void writeDump(const EvaluationOptions& o, std::string name, const json& j) {
  if (o.dump.empty()) return;
  std::replace(name.begin(), name.end(), ' ', '-');
  fs::create_directories(o.dump);
  std::ofstream(fs::path(o.dump) / (name + ".json")) << j.dump();
}

double at(const std::map<std::string, double>& m, const std::string& key) {
  auto it = m.find(key);
  return it == m.end() ? NAN : it->second;
}

// Channels the pictures show: a low, a middle and a high eigenfunction (or HKS time).
std::vector<Eigen::Index> shownChannels(Eigen::Index channels) {
  std::vector<Eigen::Index> out;
  for (Eigen::Index c : {Eigen::Index(1), channels / 4, channels / 2, channels - 1})
    if (c < channels && (out.empty() || out.back() != c)) out.push_back(c);
  return out;
}

void dumpSignalExamples(const EvaluationOptions& o, const ModelEvaluator::ModelResult& r) {
  std::set<std::string> seen;
  for (size_t i = 0; i < r.examples.size(); ++i) {
    const TrainingExample& e = r.sets->test[i];
    if (!seen.insert(e.variant).second && r.model->card.task != tasks::ModelTask::kHks) continue;
    if (r.model->card.task == tasks::ModelTask::kHks && i >= 3) break;
    const Eigen::MatrixXd T = toMatrix(e.target), P = toMatrix(r.examples[i].prediction);
    json j = {{"model", r.model->card.name},
              {"label", e.label},
              {"variant", e.variant},
              {"V", matrixJson(e.input.mesh.V)},
              {"F", matrixJson(e.input.mesh.F.cast<double>())},
              {"metrics", r.examples[i].metrics}};
    json channels = json::array();
    for (Eigen::Index c : shownChannels(T.cols())) {
      channels.push_back({{"channel", c}, {"truth", matrixJson(T.col(c))}, {"prediction", matrixJson(P.col(c))}});
    }
    j["channels"] = channels;
    writeDump(o, absl::StrCat(r.model->card.name, "-", e.label), j);
  }
}

// The paired protocol: the model's test instances (its card's data) re-drawn in every
// re-triangulation kind, so every kind is compared with the original on the same poses and shapes.
TrainingConfig pairedRobustnessConfig(const TrainingConfig& c) {
  TrainingConfig paired = c;
  paired.data.test_remeshing = {Remeshing::kOriginal, Remeshing::kCoarsened, Remeshing::kSubdivided,
                                Remeshing::kVariableDensity, Remeshing::kIsotropicRemesh};
  paired.data.test_every_remeshing = true;
  return paired;
}

absl::StatusOr<ResultsTable> robustness(ModelEvaluator& ev, const std::vector<std::string>& names) {
  ResultsTable t;
  t.title = "Robustness to re-triangulation: paired PSNR drops (dB) on held-out poses and shapes";
  t.columns = {"instances",
               "original",
               "re-triangulated",
               "paired drop",
               "95% half-width",
               "original (area)",
               "re-triangulated (area)",
               "paired drop (area)",
               "95% half-width (area)"};
  for (const std::string& name : names) {
    absl::StatusOr<ModelEvaluator::ModelResult> r = ev.evaluate(name);
    if (!r.ok()) return r.status();
    absl::StatusOr<const TrainingSets*> sets = ev.testSets(pairedRobustnessConfig(r->config));
    if (!sets.ok()) return sets.status();
    nn::MeshModel net = r->model->model;
    const std::vector<ExampleEvaluation> scored = evaluateModel(net, r->model->card.task, (*sets)->test);
    std::map<int, std::map<std::string, const ExampleEvaluation*>> by_instance;
    for (const ExampleEvaluation& e : scored) by_instance[e.instance][e.variant] = &e;
    for (const char* kind : {"coarsened", "subdivided", "variable_density", "isotropic_remesh"}) {
      Row row{absl::StrCat(name, " (", r->model->architecture(), "), ", kind), {}};
      for (const char* metric : {"psnr_db", "area_psnr_db"}) {
        std::vector<double> drops;
        double original = 0, remeshed = 0;
        for (const auto& [instance, kinds] : by_instance) {
          if (!kinds.count("original") || !kinds.count(kind)) continue;
          const double a = kinds.at("original")->metrics.at(metric), b = kinds.at(kind)->metrics.at(metric);
          original += a;
          remeshed += b;
          drops.push_back(a - b);
        }
        const MeanInterval d = meanInterval95(drops);
        if (row.values.empty()) row.values.push_back(double(d.count));
        const double n = double(std::max<int64_t>(1, d.count));
        for (double v : {original / n, remeshed / n, d.mean, d.half_width}) row.values.push_back(v);
      }
      t.rows.push_back(row);
    }
    dumpSignalExamples(ev.options(), *r);
  }
  t.notes.push_back(
      "Every test instance (a held-out pose and shape of the model's own data) scored in its original triangulation "
      "and in every re-triangulation; PSNR = 10 log10(range^2 / MSE) per mesh over all 64 eigenfunctions, averaged "
      "over the instances; paired drop = the mean of original minus re-triangulated PSNR per instance, with the "
      "half-width of its 95% interval (Student's t). isotropic_remesh: an independent re-meshing (vertices off the "
      "template's), ground truth at the closest point of the posed surface. (area): the MSE weighted by each "
      "vertex's lumped mass.");
  return t;
}

std::vector<double> deformValues(const std::map<std::string, double>& m, double parameters) {
  return {at(m, "chamfer"), at(m, "hausdorff"), at(m, "vertex_mse"), at(m, "finger_mse"), parameters};
}

// The source itself as the prediction: what a deformation model must beat.
Row unchangedRow(const std::string& label, const std::vector<TrainingExample>& examples) {
  std::vector<ExampleEvaluation> unchanged;
  for (const TrainingExample& e : examples) {
    ExampleEvaluation u;
    u.metrics = exampleMetrics(tasks::ModelTask::kDeform, e, e.input.tensors->positions);
    unchanged.push_back(u);
  }
  return {label, deformValues(meanMetrics(unchanged), NAN)};
}

// mrfixit's recorded animation as real test poses: every 10th frame from the rest pose.
absl::StatusOr<std::vector<TrainingExample>> recordedFrames(const EvaluationOptions& o, const TrainingConfig& c) {
  absl::StatusOr<IqmCharacter> iqm = loadIqmCharacter((fs::path(o.data) / c.data.character).string());
  if (!iqm.ok()) return iqm.status();
  const SkinnedCharacter& ch = iqm->character;
  absl::StatusOr<nn::MeshModel> encoder = loadSignalsEncoder(c);
  if (!encoder.ok()) return encoder.status();
  std::vector<TrainingExample> frames;
  for (const IqmAnimation& a : iqm->animations) {
    for (int f = 0; f < int(a.local.size()); f += 10) {
      const Pose pose = framePose(ch, a, f);
      absl::StatusOr<geometry::Vertices> V = poseVertices(ch, pose);
      if (!V.ok()) return V.status();
      frames.push_back(deformExample(c, ch.rest, pose, *V, fingerVertices(ch), &*encoder));
      frames.back().label = absl::StrCat("frame ", f);
    }
  }
  return frames;
}

void dumpDeformExamples(const EvaluationOptions& o, const std::string& name, const ModelEvaluator::ModelResult& r) {
  for (size_t i = 0; i < std::min<size_t>(2, r.examples.size()); ++i) {
    const TrainingExample& e = r.sets->test[i];
    json j = {{"model", name},
              {"label", e.label},
              {"source", matrixJson(toMatrix(e.input.tensors->positions))},
              {"F", matrixJson(e.input.mesh.F.cast<double>())},
              {"target", matrixJson(toMatrix(e.target))},
              {"prediction", matrixJson(toMatrix(r.examples[i].prediction))},
              {"finger", matrixJson(toMatrix(e.finger.reshape({-1, 1})))},
              {"metrics", r.examples[i].metrics}};
    writeDump(o, absl::StrCat(name, "-", e.label), j);
  }
}

absl::StatusOr<ResultsTable> deform(ModelEvaluator& ev, const std::vector<std::string>& names) {
  ResultsTable t;
  t.title = "Pose-conditioned deformation on held-out poses and shapes (unit-area units)";
  t.columns = {"chamfer", "Hausdorff", "vertex MSE", "finger vertex MSE", "parameters"};
  std::vector<std::pair<std::string, const TrainingSets*>> identity;   // the "source unchanged" rows
  std::vector<std::pair<Row, std::vector<TrainingExample>>> recorded;  // recorded animations
  std::vector<std::pair<std::string, const TrainingSets*>> band_identity;
  std::vector<Row> band_rows;  // target poses in the unseen band
  for (const std::string& name : names) {
    absl::StatusOr<ModelEvaluator::ModelResult> r = ev.evaluate(name);
    if (!r.ok()) return r.status();
    const TrainingConfig& c = r->config;
    const std::string kind = absl::StrCat(fs::path(c.data.character).parent_path().filename().string(), ", ",
                                          c.data.arbitrary_source ? "arbitrary source" : "single source");
    if (std::none_of(identity.begin(), identity.end(), [&](const auto& x) { return x.first == kind; })) {
      identity.push_back({kind, r->sets});
    }
    const double parameters = double(r->model->parameters);
    t.rows.push_back({absl::StrCat(name, " (", r->model->architecture(), "), ",
                                   c.data.arbitrary_source ? "arbitrary source" : "single source"),
                      deformValues(r->means, parameters)});
    if (absl::EndsWith(c.data.character, ".iqm") && !c.data.arbitrary_source) {
      absl::StatusOr<std::vector<TrainingExample>> frames = recordedFrames(ev.options(), c);
      if (!frames.ok()) return frames.status();
      nn::MeshModel net = r->model->model;
      const auto m = meanMetrics(evaluateModel(net, tasks::ModelTask::kDeform, *frames));
      recorded.push_back({{absl::StrCat(name, " on the recorded animation (", frames->size(), " frames)"),
                           deformValues(m, parameters)},
                          *std::move(frames)});
    }
    // Target poses from the band of joint angles above the training range, [max, 1.5 max].
    TrainingConfig band = c;
    band.data.min_angle_degrees = c.data.max_angle_degrees;
    band.data.max_angle_degrees = 1.5 * c.data.max_angle_degrees;
    absl::StatusOr<const TrainingSets*> band_sets = ev.testSets(band);
    if (!band_sets.ok()) return band_sets.status();
    nn::MeshModel net = r->model->model;
    const std::string band_name = absl::StrFormat("%s, joint angles %g to %g degrees (never trained on)", kind,
                                                  band.data.min_angle_degrees, band.data.max_angle_degrees);
    band_rows.push_back(
        {absl::StrCat(name, ", ", band_name),
         deformValues(meanMetrics(evaluateModel(net, tasks::ModelTask::kDeform, (*band_sets)->test)), parameters)});
    if (std::none_of(band_identity.begin(), band_identity.end(), [&](const auto& x) { return x.first == band_name; })) {
      band_identity.push_back({band_name, *band_sets});
    }
    dumpDeformExamples(ev.options(), name, *r);
  }
  for (const auto& [kind, sets] : identity)
    t.rows.push_back(unchangedRow("source unchanged (no model), " + kind, sets->test));
  for (const Row& row : band_rows) t.rows.push_back(row);
  for (const auto& [kind, sets] : band_identity)
    t.rows.push_back(unchangedRow("source unchanged (no model), " + kind, sets->test));
  for (const auto& [row, frames] : recorded) {
    t.rows.push_back(row);
    t.rows.push_back(unchangedRow("source unchanged (no model), the same frames", frames));
  }
  t.notes.push_back(
      "Positions in the source's unit-area normalisation; chamfer and Hausdorff over vertices (not squared), vertex "
      "MSE = mean squared distance to the target vertex, finger = vertices whose dominant joint is a finger or "
      "thumb joint.");
  return t;
}

// PSNR per quarter of the eigenfunctions, per test mesh, then averaged by meanMetrics (an exact
// band, +inf, is left out). A model whose signal count does not split into quarters has none: NaN.
std::vector<double> quarterPsnr(const ModelEvaluator::ModelResult& r) {
  constexpr int kBands = 4;
  std::vector<ExampleEvaluation> quarters(r.examples.size());
  for (size_t i = 0; i < r.examples.size(); ++i) {
    if (r.examples[i].prediction.size(1) % kBands != 0) continue;
    const std::vector<double> db =
        bandPsnr(toMatrix(r.examples[i].prediction), toMatrix(r.sets->test[i].target), kBands);
    for (size_t b = 0; b < db.size(); ++b) quarters[i].metrics["psnr_db/quarter_" + std::to_string(b)] = db[b];
  }
  const auto means = meanMetrics(quarters);
  std::vector<double> out;
  for (int b = 0; b < kBands; ++b) out.push_back(at(means, "psnr_db/quarter_" + std::to_string(b)));
  return out;
}

absl::StatusOr<ResultsTable> signalsOrHks(ModelEvaluator& ev, bool signals, const std::vector<std::string>& names) {
  ResultsTable t;
  t.title = signals ? "Canonical signals (64 eigenfunctions) on held-out poses and shapes"
                    : "Heat kernel signatures on held-out meshes";
  // Signals: PSNR per quarter of the eigenfunctions too, where the paper's "high frequency" shows.
  t.columns =
      signals
          ? std::vector<std::string>{"MSE",         "PSNR (dB)",   "area MSE",    "area PSNR (dB)", "PSNR, 1st quarter",
                                     "2nd quarter", "3rd quarter", "4th quarter", "parameters"}
          : std::vector<std::string>{"MSE", "PSNR (dB)", "area MSE", "area PSNR (dB)", "parameters"};
  for (const std::string& name : names) {
    absl::StatusOr<ModelEvaluator::ModelResult> r = ev.evaluate(name);
    if (!r.ok()) return r.status();
    Row row{name + " (" + r->model->architecture() + ")",
            {at(r->means, "mse"), at(r->means, "psnr_db"), at(r->means, "area_mse"), at(r->means, "area_psnr_db")}};
    if (signals) {
      for (double db : quarterPsnr(*r)) row.values.push_back(db);
    }
    row.values.push_back(double(r->model->parameters));
    dumpSignalExamples(ev.options(), *r);
    t.rows.push_back(row);
  }
  t.notes.push_back(
      "MSE over every vertex and channel, PSNR = 10 log10(range^2 / MSE) per test mesh, averaged; area: the MSE with "
      "each vertex weighted by its lumped mass.");
  if (signals) {
    t.notes.push_back(
        "Quarters: the eigenfunctions in order of frequency, a quarter of them each (the constant one first); "
        "each quarter's PSNR uses the range of all the mesh's signals, so quarters and models compare directly.");
  }
  return t;
}

// One correspondence pair for the pictures: both meshes coloured by each vertex's true point on
// the rest template, B's predicted matches and its geodesic errors.
void dumpCorrespondence(const EvaluationOptions& o, const std::string& model, PartialCut cut,
                        const SkinnedCharacter& character, const CorrespondencePair& p,
                        const std::vector<int64_t>& match, const Eigen::VectorXd& errors, const std::string& kind,
                        const std::string& which) {
  Eigen::MatrixXd ca(p.a.numVertices(), 3), cb(p.b.numVertices(), 3);
  for (int64_t v = 0; v < p.a.numVertices(); ++v) ca.row(v) = evaluate(character.rest, p.a_points[size_t(v)]);
  for (int64_t v = 0; v < p.b.numVertices(); ++v) cb.row(v) = evaluate(character.rest, p.b_points[size_t(v)]);
  json j = {{"model", model},
            {"partial", cut != PartialCut::kNone},
            {"cut", toString(cut)},
            {"which", which},
            {"A", {{"V", matrixJson(p.a.V)}, {"F", matrixJson(p.a.F.cast<double>())}, {"rest", matrixJson(ca)}}},
            {"B", {{"V", matrixJson(p.b.V)}, {"F", matrixJson(p.b.F.cast<double>())}, {"rest", matrixJson(cb)}}},
            {"match", match},
            {"error", matrixJson(errors)}};
  writeDump(o, absl::StrCat(model, "-correspondence-", kind), j);
}

// The pairs of one cut: held-out instances of their own (not the training instances).
absl::StatusOr<CorrespondenceDataset> correspondencePairs(const ModelEvaluator& ev, const TrainingConfig& c,
                                                          const SkinnedCharacter& character, PartialCut cut) {
  CorrespondenceDatasetOptions d;
  d.sampling.train = 0;
  d.sampling.validation = 0;
  d.sampling.test = c.data.test;
  d.sampling.seed = c.data.seed + 1000;
  d.sampling.pose.max_angle_radians = c.data.max_angle_degrees * M_PI / 180.0;
  d.sampling.vary_shape = c.data.vary_shape;
  d.partial = cut;
  d.max_removed = 0.3;
  return buildCorrespondenceDataset(character, d, ev.options().cache);
}

struct CutResult {
  std::vector<double> errors;  // every query vertex's error, sorted
  double seconds = 0, removed = 0;
};

// Matches every pair of a cut; A (whole in every cut) is prepared once per pair index.
CutResult matchPairs(const ModelEvaluator& ev, const std::string& name, nn::MeshModel& model, const TrainingConfig& c,
                     const SkinnedCharacter& character, const CorrespondenceDataset& data, PartialCut cut,
                     const std::string& kind, std::vector<PreparedMesh>& prepared_a) {
  CutResult out;
  struct {
    size_t index = 0;
    double mean = -1;
    std::vector<int64_t> match;
    Eigen::VectorXd errors;
  } worst;
  const EvaluationOptions& o = ev.options();
  for (size_t k = 0; k < data.pairs.size(); ++k) {
    const CorrespondencePair& p = data.pairs[k];
    if (o.progress) o.progress(kind + " pairs", double(k) / double(data.pairs.size()));
    if (k >= prepared_a.size()) prepared_a.resize(k + 1);
    PreparedMesh& a = prepared_a[k];
    if (!a.tensors || a.mesh.V != p.a.V || a.mesh.F != p.a.F) {
      a = prepareMesh(p.a, c.model, c.training.operator_eigenpairs);
    }
    const PreparedMesh b = prepareMesh(p.b, c.model, c.training.operator_eigenpairs);
    const auto start = std::chrono::steady_clock::now();
    const auto forward = model->forward({{a.tensors.get(), a.features, {}}, {b.tensors.get(), b.features, {}}});
    const tasks::NearestNeighbors nn =
        tasks::nearestNeighbors(tasks::normalizeRows(forward[1].values), tasks::normalizeRows(forward[0].values));
    out.seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    const torch::Tensor index = nn.index.contiguous();
    const std::vector<int64_t> match(index.data_ptr<int64_t>(), index.data_ptr<int64_t>() + index.numel());
    const Eigen::VectorXd e = geodesicErrors(data, p, match);
    out.errors.insert(out.errors.end(), e.data(), e.data() + e.size());
    out.removed += p.removed_fraction;
    if (!o.dump.empty()) {
      // The first pair (a typical case) and the pair with the largest mean error (the failure case).
      if (k == 0) dumpCorrespondence(o, name, cut, character, p, match, e, kind, "first pair");
      if (e.mean() > worst.mean) worst = {k, e.mean(), match, e};
    }
  }
  if (!o.dump.empty() && !data.pairs.empty()) {
    dumpCorrespondence(o, name, cut, character, data.pairs[worst.index], worst.match, worst.errors, kind + "-worst",
                       absl::StrCat("worst of ", data.pairs.size(), " pairs"));
  }
  std::sort(out.errors.begin(), out.errors.end());
  return out;
}

absl::StatusOr<ResultsTable> correspondence(ModelEvaluator& ev, const std::vector<std::string>& names) {
  ResultsTable t;
  t.title = "Dense correspondence by nearest neighbours on normalised predicted features";
  t.columns = {"mean geodesic error", "median", "removed faces (%)", "ms per pair"};
  for (const std::string& name : names) {
    absl::StatusOr<std::shared_ptr<const tasks::ServedModel>> m = ev.model(name);
    if (!m.ok()) return m.status();
    absl::StatusOr<TrainingConfig> c = ev.config(**m);
    if (!c.ok()) return c.status();
    absl::StatusOr<SkinnedCharacter> character =
        loadCharacter((fs::path(ev.options().data) / c->data.character).string());
    if (!character.ok()) return character.status();
    nn::MeshModel model = (*m)->model;
    torch::NoGradGuard no_grad;
    model->eval();
    std::vector<PreparedMesh> prepared_a;
    double full_mean = NAN;
    // Each cut with the name of its dumps: "partial" is the paper's protocol.
    for (const auto& [cut, kind] : {std::pair<PartialCut, std::string>{PartialCut::kNone, "full"},
                                    {PartialCut::kRandomFaces, "partial"},
                                    {PartialCut::kPatches, "patches"}}) {
      absl::StatusOr<CorrespondenceDataset> data = correspondencePairs(ev, *c, *character, cut);
      if (!data.ok()) return data.status();
      const CutResult r = matchPairs(ev, name, model, *c, *character, *data, cut, kind, prepared_a);
      const bool partial = cut != PartialCut::kNone;
      const double mean = std::accumulate(r.errors.begin(), r.errors.end(), 0.0) / double(r.errors.size());
      if (!partial) full_mean = mean;
      const double pairs = double(data->pairs.size());
      t.rows.push_back({absl::StrCat(name, !partial ? ", full" : absl::StrCat(", partial (", toString(cut), ")")),
                        {mean, r.errors[r.errors.size() / 2], 100.0 * r.removed / pairs, 1000.0 * r.seconds / pairs}});
      if (partial) {
        t.notes.push_back(
            absl::StrFormat("%s: partial (%s) / full mean error = %.2f.", name, toString(cut), mean / full_mean));
      }
    }
  }
  t.notes.push_back(
      "Pairs of held-out posed, shape-varied, randomly re-triangulated instances. The query B is whole in the first "
      "row and partial in the others, 0 to 30% of its faces removed and its largest component kept: \"random faces\" "
      "removes a uniform random sample of the faces (the paper's protocol: many small holes), \"patches\" removes "
      "geodesic balls (whole regions missing, a harder case). Error: geodesic distance on A's full surface from the "
      "true point, divided by sqrt(area). Time: both forward passes and the search.");
  return t;
}

// The test meshes turned by `degrees` about an axis drawn per example (seeded by its index), the
// positions input rotated about the unit-area centre it is expressed in; the targets unchanged.
std::vector<TrainingExample> rotated(const std::vector<TrainingExample>& test, double degrees) {
  std::vector<TrainingExample> out = test;
  for (size_t i = 0; i < out.size(); ++i) {
    std::mt19937_64 rng(0x5EED + i);
    std::normal_distribution<double> gauss;
    const Eigen::Vector3d axis = Eigen::Vector3d(gauss(rng), gauss(rng), gauss(rng)).normalized();
    const Eigen::Matrix3d R = axisAngleMatrix(axis * degrees * M_PI / 180.0);
    out[i].input.features = torch::matmul(out[i].input.features, nn::toTensor(R).t().to(torch::kFloat32));
  }
  return out;
}

// A signals model's predictions on meshes that are not characters (CGAL's elephant, homer and
// cow), for pictures only: there is no ground truth for a hand's or a humanoid's canonical signals
// on them.
absl::Status dumpShapes(const EvaluationOptions& o, const ModelEvaluator::ModelResult& r) {
  for (const char* name : {"elephant", "homer", "cow"}) {
    absl::StatusOr<geometry::LoadedMesh> loaded =
        geometry::readMesh((fs::path(o.data) / "test/cgal" / name).string() + ".off");
    if (!loaded.ok()) return loaded.status();
    const PreparedMesh p = prepareMesh(loaded->mesh, r.config.model, r.config.training.operator_eigenpairs);
    nn::MeshModel net = r.model->model;
    torch::NoGradGuard no_grad;
    net->eval();
    const Eigen::MatrixXd P = toMatrix(net->forward({{p.tensors.get(), p.features, {}}})[0].values);
    json channels = json::array();
    for (Eigen::Index c : shownChannels(P.cols()))
      channels.push_back({{"channel", c}, {"prediction", matrixJson(P.col(c))}});
    writeDump(o, absl::StrCat(r.model->card.name, "-shape-", name),
              {{"model", r.model->card.name},
               {"label", absl::StrCat("shape ", name, " (no ground truth)")},
               {"V", matrixJson(p.mesh.V)},
               {"F", matrixJson(p.mesh.F.cast<double>())},
               {"metrics", json::object()},
               {"channels", channels}});
  }
  return absl::OkStatus();
}

absl::StatusOr<ResultsTable> rotations(ModelEvaluator& ev, const std::vector<std::string>& names) {
  ResultsTable t;
  t.title = "Canonical signals and HKS on test meshes rotated in 3D";
  const std::vector<double> angles = {0, 30, 90, 180};
  t.columns = {"rotation (degrees)", "PSNR (dB)", "area PSNR (dB)", "drop from 0 degrees (dB)"};
  for (const std::string& name : names) {
    absl::StatusOr<ModelEvaluator::ModelResult> r = ev.evaluate(name);
    if (!r.ok()) return r.status();
    if (r->config.model.input != nn::InputFeatures::kXyz || r->config.task == tasks::ModelTask::kDeform) {
      return absl::InvalidArgumentError(absl::StrCat(name, ": rotations need a signals or hks model on xyz input"));
    }
    nn::MeshModel net = r->model->model;
    double upright = NAN;
    for (double degrees : angles) {
      const auto m = meanMetrics(evaluateModel(net, r->model->card.task, rotated(r->sets->test, degrees)));
      if (degrees == 0) upright = at(m, "psnr_db");
      t.rows.push_back({absl::StrCat(name, " (", r->model->architecture(), "), trained with rotations up to ",
                                     r->config.training.rotation_degrees, " degrees"),
                        {degrees, at(m, "psnr_db"), at(m, "area_psnr_db"), upright - at(m, "psnr_db")}});
    }
    if (!ev.options().dump.empty() && r->model->card.task == tasks::ModelTask::kSignals) {
      if (absl::Status s = dumpShapes(ev.options(), *r); !s.ok()) return s;
    }
  }
  t.notes.push_back(
      "Each test mesh turned about its own random axis (the same axes for every model and angle); the targets are "
      "intrinsic and do not change. A model on xyz input is invariant only to the rotations it was trained with.");
  return t;
}

}  // namespace

absl::StatusOr<EvaluationTable> parseEvaluationTable(std::string_view name) {
  if (name == "robustness") return EvaluationTable::kRobustness;
  if (name == "signals") return EvaluationTable::kSignals;
  if (name == "deform") return EvaluationTable::kDeform;
  if (name == "hks") return EvaluationTable::kHks;
  if (name == "correspondence") return EvaluationTable::kCorrespondence;
  if (name == "rotations") return EvaluationTable::kRotations;
  return absl::InvalidArgumentError(absl::StrCat("\"", std::string(name.substr(0, 40)),
                                                 "\" is not a table (robustness, signals, deform, hks, correspondence, "
                                                 "rotations)"));
}

absl::StatusOr<std::unique_ptr<ModelEvaluator>> ModelEvaluator::open(EvaluationOptions options) {
  std::unique_ptr<ModelEvaluator> ev(new ModelEvaluator(std::move(options)));
  absl::StatusOr<std::unique_ptr<tasks::ModelRegistry>> r = tasks::ModelRegistry::load(ev->options_.models);
  if (!r.ok()) return r.status();
  ev->registry_ = *std::move(r);
  return ev;
}

absl::StatusOr<std::shared_ptr<const tasks::ServedModel>> ModelEvaluator::model(const std::string& name) const {
  absl::StatusOr<std::shared_ptr<const tasks::ServedModel>> m = registry_->find(name);
  if (!m.ok()) return m.status();
  if ((*m)->card.training_json.empty()) {
    return absl::FailedPreconditionError("model " + name + " has no training record in its card");
  }
  return m;
}

absl::StatusOr<TrainingConfig> ModelEvaluator::config(const tasks::ServedModel& m) const {
  absl::StatusOr<TrainingRecord> record = trainingRecordOf(m.card);
  if (!record.ok()) return record.status();
  absl::StatusOr<TrainingConfig> c = parseTrainingConfig(record->config.dump());
  if (!c.ok()) return absl::InvalidArgumentError(m.card.name + ": " + std::string(c.status().message()));
  return c;
}

absl::StatusOr<const TrainingSets*> ModelEvaluator::testSets(const TrainingConfig& c) {
  const std::string key = testSetsKey(c);
  auto it = sets_.find(key);
  if (it != sets_.end()) return &it->second;
  geometry::Progress p;
  if (options_.progress) p.report = options_.progress;
  absl::StatusOr<TrainingSets> s = buildTrainingSets(c, options_.data, options_.cache, p, true);
  if (!s.ok()) return s.status();
  return &sets_.emplace(key, *std::move(s)).first->second;
}

absl::StatusOr<ModelEvaluator::ModelResult> ModelEvaluator::evaluate(const std::string& name) {
  ModelResult r;
  absl::StatusOr<std::shared_ptr<const tasks::ServedModel>> m = model(name);
  if (!m.ok()) return m.status();
  r.model = *m;
  absl::StatusOr<TrainingConfig> c = config(*r.model);
  if (!c.ok()) return c.status();
  r.config = *std::move(c);
  absl::StatusOr<const TrainingSets*> sets = testSets(r.config);
  if (!sets.ok()) return sets.status();
  r.sets = *sets;
  nn::MeshModel net = r.model->model;
  r.examples = evaluateModel(net, r.model->card.task, r.sets->test);
  r.means = meanMetrics(r.examples, true);
  return r;
}

absl::StatusOr<ResultsTable> evaluationTable(ModelEvaluator& ev, EvaluationTable table,
                                             const std::vector<std::string>& models) {
  if (models.empty()) return absl::InvalidArgumentError("no model to evaluate");
  switch (table) {
    case EvaluationTable::kRobustness:
      return robustness(ev, models);
    case EvaluationTable::kSignals:
      return signalsOrHks(ev, true, models);
    case EvaluationTable::kHks:
      return signalsOrHks(ev, false, models);
    case EvaluationTable::kDeform:
      return deform(ev, models);
    case EvaluationTable::kCorrespondence:
      return correspondence(ev, models);
    case EvaluationTable::kRotations:
      return rotations(ev, models);
  }
  return absl::InvalidArgumentError("unknown table");
}

}  // namespace meshattn::train
