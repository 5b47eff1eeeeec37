// meshattn-eval: the paper's tables measured on meshattn's held-out test data, for bundled models.
//
//   meshattn-eval robustness|signals|deform|hks|correspondence --model NAME [--model NAME ...]
//                 [--models models/] [--data data/] [--cache data/cache/] [--json]
//                 [--markdown FILE] [--dump DIR] [--threads N]
//
// Each model is evaluated on the test split of the data its card's training config names.
// Without --json the table is printed as Markdown; with it, one JSON object holding the table and
// its Markdown. --dump writes the meshes and per-vertex values the pictures of docs/results.md
// are rendered from (docs/render-results).
#include <torch/torch.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <numeric>
#include <set>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "tools/progress_bar.h"
#include "train/correspondence_dataset.h"
#include "train/deform_dataset.h"
#include "train/evaluation_metrics.h"
#include "train/iqm_loader.h"
#include "train/model_evaluation.h"
#include "train/results_table.h"
#include "train/training_config.h"
#include "train/training_example.h"
#include "worker/runtime/process_setup.h"
#include "worker/tasks/model_registry.h"
#include "worker/tasks/nearest_neighbors.h"

namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using namespace meshattn;

struct Options {
  std::string task, models = "models", data = "data", cache = "data/cache", markdown, dump;
  std::vector<std::string> names;
  bool json_output = false;
  int threads = 0;
};

int usage() {
  std::cerr << "usage: meshattn-eval robustness|signals|deform|hks|correspondence --model NAME [--model NAME ...]\n"
               "                     [--models DIR] [--data DIR] [--cache DIR] [--json] [--markdown FILE]\n"
               "                     [--dump DIR] [--threads N]\n";
  return 2;
}

struct Failure {
  std::string message;
};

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
void writeDump(const Options& o, std::string name, const json& j) {
  if (o.dump.empty()) return;
  std::replace(name.begin(), name.end(), ' ', '-');
  fs::create_directories(o.dump);
  std::ofstream(fs::path(o.dump) / (name + ".json")) << j.dump();
}

class Evaluator {
 public:
  explicit Evaluator(const Options& o) : o_(o) {
    absl::StatusOr<std::unique_ptr<tasks::ModelRegistry>> r = tasks::ModelRegistry::load(o.models);
    if (!r.ok()) throw Failure{std::string(r.status().message())};
    registry_ = std::move(*r);
  }

  std::shared_ptr<const tasks::ServedModel> model(const std::string& name) const {
    auto m = registry_->find(name);
    if (!m.ok()) throw Failure{std::string(m.status().message())};
    if ((*m)->card.training_json.empty()) throw Failure{"model " + name + " has no training record in its card"};
    return *m;
  }

  train::TrainingConfig config(const tasks::ServedModel& m) const {
    const json t = json::parse(m.card.training_json);
    absl::StatusOr<train::TrainingConfig> c = train::parseTrainingConfig(t["config"].dump());
    if (!c.ok()) throw Failure{m.card.name + ": " + std::string(c.status().message())};
    return *c;
  }

  // The test examples of a model's data (shared by models of the same data and operators).
  const train::TrainingSets& testSets(const train::TrainingConfig& c) {
    const std::string key = train::testSetsKey(c);
    auto it = sets_.find(key);
    if (it != sets_.end()) return it->second;
    geometry::Progress p;
    p.report = [this](std::string_view stage, double f) { bar_.update(stage, f); };
    absl::StatusOr<train::TrainingSets> s = train::buildTrainingSets(c, o_.data, o_.cache, p, true);
    if (!s.ok()) throw Failure{std::string(s.status().message())};
    return sets_.emplace(key, std::move(*s)).first->second;
  }

  struct ModelResult {
    std::shared_ptr<const tasks::ServedModel> model;
    std::vector<train::ExampleEvaluation> examples;
    std::map<std::string, double> means;
    const train::TrainingSets* sets = nullptr;
  };

  ModelResult evaluate(const std::string& name) {
    ModelResult r;
    r.model = model(name);
    const train::TrainingConfig c = config(*r.model);
    r.sets = &testSets(c);
    nn::MeshModel m = r.model->model;
    r.examples = train::evaluateModel(m, r.model->card.task, r.sets->test);
    r.means = train::meanMetrics(r.examples, true);
    return r;
  }

  tools::ProgressBar& bar() { return bar_; }

