#include "server/server_config.h"

#include <fstream>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"

namespace meshattn::server {

namespace {

using Setter = std::function<absl::Status(const std::string&)>;

template <typename T>
Setter number(T* out) {
  return [out](const std::string& v) -> absl::Status {
    if constexpr (std::is_floating_point_v<T>) {
      double d;
      if (!absl::SimpleAtod(v, &d)) return absl::InvalidArgumentError("not a number");
      *out = T(d);
    } else {
      int64_t i;
      if (!absl::SimpleAtoi(v, &i)) return absl::InvalidArgumentError("not an integer");
      *out = T(i);
    }
    return absl::OkStatus();
  };
}

Setter text(std::string* out) {
  return [out](const std::string& v) {
    *out = v;
    return absl::OkStatus();
  };
}

Setter boolean(bool* out) {
  return [out](const std::string& v) -> absl::Status {
    if (v == "true" || v == "1")
      *out = true;
    else if (v == "false" || v == "0")
      *out = false;
    else
      return absl::InvalidArgumentError("not a boolean");
    return absl::OkStatus();
  };
}

std::map<std::string, Setter> setters(ServerConfig& c) {
  InferenceServiceOptions& s = c.service;
  return {
      {"listen", text(&c.listen)},
      {"metrics_listen", text(&c.metrics_listen)},
      {"models", text(&c.models)},
      {"data_directory", text(&s.data_directory)},
      {"workers", number(&s.workers)},
      {"threads", number(&s.thread_budget)},
      {"queue_capacity", number(&s.queue_capacity)},
      {"job_retention", number(&s.job_retention)},
      {"result_memory_bytes", number(&s.result_memory_bytes)},
      {"retry_delay_seconds", number(&s.retry_delay_seconds)},
      {"cache_memory_bytes", number(&s.cache_memory_bytes)},
      {"cache_disk_bytes", number(&s.cache_disk_bytes)},
      {"mesh_memory_bytes", number(&s.mesh_memory_bytes)},
      {"mesh_store_bytes", number(&s.mesh_store_bytes)},
      {"max_upload_bytes", number(&s.upload.max_upload_bytes)},
      {"max_concurrent_uploads", number(&s.upload_budget.max_open)},
      {"max_buffered_upload_bytes", number(&s.upload_budget.max_buffered_bytes)},
      {"upload_idle_timeout_seconds", number(&s.upload.idle_timeout_seconds)},
      {"max_name_bytes", number(&s.upload.max_name_bytes)},
      {"max_vertices", number(&s.upload.mesh.max_vertices)},
      {"max_faces", number(&s.upload.mesh.max_faces)},
      {"max_eigenpairs", number(&s.runner.max_eigenpairs)},
      {"memory_budget_bytes", number(&s.runner.memory_budget_bytes)},
      {"grace_seconds", number(&c.grace_seconds)},
      {"drain_delay_seconds", number(&c.drain_delay_seconds)},
      {"stall_seconds", number(&c.stall_seconds)},
      {"tls_cert", text(&c.tls_cert)},
      {"tls_key", text(&c.tls_key)},
      {"tls_client_ca", text(&c.tls_client_ca)},
      {"auth_tokens_file", text(&c.auth_tokens_file)},
      {"max_receive_message_bytes", number(&c.max_receive_message_bytes)},
      {"log_requests", boolean(&c.log_requests)},
      {"check_config", boolean(&c.check_config)},
  };
}

absl::Status apply(std::map<std::string, Setter>& set, const std::string& key, const std::string& value,
                   const std::string& where) {
  auto it = set.find(key);
  if (it == set.end()) return absl::InvalidArgumentError(absl::StrCat(where, ": unknown setting \"", key, "\""));
  if (absl::Status s = it->second(value); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(where, ": ", key, "=\"", value, "\": ", s.message()));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<ServerConfig> parseServerConfig(const std::vector<std::string>& args) {
  ServerConfig c;
  auto set = setters(c);
  // The config file first, wherever --config appears.
  for (size_t i = 0; i < args.size(); ++i) {
    std::string file;
    if (args[i] == "--config" && i + 1 < args.size())
      file = args[i + 1];
    else if (absl::StartsWith(args[i], "--config="))
      file = args[i].substr(9);
    else
      continue;
    std::ifstream in(file);
    if (!in) return absl::NotFoundError(absl::StrCat("cannot read config file ", file));
    std::stringstream ss;
    ss << in.rdbuf();
    nlohmann::json j = nlohmann::json::parse(ss.str(), nullptr, false);
    if (j.is_discarded() || !j.is_object())
      return absl::InvalidArgumentError(absl::StrCat(file, ": not a JSON object"));
    for (auto& [k, v] : j.items()) {
      const std::string value = v.is_string() ? v.get<std::string>() : v.dump();
      if (absl::Status s = apply(set, k, value, file); !s.ok()) return s;
    }
  }
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--config") {
      ++i;
      continue;
    }
    if (absl::StartsWith(a, "--config=")) continue;
    if (!absl::StartsWith(a, "--")) return absl::InvalidArgumentError(absl::StrCat("unexpected argument \"", a, "\""));
    const size_t eq = a.find('=');
    std::string key = a.substr(2, eq == std::string::npos ? std::string::npos : eq - 2);
    std::string value;
    if (eq != std::string::npos) {
      value = a.substr(eq + 1);
    } else if (i + 1 < args.size() && !absl::StartsWith(args[i + 1], "--")) {
      value = args[++i];
    } else {
      value = "true";
    }
    for (char& ch : key) ch = ch == '-' ? '_' : ch;
    if (absl::Status s = apply(set, key, value, "flag --" + key); !s.ok()) return s;
  }
  if ((c.tls_cert.empty()) != (c.tls_key.empty())) {
    return absl::InvalidArgumentError("tls_cert and tls_key must be given together");
  }
  if (!c.tls_client_ca.empty() && c.tls_cert.empty()) {
    return absl::InvalidArgumentError("tls_client_ca (mTLS) needs tls_cert and tls_key");
  }
  if (c.service.workers < 1) return absl::InvalidArgumentError("workers must be at least 1");
  if (c.service.queue_capacity < 1) return absl::InvalidArgumentError("queue_capacity must be at least 1");
  return c;
}

std::string serverConfigUsage() {
  return R"(usage: meshattn-server [--config FILE.json] [--key=value ...]
  --listen=0.0.0.0:50051        gRPC address
  --metrics_listen=0.0.0.0:9464 Prometheus /metrics address (empty: off)
  --models=models               model cards folder
  --data_directory=var/meshattn mesh store and operator cache
  --workers=1 --threads=0       worker threads; thread budget for all of them (0: cores)
  --queue_capacity=64           queued jobs before RESOURCE_EXHAUSTED
  --max_upload_bytes=536870912 --max_vertices=5000000 --max_faces=10000000
  --max_concurrent_uploads=16 --max_buffered_upload_bytes=1073741824   uploads in flight
  --upload_idle_timeout_seconds=30 --max_name_bytes=256
  --grace_seconds=20 --drain_delay_seconds=0
  --memory_budget_bytes=0       memory of all running tasks (0: 3/4 of the cgroup limit or RAM)
  --stall_seconds=600           a job or parse that long past its last check point: health NOT_SERVING
  --tls_cert=PEM --tls_key=PEM [--tls_client_ca=PEM]   TLS, and mTLS with a client CA
  --auth_tokens_file=FILE       bearer tokens, one per line
  --log_requests                one JSON log line per RPC
  --check_config                parse the configuration, print a summary and exit
)";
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
