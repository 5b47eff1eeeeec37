// meshattn: the command-line client of meshattn-server.
//
//   meshattn [--server HOST:PORT] [--token T] [--tls-ca PEM [--tls-cert PEM --tls-key PEM]]
//            [--timeout S] [--json] COMMAND ...
//   health                      is the server SERVING?
//   upload FILE [--name N] [--weld]
//   meshes | mesh ID | delete ID
//   operators MESH [--eigenpairs K] [--robust] [--eigenvalues]
//   describe MESH [--kind exact-hks|predicted-hks|signals|features] [--model M] [--times T]
//            [--scaled] [--out FILE.ply]
//   deform MESH (--pose a,b,c,... | --pose-file F) [--model M] [--out FILE.obj|.ply]
//   correspond SOURCE TARGET [--model M] [--hks] [--out FILE.ply]
//   jobs [--limit N] | jobs get ID | jobs watch ID | jobs cancel ID
//   jobs submit describe|operators MESH [--kind ...] [--priority P] [--job-timeout S]
//   models [NAME]
// MESH is a mesh id or a mesh file; a file is uploaded first (idempotent), and --out needs one
// (its faces are read locally with the server's own parser, so vertex order matches).
#include <google/protobuf/util/json_util.h>

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "client/cli/colormap.h"
#include "client/meshattn_client.h"
#include "tools/command_line.h"
#include "tools/progress_bar.h"
#include "worker/geometry/mesh_io.h"

namespace {

using namespace meshattn;
using client::v1::MeshFormat;
namespace v1 = ::meshattn::v1;
using nlohmann::json;

constexpr char kCommands[] = R"(commands:
  health                      is the server SERVING?
  upload FILE [--name N] [--weld]
  meshes | mesh ID | delete ID
  operators MESH [--eigenpairs K] [--robust] [--eigenvalues]
  describe MESH [--kind exact-hks|predicted-hks|signals|features] [--model M] [--times T] [--scaled] [--out FILE.ply]
  deform MESH (--pose a,b,c,... | --pose-file F) [--model M] [--out FILE.obj|.ply]
  correspond SOURCE TARGET [--model M] [--hks] [--out FILE.ply]
  jobs [--limit N] | jobs get ID | jobs watch ID | jobs cancel ID
  jobs submit describe|operators MESH [--kind K] [--priority P] [--job-timeout S]
  models [NAME]
MESH is a mesh id (from upload) or a mesh file (uploaded first).)";

// Every option of every command, declared once: the global ones into the client's options, the
// commands' ones checked here (numbers must parse) and read by the commands with has() / value().
tools::CommandLine commandLine(client::ClientOptions& o) {
  tools::CommandLine cl("meshattn", "[options] COMMAND ...", kCommands);
  std::string* any = nullptr;  // a command's option: read with value()
  cl.option("server", &o.target, "HOST:PORT of meshattn-server");
  cl.option("token", &o.token, "bearer token");
  cl.option("tls-ca", &o.tls_ca, "CA certificate (PEM): connect with TLS");
  cl.option("tls-cert", &o.tls_cert, "client certificate (PEM): mutual TLS");
  cl.option("tls-key", &o.tls_key, "client key (PEM)");
  cl.option("tls-server-name", &o.tls_server_name, "name the server's certificate is checked against");
  cl.option("timeout", &o.timeout_seconds, "per-call deadline in seconds (0: none)");
  cl.flag("json", nullptr, "print JSON");
  cl.flag("json-arrays", nullptr, "with --json, print the result arrays too");
  cl.option("name", any, "upload: the mesh's name");
  cl.flag("weld", nullptr, "upload: weld coincident vertices");
  cl.option("eigenpairs", static_cast<int*>(nullptr), "operators: Laplacian eigenpairs");
  cl.flag("robust", nullptr, "operators: robust (intrinsic Delaunay) operators");
  cl.flag("eigenvalues", nullptr, "operators: return the eigenvalues");
  cl.option("kind", any, "describe: exact-hks, predicted-hks, signals or features (default exact-hks)");
  cl.option("model", any, "describe, deform, correspond: the model (default: the task's default)");
  cl.option("times", static_cast<int*>(nullptr), "describe: HKS times");
  cl.flag("scaled", nullptr, "describe: scale-invariant HKS");
  cl.option("out", any, "describe, deform, correspond: write the result as a mesh file");
  cl.option("pose", any, "deform: comma-separated axis-angle values");
  cl.option("pose-file", any, "deform: a file of axis-angle values");
  cl.flag("hks", nullptr, "correspond: exact HKS features instead of a model");
  cl.option("limit", static_cast<int*>(nullptr), "jobs: how many to list");
  cl.option("priority", static_cast<int*>(nullptr), "jobs submit: 0..9, higher first");
  cl.option("job-timeout", static_cast<double*>(nullptr), "jobs submit: deadline in seconds");
  return cl;
}

