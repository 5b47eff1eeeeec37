#include "server/server_config.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"
#include "tools/command_line.h"

namespace meshattn::server {

namespace {

using Setter = std::function<absl::Status(const std::string&)>;

// One setting: its key (in the config file; the flag is --key, with '-' or '_'), how a value is
// parsed into the config, its help and its default as --help shows it.
struct Setting {
  std::string key;
  Setter set;
  std::string help;
  std::string default_text;
  bool is_flag = false;
};

template <typename T>
Setting number(std::string key, T* out, std::string help) {
  std::ostringstream shown;
  shown << *out;
  Setter set = [out](const std::string& v) -> absl::Status {
    if constexpr (std::is_floating_point_v<T>) {
      double d;
      if (!absl::SimpleAtod(v, &d) || !std::isfinite(d)) return absl::InvalidArgumentError("not a finite number");
      *out = T(d);
    } else {
      int64_t i;
      if (!absl::SimpleAtoi(v, &i)) return absl::InvalidArgumentError("not an integer");
      *out = T(i);
    }
    return absl::OkStatus();
  };
  return {std::move(key), std::move(set), std::move(help), shown.str()};
}

Setting text(std::string key, std::string* out, std::string help) {
  Setter set = [out](const std::string& v) {
    *out = v;
    return absl::OkStatus();
  };
  return {std::move(key), std::move(set), std::move(help), *out};
}

Setting boolean(std::string key, bool* out, std::string help) {
  Setter set = [out](const std::string& v) -> absl::Status {
    if (v == "true" || v == "1")
      *out = true;
    else if (v == "false" || v == "0")
      *out = false;
    else
      return absl::InvalidArgumentError("not a boolean");
    return absl::OkStatus();
  };
  return {std::move(key), std::move(set), std::move(help), *out ? "true" : "", true};
}

std::vector<Setting> settings(ServerConfig& c) {
  InferenceServiceOptions& s = c.service;
  return {
      text("listen", &c.listen, "gRPC address"),
      text("metrics_listen", &c.metrics_listen, "/metrics, /healthz and /readyz address (empty: off)"),
      text("models", &c.models, "model cards folder"),
      text("data_directory", &s.data_directory, "mesh store and operator cache"),
      number("workers", &s.workers, "worker threads"),
      number("threads", &s.thread_budget, "thread budget of all workers together (0: the cores)"),
      number("queue_capacity", &s.queue_capacity, "queued jobs before RESOURCE_EXHAUSTED"),
      number("job_retention", &s.job_retention, "finished jobs kept for GetJob and ListJobs"),
      number("result_memory_bytes", &s.result_memory_bytes, "result arrays kept for WatchJob"),
      number("retry_delay_seconds", &s.retry_delay_seconds, "retry delay suggested when the queue is full"),
      number("cache_memory_bytes", &s.cache_memory_bytes, "operator cache in memory"),
      number("cache_disk_bytes", &s.cache_disk_bytes,
             "operator cache on disk, least recently used evicted; distributed: of the whole deployment (0: no limit)"),
      number("mesh_memory_bytes", &s.mesh_memory_bytes, "parsed meshes kept in memory"),
      number("mesh_store_bytes", &s.mesh_store_bytes,
             "stored meshes on disk; past it uploads are refused (0: no limit)"),
      number("max_upload_bytes", &s.upload.max_upload_bytes, "largest upload"),
      number("max_concurrent_uploads", &s.upload_budget.max_open, "uploads open at once"),
      number("max_buffered_upload_bytes", &s.upload_budget.max_buffered_bytes, "bytes all open uploads buffer"),
      number("upload_idle_timeout_seconds", &s.upload.idle_timeout_seconds, "an upload silent this long is cancelled"),
      number("max_name_bytes", &s.upload.max_name_bytes, "longest mesh name"),
      number("max_vertices", &s.upload.mesh.max_vertices, "most vertices of an uploaded mesh"),
      number("max_faces", &s.upload.mesh.max_faces, "most faces of an uploaded mesh"),
      number("max_eigenpairs", &s.runner.max_eigenpairs, "most eigenpairs a request may ask for"),
      number("memory_budget_bytes", &s.runner.memory_budget_bytes,
             "memory of all running tasks (0: 3/4 of the cgroup limit or RAM)"),
      number("grace_seconds", &c.grace_seconds, "on SIGTERM, in-flight work finishes for this long"),
      number("drain_delay_seconds", &c.drain_delay_seconds, "on SIGTERM, NOT_SERVING this long before draining"),
      number("stall_seconds", &c.stall_seconds, "a job or parse this long past a check point: NOT_SERVING"),
      text("tls_cert", &c.tls_cert, "TLS certificate (PEM)"),
      text("tls_key", &c.tls_key, "TLS key (PEM)"),
      text("tls_client_ca", &c.tls_client_ca, "client CA (PEM): mutual TLS"),
      text("auth_tokens_file", &c.auth_tokens_file, "bearer tokens, one per line"),
      number("max_receive_message_bytes", &c.max_receive_message_bytes, "largest gRPC message"),
      number("max_connection_age_seconds", &c.max_connection_age_seconds,
             "connections are closed after this long (0: never), so client-side balancing sees new pods"),
      text("database", &s.cluster.database,
           "distributed mode: the PostgreSQL connection string of the deployment's shared state (empty: embedded)"),
      text("blob_directory", &s.cluster.blob_directory, "distributed mode: the shared volume for blobs and operators"),
      boolean("front_end_only", &s.cluster.front_end_only,
              "distributed mode: run no workers (meshattn-worker processes run the jobs)"),
      number("max_attempts", &s.cluster.max_attempts, "distributed mode: claims of a job before it ends FAILED"),
      number("lease_seconds", &s.cluster.lease_seconds,
             "distributed mode: a claim lives this long without a heartbeat"),
      number("poll_seconds", &s.cluster.poll_seconds,
             "distributed mode: changes arrive by LISTEN/NOTIFY; the longest delay if a notification is lost"),
      number("result_budget_bytes", &s.cluster.result_budget_bytes,
             "distributed mode: bytes the finished jobs' results keep together in the database and the blob "
             "store; past it the oldest jobs are deleted (0: no budget)"),
      boolean("log_requests", &c.log_requests, "one JSON log line per RPC"),
      boolean("check_config", &c.check_config, "parse the configuration, print a summary and exit"),
  };
}

// The command line: --config and every setting; a setting's flag is only recorded here and applied
// after the config file, so flags override the file wherever they appear.
tools::CommandLine commandLine(const std::vector<Setting>& table, std::string* config_file) {
  tools::CommandLine cl("meshattn-server", "[--config FILE.json] [--setting value ...]",
                        "The meshattn gRPC inference service. Settings come from the config file (a JSON object, "
                        "keys as below with '_'), then from the flags.");
  cl.option("config", config_file, "JSON config file");
  for (const Setting& s : table) {
    if (s.is_flag) {
      cl.flag(s.key, nullptr, s.help);
    } else {
      cl.custom(
          s.key, "VALUE", [](std::string_view) { return absl::OkStatus(); }, s.help, s.default_text);
    }
  }
  return cl;
}

absl::Status apply(const std::vector<Setting>& table, const std::string& key, const std::string& value,
                   const std::string& where) {
  auto it = std::find_if(table.begin(), table.end(), [&](const Setting& s) { return s.key == key; });
  if (it == table.end()) return absl::InvalidArgumentError(absl::StrCat(where, ": unknown setting \"", key, "\""));
  if (absl::Status s = it->set(value); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(where, ": ", key, "=\"", value, "\": ", s.message()));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<ServerConfig> parseServerConfig(const std::vector<std::string>& args) {
  ServerConfig c;
  const std::vector<Setting> table = settings(c);
  std::string file;
  tools::CommandLine cl = commandLine(table, &file);
  if (absl::Status s = cl.parse(args); !s.ok()) return s;
  if (!cl.positional().empty()) {
    return absl::InvalidArgumentError(absl::StrCat("unexpected argument \"", cl.positional().front(), "\""));
  }
  if (!file.empty()) {
    std::ifstream in(file);
    if (!in) return absl::NotFoundError(absl::StrCat("cannot read config file ", file));
    std::stringstream ss;
    ss << in.rdbuf();
    nlohmann::json j = nlohmann::json::parse(ss.str(), nullptr, false);
    if (j.is_discarded() || !j.is_object()) {
      return absl::InvalidArgumentError(absl::StrCat(file, ": not a JSON object"));
    }
    for (auto& [k, v] : j.items()) {
      const std::string value = v.is_string() ? v.get<std::string>() : v.dump();
      if (absl::Status s = apply(table, k, value, file); !s.ok()) return s;
    }
  }
  for (const Setting& s : table) {
    if (!cl.has(s.key)) continue;
    if (absl::Status st = apply(table, s.key, cl.value(s.key), "flag --" + s.key); !st.ok()) return st;
  }
  if ((c.tls_cert.empty()) != (c.tls_key.empty())) {
    return absl::InvalidArgumentError("tls_cert and tls_key must be given together");
  }
  if (!c.tls_client_ca.empty() && c.tls_cert.empty()) {
    return absl::InvalidArgumentError("tls_client_ca (mTLS) needs tls_cert and tls_key");
  }
  if (c.service.workers < 1) return absl::InvalidArgumentError("workers must be at least 1");
  if (c.service.queue_capacity < 1) return absl::InvalidArgumentError("queue_capacity must be at least 1");
  const ClusterOptions& cluster = c.service.cluster;
  if (cluster.database.empty() != cluster.blob_directory.empty()) {
    return absl::InvalidArgumentError("the distributed mode needs both database and blob_directory");
  }
  if (cluster.front_end_only && cluster.database.empty()) {
    return absl::InvalidArgumentError("front_end_only needs the distributed mode (database and blob_directory)");
  }
  if (cluster.max_attempts < 1 || !(cluster.lease_seconds > 0) || !(cluster.poll_seconds > 0)) {
    return absl::InvalidArgumentError("max_attempts must be at least 1, lease_seconds and poll_seconds positive");
  }
  if (cluster.result_budget_bytes < 0) return absl::InvalidArgumentError("result_budget_bytes must not be negative");
  return c;
}

std::string configSummary(const ServerConfig& c) {
  const std::string mode = c.service.cluster.database.empty()
                               ? absl::StrCat("embedded, data ", c.service.data_directory)
                               : absl::StrCat("distributed, blobs ", c.service.cluster.blob_directory,
                                              c.service.cluster.front_end_only ? ", front end only" : "");
  return absl::StrCat("listen ", c.listen, ", metrics ", c.metrics_listen.empty() ? "off" : c.metrics_listen,
                      ", models ", c.models, ", ", mode, ", ", c.service.cluster.front_end_only ? 0 : c.service.workers,
                      " worker(s), queue ", c.service.queue_capacity, c.tls_cert.empty() ? "" : ", TLS",
                      c.auth_tokens_file.empty() ? "" : ", bearer auth");
}

std::string serverConfigUsage() {
  ServerConfig defaults;
  std::string file;
  return commandLine(settings(defaults), &file).usage();
}

absl::StatusOr<std::vector<std::string>> readTokens(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read tokens file ", path));
  std::vector<std::string> tokens;
  std::string line;
  while (std::getline(in, line)) {
    std::string t(absl::StripAsciiWhitespace(line));
    if (t.empty() || t[0] == '#') continue;
    tokens.push_back(t);
  }
  if (tokens.empty()) return absl::InvalidArgumentError(absl::StrCat(path, " holds no tokens"));
  return tokens;
}

}  // namespace meshattn::server