 private:
  const Options& o_;
  std::unique_ptr<tasks::ModelRegistry> registry_;
  std::map<std::string, train::TrainingSets> sets_;
  tools::ProgressBar bar_;
};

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

void dumpSignalExamples(const Options& o, const Evaluator::ModelResult& r) {
  std::set<std::string> seen;
  for (size_t i = 0; i < r.examples.size(); ++i) {
    const train::TrainingExample& e = r.sets->test[i];
    if (!seen.insert(e.variant).second && r.model->card.task != tasks::ModelTask::kHks) continue;
    if (r.model->card.task == tasks::ModelTask::kHks && i >= 3) break;
    const Eigen::MatrixXd T = train::toMatrix(e.target), P = train::toMatrix(r.examples[i].prediction);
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

train::ResultsTable robustness(Evaluator& ev, const Options& o) {
  train::ResultsTable t;
  t.title = "Robustness to re-triangulation: PSNR (dB) on held-out poses and shapes";
  const std::vector<std::string> variants = {"original", "coarsened", "subdivided", "variable_density"};
  t.columns = {"original", "coarsened", "subdivided", "variable density", "largest drop"};
  for (const std::string& name : o.names) {
    const auto r = ev.evaluate(name);
    train::ResultsTable::Row row{name + " (" + r.model->architecture() + ")", {}};
    double drop = -std::numeric_limits<double>::infinity();  // not clamped: negative when every variant scores higher
    for (const std::string& v : variants) {
      row.values.push_back(at(r.means, "psnr_db/" + v));
      if (v != "original") drop = std::max(drop, at(r.means, "psnr_db/original") - row.values.back());
    }
    row.values.push_back(drop);
    t.rows.push_back(row);
    dumpSignalExamples(o, r);
  }
  t.notes.push_back(
      "PSNR = 10 log10(range^2 / MSE) per test mesh over all 64 eigenfunctions (unit-area scale), averaged per "
      "re-triangulation kind; largest drop = original minus the worst variant (negative when every variant scores "
      "higher than the original).");
  return t;
}

train::ResultsTable perModel(Evaluator& ev, const Options& o) {
  train::ResultsTable t;
  const bool deform = o.task == "deform";
  t.title = deform            ? "Pose-conditioned deformation on held-out poses and shapes (unit-area units)"
            : o.task == "hks" ? "Heat kernel signatures on held-out meshes"
                              : "Canonical signals (64 eigenfunctions) on held-out poses and shapes";
  // Signals: PSNR per quarter of the eigenfunctions too, where the paper's "high frequency" shows.
  constexpr int kBands = 4;
  const bool banded = o.task == "signals";
  t.columns = deform ? std::vector<std::string>{"chamfer", "Hausdorff", "vertex MSE", "finger vertex MSE", "parameters"}
              : banded ? std::vector<std::string>{"MSE",         "PSNR (dB)",   "PSNR, 1st quarter", "2nd quarter",
                                                  "3rd quarter", "4th quarter", "parameters"}
                       : std::vector<std::string>{"MSE", "PSNR (dB)", "parameters"};
  std::vector<std::pair<std::string, const train::TrainingSets*>> identity;  // deform: the "no deformation" rows
  std::vector<train::ResultsTable::Row> recorded;                            // deform: recorded animations
  std::vector<std::vector<train::TrainingExample>> recorded_sets;
  for (const std::string& name : o.names) {
    const auto r = ev.evaluate(name);
    const train::TrainingConfig c = ev.config(*r.model);
    const std::string kind = absl::StrCat(fs::path(c.data.character).parent_path().filename().string(), ", ",
                                          c.data.arbitrary_source ? "arbitrary source" : "single source");
    if (deform && std::none_of(identity.begin(), identity.end(), [&](const auto& x) { return x.first == kind; })) {
      identity.push_back({kind, r.sets});
    }
    std::string label = name + " (" + r.model->architecture() + ")";
    if (deform) label += c.data.arbitrary_source ? ", arbitrary source" : ", single source";
    train::ResultsTable::Row row{label, {}};
    if (deform) {
      row.values = {at(r.means, "chamfer"), at(r.means, "hausdorff"), at(r.means, "vertex_mse"),
                    at(r.means, "finger_mse"), double(r.model->parameters)};
      if (absl::EndsWith(c.data.character, ".iqm") && !c.data.arbitrary_source) {
        // mrfixit's recorded animation as real test poses: every 10th frame from the rest pose.
        absl::StatusOr<train::IqmCharacter> iqm =
            train::loadIqmCharacter((fs::path(o.data) / c.data.character).string());
        if (!iqm.ok()) throw Failure{std::string(iqm.status().message())};
        const train::SkinnedCharacter& ch = iqm->character;
        std::vector<train::TrainingExample> frames;
        for (const train::IqmAnimation& a : iqm->animations) {
          for (int f = 0; f < int(a.local.size()); f += 10) {
            const train::Pose pose = train::framePose(ch, a, f);
            absl::StatusOr<geometry::Vertices> V = train::poseVertices(ch, pose);
            if (!V.ok()) throw Failure{std::string(V.status().message())};
            frames.push_back(train::deformExample(c, ch.rest, pose, *V, train::fingerVertices(ch)));
            frames.back().label = absl::StrCat("frame ", f);
          }
        }
        nn::MeshModel net = r.model->model;
        const auto m = train::meanMetrics(train::evaluateModel(net, tasks::ModelTask::kDeform, frames));
        recorded.push_back({absl::StrCat(name, " on the recorded animation (", frames.size(), " frames)"),
                            {at(m, "chamfer"), at(m, "hausdorff"), at(m, "vertex_mse"), at(m, "finger_mse"),
                             double(r.model->parameters)}});
        recorded_sets.push_back(std::move(frames));
      }
      for (size_t i = 0; i < std::min<size_t>(2, r.examples.size()); ++i) {
        const train::TrainingExample& e = r.sets->test[i];
        json j = {{"model", name},
                  {"label", e.label},
                  {"source", matrixJson(train::toMatrix(e.input.tensors->positions))},
                  {"F", matrixJson(e.input.mesh.F.cast<double>())},
                  {"target", matrixJson(train::toMatrix(e.target))},
                  {"prediction", matrixJson(train::toMatrix(r.examples[i].prediction))},
                  {"finger", matrixJson(train::toMatrix(e.finger.reshape({-1, 1})))},
                  {"metrics", r.examples[i].metrics}};
        writeDump(o, absl::StrCat(name, "-", e.label), j);
      }
    } else {
      row.values = {at(r.means, "mse"), at(r.means, "psnr_db")};
      if (banded) {
        // Per test mesh, then averaged by meanMetrics (an exact band, +inf, is left out). A model whose
        // signal count does not split into quarters has none: NaN, an empty cell.
        std::vector<train::ExampleEvaluation> quarters(r.examples.size());
        for (size_t i = 0; i < r.examples.size(); ++i) {
          if (r.examples[i].prediction.size(1) % kBands != 0) continue;
          const std::vector<double> db = train::bandPsnr(train::toMatrix(r.examples[i].prediction),
                                                         train::toMatrix(r.sets->test[i].target), kBands);
          for (size_t b = 0; b < db.size(); ++b) quarters[i].metrics["psnr_db/quarter_" + std::to_string(b)] = db[b];
        }
        const auto means = train::meanMetrics(quarters);
        for (int b = 0; b < kBands; ++b) row.values.push_back(at(means, "psnr_db/quarter_" + std::to_string(b)));
      }
      row.values.push_back(double(r.model->parameters));
      dumpSignalExamples(o, r);
    }
    t.rows.push_back(row);
  }
  auto unchangedRow = [&](const std::string& label, const std::vector<train::TrainingExample>& examples) {
    // The source itself as the prediction: what a model must beat.
    std::vector<train::ExampleEvaluation> unchanged;
    for (const train::TrainingExample& e : examples) {
      train::ExampleEvaluation u;
      u.metrics = train::exampleMetrics(tasks::ModelTask::kDeform, e, e.input.tensors->positions);
      unchanged.push_back(u);
    }
    const auto m = train::meanMetrics(unchanged);
    t.rows.push_back({label, {at(m, "chamfer"), at(m, "hausdorff"), at(m, "vertex_mse"), at(m, "finger_mse"), NAN}});
  };
  for (const auto& [kind, sets] : identity) unchangedRow("source unchanged (no model), " + kind, sets->test);
  for (size_t i = 0; i < recorded.size(); ++i) {
    t.rows.push_back(recorded[i]);
    unchangedRow("source unchanged (no model), the same frames", recorded_sets[i]);
  }
  if (deform) {
    t.notes.push_back(
        "Positions in the source's unit-area normalisation; chamfer and Hausdorff over vertices (not squared), vertex "
        "MSE = mean squared distance to the target vertex, finger = vertices whose dominant joint is a finger or "
        "thumb joint.");
  } else {
    t.notes.push_back("MSE over every vertex and channel, PSNR = 10 log10(range^2 / MSE) per test mesh, averaged.");
    if (banded) {
      t.notes.push_back(
          "Quarters: the eigenfunctions in order of frequency, a quarter of them each (the constant one first); "
          "each quarter's PSNR uses the range of all the mesh's signals, so quarters and models compare directly.");
    }
  }
  return t;
}

// One correspondence pair for the pictures: both meshes coloured by each vertex's true point on
// the rest template, B's predicted matches and its geodesic errors.
void dumpCorrespondence(const Options& o, const std::string& model, train::PartialCut cut,
                        const train::SkinnedCharacter& character, const train::CorrespondencePair& p,
                        const std::vector<int64_t>& match, const Eigen::VectorXd& errors, const std::string& kind,
                        const std::string& which) {
  Eigen::MatrixXd ca(p.a.numVertices(), 3), cb(p.b.numVertices(), 3);
  for (int64_t v = 0; v < p.a.numVertices(); ++v) ca.row(v) = train::evaluate(character.rest, p.a_points[size_t(v)]);
  for (int64_t v = 0; v < p.b.numVertices(); ++v) cb.row(v) = train::evaluate(character.rest, p.b_points[size_t(v)]);
  json j = {{"model", model},
            {"partial", cut != train::PartialCut::kNone},
            {"cut", train::toString(cut)},
            {"which", which},
            {"A", {{"V", matrixJson(p.a.V)}, {"F", matrixJson(p.a.F.cast<double>())}, {"rest", matrixJson(ca)}}},
            {"B", {{"V", matrixJson(p.b.V)}, {"F", matrixJson(p.b.F.cast<double>())}, {"rest", matrixJson(cb)}}},
            {"match", match},
            {"error", matrixJson(errors)}};
  writeDump(o, absl::StrCat(model, "-correspondence-", kind), j);
}

train::ResultsTable correspondence(Evaluator& ev, const Options& o) {
  train::ResultsTable t;
  t.title = "Dense correspondence by nearest neighbours on normalised predicted features";
  t.columns = {"mean geodesic error", "median", "removed faces (%)", "ms per pair"};
  for (const std::string& name : o.names) {
    const auto m = ev.model(name);
    const train::TrainingConfig c = ev.config(*m);
    absl::StatusOr<train::SkinnedCharacter> character =
        train::loadCharacter((fs::path(o.data) / c.data.character).string());
    if (!character.ok()) throw Failure{std::string(character.status().message())};
    double full_mean = NAN;
    // A is whole in every cut: the same mesh for a pair index, prepared once (checked, in case it is not).
    std::vector<train::PreparedMesh> prepared_a;
    auto prepareA = [&](size_t k, const geometry::SurfaceMesh& mesh) -> const train::PreparedMesh& {
      if (k >= prepared_a.size()) prepared_a.resize(k + 1);
      train::PreparedMesh& a = prepared_a[k];
      if (!a.tensors || a.mesh.V != mesh.V || a.mesh.F != mesh.F) {
        a = train::prepareMesh(mesh, c.model, c.training.operator_eigenpairs);
      }
      return a;
    };
    // Each cut with the name of its dumps: "partial" is the paper's protocol.
    for (const auto& [cut, kind] : {std::pair<train::PartialCut, std::string>{train::PartialCut::kNone, "full"},
                                    {train::PartialCut::kRandomFaces, "partial"},
                                    {train::PartialCut::kPatches, "patches"}}) {
      const bool partial = cut != train::PartialCut::kNone;
      train::CorrespondenceDatasetOptions d;
      d.sampling.train = 0;
      d.sampling.validation = 0;
      d.sampling.test = c.data.test;
      d.sampling.seed = c.data.seed + 1000;  // pairs of their own: not the training instances
      d.sampling.pose.max_angle_radians = c.data.max_angle_degrees * M_PI / 180.0;
      d.sampling.vary_shape = c.data.vary_shape;
      d.partial = cut;
      d.max_removed = 0.3;
      absl::StatusOr<train::CorrespondenceDataset> data = train::buildCorrespondenceDataset(*character, d, o.cache);
      if (!data.ok()) throw Failure{std::string(data.status().message())};
      std::vector<double> all;
      double seconds = 0, removed = 0;
      struct {
        size_t index = 0;
        double mean = -1;
        std::vector<int64_t> match;
        Eigen::VectorXd errors;
      } worst;
      nn::MeshModel model = m->model;
      torch::NoGradGuard no_grad;
      model->eval();
      for (size_t k = 0; k < data->pairs.size(); ++k) {
        const train::CorrespondencePair& p = data->pairs[k];
        ev.bar().update(kind + " pairs", double(k) / double(data->pairs.size()));
        const train::PreparedMesh& a = prepareA(k, p.a);
        const train::PreparedMesh b = train::prepareMesh(p.b, c.model, c.training.operator_eigenpairs);
        const auto start = std::chrono::steady_clock::now();
        const auto out = model->forward({{a.tensors.get(), a.features, {}}, {b.tensors.get(), b.features, {}}});
        const tasks::NearestNeighbors nn =
            tasks::nearestNeighbors(tasks::normalizeRows(out[1].values), tasks::normalizeRows(out[0].values));
        seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        const torch::Tensor index = nn.index.contiguous();
        const std::vector<int64_t> match(index.data_ptr<int64_t>(), index.data_ptr<int64_t>() + index.numel());
        const Eigen::VectorXd e = train::geodesicErrors(*data, p, match);
        all.insert(all.end(), e.data(), e.data() + e.size());
        removed += p.removed_fraction;
        if (!o.dump.empty()) {
          // The first pair (a typical case) and the pair with the largest mean error (the failure case).
          if (k == 0) dumpCorrespondence(o, name, cut, *character, p, match, e, kind, "first pair");
          if (e.mean() > worst.mean) worst = {k, e.mean(), match, e};
        }
      }
      if (!o.dump.empty() && !data->pairs.empty()) {
        dumpCorrespondence(o, name, cut, *character, data->pairs[worst.index], worst.match, worst.errors,
                           kind + "-worst", absl::StrCat("worst of ", data->pairs.size(), " pairs"));
      }
      std::sort(all.begin(), all.end());
      const double mean = std::accumulate(all.begin(), all.end(), 0.0) / double(all.size());
      if (!partial) full_mean = mean;
      t.rows.push_back(
          {absl::StrCat(name, !partial ? ", full" : absl::StrCat(", partial (", train::toString(cut), ")")),
           {mean, all[all.size() / 2], 100.0 * removed / double(data->pairs.size()),
            1000.0 * seconds / double(data->pairs.size())}});
      if (partial) {
        t.notes.push_back(absl::StrFormat("%s: partial (%s) / full mean error = %.2f.", name, train::toString(cut),
                                          mean / full_mean));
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

}  // namespace

int main(int argc, char** argv) {
  Options o;
  if (argc < 2) return usage();
  o.task = argv[1];
  for (int i = 2; i < argc; ++i) {
    const std::string k = argv[i];
    auto value = [&]() -> std::string { return i + 1 < argc ? argv[++i] : ""; };
    if (k == "--json") {
      o.json_output = true;
    } else if (k == "--model") {
      o.names.push_back(value());
    } else if (k == "--models") {
      o.models = value();
    } else if (k == "--data") {
      o.data = value();
    } else if (k == "--cache") {
      o.cache = value();
    } else if (k == "--markdown") {
      o.markdown = value();
    } else if (k == "--dump") {
      o.dump = value();
    } else if (k == "--threads") {
      if (!absl::SimpleAtoi(value(), &o.threads) || o.threads < 0) return usage();
    } else {
      return usage();
    }
  }
  static const std::vector<std::string> kTasks = {"robustness", "signals", "deform", "hks", "correspondence"};
  if (std::find(kTasks.begin(), kTasks.end(), o.task) == kTasks.end() || o.names.empty()) return usage();
  for (const std::string& n : o.names)
    if (n.empty()) return usage();
  at::set_num_threads(runtime::configureProcess({o.threads}));
  std::string command = "build/bin/meshattn-eval " + o.task;
  for (const std::string& n : o.names) command += " --model " + n;
  try {
    Evaluator ev(o);
    train::ResultsTable t = o.task == "robustness"       ? robustness(ev, o)
                            : o.task == "correspondence" ? correspondence(ev, o)
                                                         : perModel(ev, o);
    ev.bar().finish();
    t.command = command;
    const std::string md = t.toMarkdown();
    if (!o.markdown.empty()) std::ofstream(o.markdown) << md;
    if (o.json_output) {
      json j = json::parse(t.toJson());
      j["markdown"] = md;
      std::cout << j.dump(2) << "\n";
    } else {
      std::cout << md;
    }
  } catch (const Failure& f) {
    std::cerr << "meshattn-eval: " << f.message << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "meshattn-eval: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