int fail(const absl::Status& s) {
  std::cerr << "meshattn: " << absl::StatusCodeToString(s.code()) << ": " << s.message() << "\n";
  return 1;
}

std::string toJson(const google::protobuf::Message& m) {
  std::string out;
  google::protobuf::util::JsonPrintOptions o;
  o.preserve_proto_field_names = true;
  (void)google::protobuf::util::MessageToJsonString(m, &out, o);
  return out;
}

// "hks_time_2" before "hks_time_10": digit runs compare by value.
struct NaturalLess {
  bool operator()(const std::string& a, const std::string& b) const {
    size_t i = 0, j = 0;
    while (i < a.size() && j < b.size()) {
      if (std::isdigit(static_cast<unsigned char>(a[i])) && std::isdigit(static_cast<unsigned char>(b[j]))) {
        size_t ie = i, je = j;
        while (ie < a.size() && std::isdigit(static_cast<unsigned char>(a[ie]))) ++ie;
        while (je < b.size() && std::isdigit(static_cast<unsigned char>(b[je]))) ++je;
        const std::string x = a.substr(i, ie - i), y = b.substr(j, je - j);
        if (x.size() != y.size()) return x.size() < y.size();
        if (x != y) return x < y;
        i = ie;
        j = je;
      } else {
        if (a[i] != b[j]) return a[i] < b[j];
        ++i;
        ++j;
      }
    }
    return a.size() - i < b.size() - j;
  }
};

bool isMeshId(const std::string& s) {
  return s.size() == 64 && s.find_first_not_of("0123456789abcdef") == std::string::npos;
}

class Cli {
 public:
  Cli(client::Client& c, const tools::CommandLine& a) : client_(c), args_(a), json_(a.has("json")) {}

  // A mesh argument: a file is uploaded (and remembered for --out), an id is used as it is.
  absl::StatusOr<std::string> meshArg(const std::string& arg, geometry::SurfaceMesh* local = nullptr) {
    if (isMeshId(arg)) {
      if (local && args_.has("out")) {
        return absl::InvalidArgumentError("--out needs a mesh file, not an id (the faces come from the file)");
      }
      return arg;
    }
    tools::ProgressBar bar;
    absl::StatusOr<v1::UploadMeshResponse> up =
        client_.uploadFile(arg, args_.value("name"), args_.has("weld"), [&](int64_t sent, int64_t total) {
          if (!json_) bar.update("upload", total > 0 ? double(sent) / double(total) : 1.0);
        });
    bar.finish();
    if (!up.ok()) return up.status();
    if (local) {
      geometry::MeshReadOptions o;
      o.weld = args_.has("weld");
      absl::StatusOr<geometry::LoadedMesh> m = geometry::readMesh(arg, o);
      if (!m.ok()) return m.status();
      *local = m->mesh;
    }
    return up->mesh().mesh_id();
  }

  client::ProgressCallback progress() {
    return [this](const v1::Progress& p) {
      if (json_) return;
      const std::string stage =
          p.stage() == "queued" ? absl::StrCat("queued (position ", p.queue_position(), ")") : p.stage();
      bar_.update(stage, p.fraction());
    };
  }

