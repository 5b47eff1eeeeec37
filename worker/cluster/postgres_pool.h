// PostgresPool: the connections one process keeps to the deployment's PostgreSQL.
//
// `run` lends a connection to a function for one unit of work (a transaction it commits itself).
// A connection the server dropped (a restart, a network cut) is discarded and the work is retried
// once on a fresh one, so a database restart costs callers one failed attempt at most; if the
// database stays down the call is UNAVAILABLE and names the reason. SQL errors are INTERNAL with
// the server's message. libpqxx connections are single-threaded: each is lent to one caller at a
// time. Thread safe.
#pragma once

#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <pqxx/connection>
#include <pqxx/nontransaction>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace meshattn::cluster {

struct PostgresOptions {
  std::string dsn;               // libpq connection string, e.g. "host=/run/pg port=5432 dbname=meshattn user=meshattn"
  int max_idle_connections = 4;  // connections kept open between calls
  double connect_timeout_seconds = 5;
};

class PostgresPool {
 public:
  explicit PostgresPool(PostgresOptions options);
  ~PostgresPool();

  // Runs `work` on a pooled connection. Exceptions of libpqxx become statuses (see above); a
  // status `work` returns is passed through. `work` may run twice (a dropped connection), so it
  // must start its own transaction and not have side effects outside it.
  absl::Status run(const std::function<absl::Status(pqxx::connection&)>& work);

  // run for work that computes a value.
  template <typename T>
  absl::StatusOr<T> fetch(const std::function<absl::StatusOr<T>(pqxx::connection&)>& work) {
    std::optional<absl::StatusOr<T>> out;
    absl::Status s = run([&](pqxx::connection& c) {
      out = work(c);
      return out->status();
    });
    if (!s.ok()) return s;
    return std::move(*out);
  }

  // run for one autocommit statement whose result is not needed.
  template <typename... Params>
  absl::Status execute(const std::string& sql, const Params&... params) {
    return run([&](pqxx::connection& c) {
      pqxx::nontransaction tx(c);
      tx.exec_params(sql, params...);
      return absl::OkStatus();
    });
  }

  // A connection owned by the caller (an advisory lock lives as long as it does).
  absl::StatusOr<std::unique_ptr<pqxx::connection>> connectDedicated();

  const PostgresOptions& options() const { return options_; }

 private:
  absl::StatusOr<std::unique_ptr<pqxx::connection>> take();
  void give(std::unique_ptr<pqxx::connection> c);

  PostgresOptions options_;
  std::mutex mutex_;
  std::vector<std::unique_ptr<pqxx::connection>> idle_;
};

}  // namespace meshattn::cluster
