// meshattn-load: a load generator for meshattn-server (loopback only).
//
//   meshattn-load --server 127.0.0.1:50051 --mesh FILE [--mesh FILE ...] [--clients 1,2,4,8,16]
//                 [--requests 200] [--seconds 30] [--mix describe,deform,correspond] [--model-pose N]
//
// Uploads the meshes and warms their operators (so requests are cache hits), then for each
// client count runs that many concurrent clients (one channel each) until the request count or
// the time limit is reached, mixing Describe (exact HKS), Deform (default deform model, zero
// pose) and Correspond (HKS features). Prints JSON: throughput, latency p50/p95/p99, service
// overhead (end-to-end latency minus the worker's compute time) and errors by gRPC code.
#include <grpcpp/create_channel.h>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <iostream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_split.h"
#include "bench/stopwatch.h"
#include "client/meshattn_client.h"

namespace {

using namespace meshattn;
namespace v1 = ::meshattn::v1;
using nlohmann::json;

struct Options {
  std::string server = "127.0.0.1:50051";
  std::vector<std::string> meshes;
  std::vector<int> clients = {1, 2, 4, 8, 16};
  int64_t requests = 200;  // per client count
  double seconds = 30;     // per client count
  std::vector<std::string> mix = {"describe", "deform", "correspond"};
  std::string token;
};

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, size_t(p * double(v.size() - 1) + 0.5))];
}

bool loopback(const std::string& target) {
  for (const char* prefix : {"127.", "localhost:", "[::1]:", "ipv4:127.", "unix:"}) {
    if (target.rfind(prefix, 0) == 0) return true;
  }
  return false;
}

int usage() {
  std::cerr << "usage: meshattn-load --server 127.0.0.1:PORT --mesh FILE [--mesh FILE ...] [--clients 1,2,4,8,16]\n"
               "                     [--requests 200] [--seconds 30] [--mix describe,deform,correspond] [--token T]\n";
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string k = argv[i], v = argv[i + 1];
    if (k == "--server")
      o.server = v;
    else if (k == "--mesh")
      o.meshes.push_back(v);
    else if (k == "--token")
      o.token = v;
    else if (k == "--requests" && absl::SimpleAtoi(v, &o.requests))
      continue;
    else if (k == "--seconds" && absl::SimpleAtod(v, &o.seconds))
      continue;
    else if (k == "--mix")
      o.mix = absl::StrSplit(v, ',');
    else if (k == "--clients") {
      o.clients.clear();
      for (absl::string_view c : absl::StrSplit(v, ',')) {
        int n;
        if (!absl::SimpleAtoi(c, &n) || n < 1) return usage();
        o.clients.push_back(n);
      }
    } else {
      return usage();
    }
  }
  if (argc % 2 == 0 || o.meshes.empty() || o.mix.empty()) return usage();
  if (!loopback(o.server)) {
    std::cerr << "meshattn-load: only loopback targets are allowed (got " << o.server << ")\n";
    return 2;
  }
  client::ClientOptions co;
  co.target = o.server;
  co.token = o.token;
  auto setup = *client::Client::connect(co);
  std::vector<std::string> ids;
  for (const std::string& m : o.meshes) {
    absl::StatusOr<v1::UploadMeshResponse> up = setup->uploadFile(m);
    if (!up.ok()) {
      std::cerr << "meshattn-load: upload " << m << ": " << up.status().message() << "\n";
      return 1;
    }
    ids.push_back(up->mesh().mesh_id());
    v1::ComputeOperatorsRequest r;
    r.set_mesh_id(ids.back());
    if (absl::Status s = setup->computeOperators(r).status(); !s.ok()) {
      std::cerr << "meshattn-load: operators " << m << ": " << s.message() << "\n";
      return 1;
    }
  }
  int pose_length = 0;
  if (std::find(o.mix.begin(), o.mix.end(), "deform") != o.mix.end()) {
    absl::StatusOr<std::vector<v1::ModelInfo>> models = setup->listModels();
    bool found = false;
    for (const auto& m : models.ok() ? *models : std::vector<v1::ModelInfo>{}) {
      if (m.task() == "deform" && m.is_default()) pose_length = m.pose_length(), found = true;
    }
    if (!found) {
      std::cerr << "meshattn-load: no default deform model on the server; drop deform from --mix\n";
      return 1;
    }
  }
  // Warm each request kind once (models' mesh tensors).
  json levels = json::array();
  for (int n : o.clients) {
    std::atomic<int64_t> issued{0};
    std::mutex mutex;
    std::vector<double> latency, overhead;
    std::map<std::string, int64_t> errors;
    const auto start = bench::Clock::now();
    std::vector<std::thread> threads;
    for (int t = 0; t < n; ++t) {
      threads.emplace_back([&, t] {
        auto c = *client::Client::connect(co);
        std::mt19937 rng(unsigned(1000 + t));
        while (issued.fetch_add(1) < o.requests && bench::since(start) < o.seconds) {
          const std::string& kind = o.mix[rng() % o.mix.size()];
          const std::string& id = ids[rng() % ids.size()];
          const auto t0 = bench::Clock::now();
          absl::StatusOr<client::TaskOutput> out = absl::UnknownError("");
          if (kind == "describe") {
            v1::DescribeRequest r;
            r.set_mesh_id(id);
            r.set_kind(v1::DESCRIPTOR_KIND_EXACT_HKS);
            out = c->describe(r);
          } else if (kind == "deform") {
            v1::DeformRequest r;
            r.set_mesh_id(id);
            for (int k = 0; k < pose_length; ++k) r.add_pose(0.0f);
            out = c->deform(r);
          } else {
            v1::CorrespondRequest r;
            r.set_source_mesh_id(id);
            r.set_target_mesh_id(ids[rng() % ids.size()]);
            r.set_use_hks(true);
            out = c->correspond(r);
          }
          const double seconds = bench::since(t0);
          std::lock_guard<std::mutex> lock(mutex);
          if (out.ok()) {
            latency.push_back(seconds);
            overhead.push_back(seconds - out->summary.compute_seconds());
          } else {
            ++errors[std::string(absl::StatusCodeToString(out.status().code()))];
          }
        }
      });
    }
    for (std::thread& t : threads) t.join();
    const double wall = bench::since(start);
    json level = {{"clients", n},
                  {"ok", latency.size()},
                  {"seconds", wall},
                  {"throughput_rps", double(latency.size()) / wall},
                  {"latency_p50_ms", 1e3 * percentile(latency, 0.50)},
                  {"latency_p95_ms", 1e3 * percentile(latency, 0.95)},
                  {"latency_p99_ms", 1e3 * percentile(latency, 0.99)},
                  {"overhead_p50_ms", 1e3 * percentile(overhead, 0.50)},
                  {"overhead_p95_ms", 1e3 * percentile(overhead, 0.95)},
                  {"errors", errors}};
    std::fprintf(stderr, "clients %2d: %6.1f req/s, p50 %.2f ms, p99 %.2f ms, overhead p50 %.3f ms, errors %zu\n", n,
                 level["throughput_rps"].get<double>(), level["latency_p50_ms"].get<double>(),
                 level["latency_p99_ms"].get<double>(), level["overhead_p50_ms"].get<double>(), errors.size());
    levels.push_back(level);
  }
  json out = {{"benchmark", "load"},
              {"server", o.server},
              {"meshes", o.meshes},
              {"mix", o.mix},
              {"requests_per_level", o.requests},
              {"levels", levels}};
  std::cout << out.dump(2) << "\n";
  return 0;
}