  int printTask(const absl::StatusOr<client::TaskOutput>& out) {
    bar_.finish();
    if (!out.ok()) return fail(out.status());
    if (json_) {
      json j = json::parse(toJson(out->summary));
      j["job_id"] = out->job_id;
      for (const auto& [name, a] : out->arrays) {
        json arr = {{"rows", a.rows}, {"columns", a.columns}};
        if (args_.has("json-arrays")) arr["data"] = a.indices.empty() ? json(a.values) : json(a.indices);
        j["array_shapes"][name] = arr;
      }
      std::cout << j.dump(2) << "\n";
    } else {
      const v1::TaskSummary& s = out->summary;
      std::printf(
          "job %s: %lld vertices, %lld faces; operators %s (%.3f s), model %s (%.3f s), compute %.3f s, queue %.3f s\n",
          out->job_id.c_str(), (long long)s.num_vertices(), (long long)s.num_faces(),
          s.operators_cached() ? "cached" : "computed", s.operator_seconds(),
          s.model().empty() ? "-" : s.model().c_str(), s.model_seconds(), s.compute_seconds(), s.queue_seconds());
      if (s.operators_size() > 0) {
        std::printf("  operators:");
        for (const std::string& t : s.operators()) {
          const bool computed = std::find(s.operators_computed().begin(), s.operators_computed().end(), t) !=
                                s.operators_computed().end();
          std::printf(" %s (%s)", t.c_str(), computed ? "computed" : "cached");
        }
        std::printf("\n");
      }
      for (const auto& [name, a] : out->arrays)
        std::printf("  %s: %lld x %d\n", name.c_str(), (long long)a.rows, a.columns);
      const std::map<std::string, double, NaturalLess> scalars(s.scalars().begin(), s.scalars().end());
      for (const auto& [k, v] : scalars) std::printf("  %s = %g\n", k.c_str(), v);
      if (s.eigenvalues_size() > 0) {
        std::printf("  eigenvalues:");
        for (int i = 0; i < s.eigenvalues_size(); ++i) std::printf(" %.6g", s.eigenvalues(i));
        std::printf("\n");
      }
    }
    return 0;
  }

  int writeOut(const geometry::SurfaceMesh& mesh, const std::map<std::string, Eigen::VectorXd>& scalars,
               const Eigen::MatrixX3d& colors) {
    const std::string path = args_.value("out");
    geometry::MeshWriteOptions o;
    const bool ply = path.size() > 4 && path.substr(path.size() - 4) == ".ply";
    if (ply) {
      for (const auto& [name, v] : scalars) {
        o.scalar_names.push_back(name);
        o.scalars.push_back(v);
      }
      o.colors = colors;
    }
    absl::Status s = geometry::writeMesh(path, mesh, o);
    if (!s.ok()) return fail(s);
    if (!json_) std::fprintf(stderr, "wrote %s\n", path.c_str());
    return 0;
  }

  int operators() {
    if (args_.positional().size() < 2) return usage();
    absl::StatusOr<std::string> id = meshArg(args_.positional()[1]);
    if (!id.ok()) return fail(id.status());
    v1::ComputeOperatorsRequest r;
    r.set_mesh_id(*id);
    r.set_return_eigenvalues(args_.has("eigenvalues"));
    int k = 0;
    if (args_.has("eigenpairs") && !absl::SimpleAtoi(args_.value("eigenpairs"), &k)) return usage();
    r.mutable_operators()->set_eigenpairs(k);
    if (args_.has("robust")) r.mutable_operators()->set_mode(v1::OPERATOR_MODE_ROBUST);
    return printTask(client_.computeOperators(r, progress()));
  }

