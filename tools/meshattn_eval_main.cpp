// meshattn-eval: the paper's tables measured on meshattn's held-out test data, for bundled models
// (train/evaluation_protocols.h: what each table measures).
//
//   meshattn-eval robustness|signals|deform|hks|correspondence|rotations --model NAME [--model NAME ...]
//                 [--models models/] [--data data/] [--cache data/cache/] [--json]
//                 [--markdown FILE] [--dump DIR] [--threads N]
//
// Without --json the table is printed as Markdown; with it, one JSON object holding the table and
// its Markdown. --dump writes the meshes and per-vertex values the pictures of docs/results.md
// are rendered from (docs/render-results).
#include <ATen/Parallel.h>

#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <optional>

#include "tools/command_line.h"
#include "tools/progress_bar.h"
#include "train/evaluation_protocols.h"
#include "worker/runtime/process_setup.h"

namespace {

using namespace meshattn;

struct Flags {
  train::EvaluationOptions evaluation;
  std::vector<std::string> models;
  std::string markdown;
  bool json = false;
  int threads = 0;
};

tools::CommandLine commandLine(Flags& f) {
  tools::CommandLine cl("meshattn-eval",
                        "robustness|signals|deform|hks|correspondence|rotations --model NAME... [options]",
                        "Measures one table of docs/results.md with trained models on their held-out test data.");
  cl.repeated("model", &f.models, "a model to evaluate (repeatable)");
  cl.option("models", &f.evaluation.models, "model cards folder");
  cl.option("data", &f.evaluation.data, "data folder");
  cl.option("cache", &f.evaluation.cache, "dataset cache folder");
  cl.flag("json", &f.json, "print one JSON object: the table and its Markdown");
  cl.option("markdown", &f.markdown, "also write the Markdown table to this file");
  cl.option("dump", &f.evaluation.dump, "write the pictures' data into this folder");
  cl.option("threads", &f.threads, "threads (0: every core)");
  return cl;
}

std::string command(const std::string& table, const std::vector<std::string>& models) {
  std::string c = "build/bin/meshattn-eval " + table;
  for (const std::string& n : models) c += " --model " + n;
  return c;
}

}  // namespace

int main(int argc, char** argv) {
  Flags f;
  tools::CommandLine cl = commandLine(f);
  if (std::optional<int> exit = cl.parseOrExit(argc, argv)) return *exit;
  const absl::StatusOr<train::EvaluationTable> table = cl.positional().size() == 1
                                                           ? train::parseEvaluationTable(cl.positional()[0])
                                                           : absl::InvalidArgumentError("name one table");
  if (!table.ok() || f.models.empty() || std::find(f.models.begin(), f.models.end(), "") != f.models.end()) {
    std::cerr << "meshattn-eval: " << (table.ok() ? "--model names no model" : table.status().message()) << "\n"
              << cl.usage();
    return 2;
  }
  at::set_num_threads(runtime::configureProcess({f.threads}));
  tools::ProgressBar bar;
  f.evaluation.progress = [&bar](std::string_view stage, double done) { bar.update(stage, done); };
  absl::StatusOr<std::unique_ptr<train::ModelEvaluator>> ev = train::ModelEvaluator::open(f.evaluation);
  absl::StatusOr<train::ResultsTable> t = ev.ok() ? train::evaluationTable(**ev, *table, f.models) : ev.status();
  bar.finish();
  if (!t.ok()) {
    std::cerr << "meshattn-eval: " << t.status().message() << "\n";
    return 1;
  }
  t->command = command(cl.positional()[0], f.models);
  const std::string md = t->toMarkdown();
  if (!f.markdown.empty()) std::ofstream(f.markdown) << md;
  if (f.json) {
    nlohmann::json j = nlohmann::json::parse(t->toJson());
    j["markdown"] = md;
    std::cout << j.dump(2) << "\n";
  } else {
    std::cout << md;
  }
  return 0;
}