  int describe(bool submit = false) {
    const size_t at = submit ? 3 : 1;
    if (args_.positional().size() <= at) return usage();
    geometry::SurfaceMesh local;
    absl::StatusOr<std::string> id = meshArg(args_.positional()[at], args_.has("out") ? &local : nullptr);
    if (!id.ok()) return fail(id.status());
    v1::DescribeRequest r;
    r.set_mesh_id(*id);
    const std::string kind = (args_.has("kind") ? args_.value("kind") : std::string("exact-hks"));
    const std::map<std::string, v1::DescriptorKind> kinds = {{"exact-hks", v1::DESCRIPTOR_KIND_EXACT_HKS},
                                                             {"predicted-hks", v1::DESCRIPTOR_KIND_PREDICTED_HKS},
                                                             {"signals", v1::DESCRIPTOR_KIND_CANONICAL_SIGNALS},
                                                             {"features", v1::DESCRIPTOR_KIND_FEATURES}};
    if (!kinds.count(kind))
      return fail(absl::InvalidArgumentError("--kind: exact-hks, predicted-hks, signals or features"));
    r.set_kind(kinds.at(kind));
    r.set_model(args_.value("model"));
    int times = 0;
    if (args_.has("times") && !absl::SimpleAtoi(args_.value("times"), &times)) return usage();
    r.set_hks_times(times);
    r.set_hks_scaled(args_.has("scaled"));
    int k = 0;
    if (args_.has("eigenpairs") && !absl::SimpleAtoi(args_.value("eigenpairs"), &k)) return usage();
    r.mutable_operators()->set_eigenpairs(k);
    if (args_.has("robust")) r.mutable_operators()->set_mode(v1::OPERATOR_MODE_ROBUST);
    if (submit) {
      v1::SubmitJobRequest s;
      *s.mutable_describe() = r;
      return submitJob(s);
    }
    absl::StatusOr<client::TaskOutput> out = client_.describe(r, progress());
    const int rc = printTask(out);
    if (rc != 0 || !args_.has("out")) return rc;
    const client::Array& a = out->arrays.begin()->second;
    std::map<std::string, Eigen::VectorXd> scalars;
    for (int c = 0; c < a.columns; ++c) {
      Eigen::VectorXd v(a.rows);
      for (int64_t i = 0; i < a.rows; ++i) v[i] = a.values[size_t(i) * a.columns + c];
      scalars[absl::StrCat(out->arrays.begin()->first, "_", c)] = v;
    }
    // Colour by the first column (log for HKS, whose values span decades).
    Eigen::VectorXd first = scalars.begin()->second;
    if (kind.find("hks") != std::string::npos) first = first.array().max(1e-30).log().matrix();
    return writeOut(local, scalars, client::viridis(first));
  }

  int deform() {
    if (args_.positional().size() < 2) return usage();
    std::string pose_text = args_.value("pose");
    if (args_.has("pose-file")) {
      std::ifstream in(args_.value("pose-file"));
      if (!in) return fail(absl::NotFoundError("cannot read --pose-file " + args_.value("pose-file")));
      std::stringstream ss;
      ss << in.rdbuf();
      pose_text = ss.str();
    }
    v1::DeformRequest r;
    for (absl::string_view t : absl::StrSplit(pose_text, absl::ByAnyChar(", \n\t"), absl::SkipEmpty())) {
      float v;
      if (!absl::SimpleAtof(t, &v))
        return fail(absl::InvalidArgumentError(absl::StrCat("--pose: \"", t, "\" is not a number")));
      r.add_pose(v);
    }
    geometry::SurfaceMesh local;
    absl::StatusOr<std::string> id = meshArg(args_.positional()[1], args_.has("out") ? &local : nullptr);
    if (!id.ok()) return fail(id.status());
    r.set_mesh_id(*id);
    r.set_model(args_.value("model"));
    absl::StatusOr<client::TaskOutput> out = client_.deform(r, progress());
    const int rc = printTask(out);
    if (rc != 0 || !args_.has("out")) return rc;
    const client::Array& p = out->arrays.at("positions");
    geometry::SurfaceMesh moved = local;
    Eigen::VectorXd displacement(p.rows);
    for (int64_t i = 0; i < p.rows; ++i) {
      for (int j = 0; j < 3; ++j) moved.V(i, j) = p.values[size_t(i) * 3 + j];
      displacement[i] = (moved.V.row(i) - local.V.row(i)).norm();
    }
    return writeOut(moved, {{"displacement", displacement}}, client::viridis(displacement));
  }

  int correspond() {
    if (args_.positional().size() < 3) return usage();
    geometry::SurfaceMesh source, target;
    absl::StatusOr<std::string> s = meshArg(args_.positional()[1], args_.has("out") ? &source : nullptr);
    if (!s.ok()) return fail(s.status());
    absl::StatusOr<std::string> t = meshArg(args_.positional()[2], args_.has("out") ? &target : nullptr);
    if (!t.ok()) return fail(t.status());
    v1::CorrespondRequest r;
    r.set_source_mesh_id(*s);
    r.set_target_mesh_id(*t);
    r.set_model(args_.value("model"));
    r.set_use_hks(args_.has("hks"));
    absl::StatusOr<client::TaskOutput> out = client_.correspond(r, progress());
    const int rc = printTask(out);
    if (rc != 0 || !args_.has("out")) return rc;
    // The target coloured by where its matches sit on the source (texture transfer by position).
    const client::Array& match = out->arrays.at("source_vertex");
    const Eigen::MatrixX3d source_colors = client::positionColors(source.V);
    Eigen::MatrixX3d colors(match.rows, 3);
    Eigen::VectorXd index(match.rows);
    for (int64_t i = 0; i < match.rows; ++i) {
      colors.row(i) = source_colors.row(match.indices[size_t(i)]);
      index[i] = double(match.indices[size_t(i)]);
    }
    return writeOut(target, {{"source_vertex", index}}, colors);
  }

  int submitJob(const v1::SubmitJobRequest& base) {
    v1::SubmitJobRequest s = base;
    int priority = 0;
    double timeout = 0;
    if (args_.has("priority") && !absl::SimpleAtoi(args_.value("priority"), &priority)) return usage();
    if (args_.has("job-timeout") && !absl::SimpleAtod(args_.value("job-timeout"), &timeout)) return usage();
    s.set_priority(priority);
    s.set_timeout_seconds(timeout);
    absl::StatusOr<v1::Job> job = client_.submitJob(s);
    if (!job.ok()) return fail(job.status());
    std::cout << (json_ ? toJson(*job) : job->job_id()) << "\n";
    return 0;
  }

  int jobs() {
    const std::string sub = args_.positional().size() > 1 ? args_.positional()[1] : "list";
    if (sub == "list") {
      int limit = 0;
      if (args_.has("limit") && !absl::SimpleAtoi(args_.value("limit"), &limit)) return usage();
      absl::StatusOr<std::vector<v1::Job>> jobs = client_.listJobs(limit);
      if (!jobs.ok()) return fail(jobs.status());
      if (json_) {
        json j = json::array();
        for (const v1::Job& job : *jobs) j.push_back(json::parse(toJson(job)));
        std::cout << j.dump(2) << "\n";
      } else {
        for (const v1::Job& job : *jobs) {
          std::printf("%s  %-17s %-10s %s %.0f%%\n", job.job_id().c_str(), job.kind().c_str(),
                      v1::JobState_Name(job.state()).substr(10).c_str(), job.progress().stage().c_str(),
                      100 * job.progress().fraction());
        }
      }
      return 0;
    }
    if (sub == "submit") {
      if (args_.positional().size() < 4) return usage();
      if (args_.positional()[2] == "describe") return describe(/*submit=*/true);
      if (args_.positional()[2] == "operators") {
        absl::StatusOr<std::string> id = meshArg(args_.positional()[3]);
        if (!id.ok()) return fail(id.status());
        v1::SubmitJobRequest s;
        s.mutable_compute_operators()->set_mesh_id(*id);
        return submitJob(s);
      }
      return usage();
    }
    if (args_.positional().size() < 3) return usage();
    const std::string& id = args_.positional()[2];
    if (sub == "watch") return printTask(client_.watchJob(id, progress()));
    absl::StatusOr<v1::Job> job = sub == "get" ? client_.getJob(id)
                                  : sub == "cancel"
                                      ? client_.cancelJob(id)
                                      : absl::InvalidArgumentError("jobs: get, watch, cancel, submit or list");
    if (!job.ok()) return fail(job.status());
    std::cout << toJson(*job) << "\n";
    return 0;
  }

  int run() {
    const std::string& cmd = args_.positional()[0];
    if (cmd == "health") {
      absl::StatusOr<bool> h = client_.health();
      if (!h.ok()) return fail(h.status());
      std::cout << (json_ ? json({{"serving", *h}}).dump() : (*h ? "SERVING" : "NOT_SERVING")) << "\n";
      return *h ? 0 : 1;
    }
    if (cmd == "upload") {
      if (args_.positional().size() < 2) return usage();
      tools::ProgressBar bar;
      absl::StatusOr<v1::UploadMeshResponse> up = client_.uploadFile(
          args_.positional()[1], args_.value("name"), args_.has("weld"), [&](int64_t sent, int64_t total) {
            if (!json_) bar.update("upload", total > 0 ? double(sent) / double(total) : 1.0);
          });
      bar.finish();
      if (!up.ok()) return fail(up.status());
      if (json_) {
        std::cout << toJson(*up) << "\n";
      } else {
        std::printf("%s %s (%lld vertices, %lld faces)\n%s\n", up->mesh().mesh_id().c_str(),
                    up->created() ? "stored" : "already stored", (long long)up->mesh().num_vertices(),
                    (long long)up->mesh().num_faces(), up->mesh().report().summary().c_str());
      }
      return 0;
    }
    if (cmd == "meshes") {
      absl::StatusOr<std::vector<v1::MeshInfo>> meshes = client_.listMeshes();
      if (!meshes.ok()) return fail(meshes.status());
      for (const v1::MeshInfo& m : *meshes) {
        if (json_)
          std::cout << toJson(m) << "\n";
        else
          std::printf("%s  %8lld V %8lld F  %s\n", m.mesh_id().c_str(), (long long)m.num_vertices(),
                      (long long)m.num_faces(), m.name().c_str());
      }
      return 0;
    }
    if (cmd == "mesh" || cmd == "delete") {
      if (args_.positional().size() < 2) return usage();
      if (cmd == "delete") {
        absl::StatusOr<bool> d = client_.deleteMesh(args_.positional()[1]);
        if (!d.ok()) return fail(d.status());
        std::cout << (*d ? "deleted" : "not stored") << "\n";
        return 0;
      }
      absl::StatusOr<v1::MeshInfo> m = client_.getMesh(args_.positional()[1]);
      if (!m.ok()) return fail(m.status());
      std::cout << toJson(*m) << "\n";
      return 0;
    }
    if (cmd == "operators") return operators();
    if (cmd == "describe") return describe();
    if (cmd == "deform") return deform();
    if (cmd == "correspond") return correspond();
    if (cmd == "jobs") return jobs();
    if (cmd == "models") {
      if (args_.positional().size() > 1) {
        absl::StatusOr<v1::ModelInfo> m = client_.getModel(args_.positional()[1]);
        if (!m.ok()) return fail(m.status());
        std::cout << toJson(*m) << "\n";
        return 0;
      }
      absl::StatusOr<std::vector<v1::ModelInfo>> models = client_.listModels();
      if (!models.ok()) return fail(models.status());
      for (const v1::ModelInfo& m : *models) {
        if (json_)
          std::cout << toJson(m) << "\n";
        else
          std::printf("%-24s %-4s %-8s %-22s pose %3d  %s\n", m.name().c_str(), m.version().c_str(), m.task().c_str(),
                      m.architecture().c_str(), m.pose_length(), m.is_default() ? "default" : "");
      }
      return 0;
    }
    return usage();
  }

 private:
  client::Client& client_;
  const tools::CommandLine& args_;
  int usage() const {
    std::cerr << args_.usage();
    return 2;
  }
  bool json_;
  tools::ProgressBar bar_;
};

}  // namespace

int main(int argc, char** argv) {
  client::ClientOptions o;
  tools::CommandLine cl = commandLine(o);
  if (std::optional<int> exit = cl.parseOrExit(argc, argv)) return *exit;
  if (cl.positional().empty()) {
    std::cerr << cl.usage();
    return 2;
  }
  absl::StatusOr<std::unique_ptr<client::Client>> c = client::Client::connect(o);
  if (!c.ok()) return fail(c.status());
  Cli cli(**c, cl);
  return cli.run();
}
