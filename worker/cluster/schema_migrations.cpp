#include "worker/cluster/schema_migrations.h"

#include <pqxx/pqxx>

#include "absl/strings/str_cat.h"

namespace meshattn::cluster {
namespace {

// Any constant all meshattn processes agree on: the advisory lock that serialises migrations.
constexpr int64_t kMigrationLock = 0x6d65736861747431;  // "meshatt1"

constexpr const char* kInitial = R"sql(
CREATE TABLE meshattn_meshes (
  id          text PRIMARY KEY,
  record      text NOT NULL,                 -- the mesh record as JSON (server/mesh_store.h)
  blob        text NOT NULL,                 -- the key of the stored mesh bytes
  bytes       bigint NOT NULL,
  seq         bigserial UNIQUE,              -- upload order; page tokens
  created_at  timestamptz NOT NULL DEFAULT clock_timestamp()
);

CREATE TABLE meshattn_jobs (
  id               text PRIMARY KEY,
  seq              bigserial UNIQUE,         -- submission order; page tokens
  kind             text NOT NULL,
  model            text NOT NULL,            -- "name@version" a runner must have loaded; '' any runner
  spec             text NOT NULL,            -- worker/tasks/task_codec.h
  priority         int NOT NULL,
  idempotency_key  text UNIQUE,
  trace_id         text NOT NULL DEFAULT '',
  state            text NOT NULL DEFAULT 'queued',
  stage            text NOT NULL DEFAULT 'queued',
  fraction         double precision NOT NULL DEFAULT 0,
  version          bigint NOT NULL DEFAULT 1, -- increases on every change
  submitted_at     timestamptz NOT NULL DEFAULT clock_timestamp(),
  started_at       timestamptz,
  finished_at      timestamptz,
  deadline         timestamptz,               -- the database's clock: the same on every machine
  attempts         int NOT NULL DEFAULT 0,
  max_attempts     int NOT NULL,
  lease_owner      text,
  lease_expires    timestamptz,
  cancel_requested boolean NOT NULL DEFAULT false,
  error_code       int NOT NULL DEFAULT 0,
  error_message    text NOT NULL DEFAULT '',
  result_blob      text NOT NULL DEFAULT ''
);
CREATE INDEX meshattn_jobs_queued ON meshattn_jobs (priority DESC, seq) WHERE state = 'queued';
CREATE INDEX meshattn_jobs_leases ON meshattn_jobs (lease_expires) WHERE state = 'running';
CREATE INDEX meshattn_jobs_finished ON meshattn_jobs (finished_at) WHERE finished_at IS NOT NULL;

CREATE TABLE meshattn_operators (
  key        text PRIMARY KEY,               -- the operator cache's key (mesh digest and options)
  mesh_id    text NOT NULL,
  blob       text NOT NULL,
  created_at timestamptz NOT NULL DEFAULT clock_timestamp()
);
CREATE INDEX meshattn_operators_mesh ON meshattn_operators (mesh_id);

CREATE TABLE meshattn_blobs (
  key       text PRIMARY KEY,
  kind      text NOT NULL,
  bytes     bigint NOT NULL,
  last_used timestamptz NOT NULL DEFAULT clock_timestamp()
);
CREATE INDEX meshattn_blobs_lru ON meshattn_blobs (kind, last_used);
)sql";

// Small results (under SharedJobQueue's inline limit) live in the row: no blob to write, sync and
// read for the common case of a few thousand values.
constexpr const char* kInlineResults = R"sql(
ALTER TABLE meshattn_jobs ADD COLUMN result_inline bytea;
)sql";

// Each upload's vertex and face maps onto its mesh (worker/cache/upload_map.h), a blob named by
// the upload id; deleted with the mesh.
constexpr const char* kUploadMaps = R"sql(
CREATE TABLE meshattn_uploads (
  id       text PRIMARY KEY,                 -- the upload id (hex SHA-256 of the maps)
  mesh_id  text NOT NULL,
  blob     text NOT NULL,
  bytes    bigint NOT NULL                   -- counted in the mesh store's budget
);
CREATE INDEX meshattn_uploads_mesh ON meshattn_uploads (mesh_id);
)sql";

// The operator cache's entries with their sizes and last use (shared_operator_index.h): the
// deployment's disk budget evicts by them.
constexpr const char* kOperatorUsage = R"sql(
ALTER TABLE meshattn_operators ADD COLUMN bytes bigint NOT NULL DEFAULT 0;
ALTER TABLE meshattn_operators ADD COLUMN last_used timestamptz NOT NULL DEFAULT clock_timestamp();
CREATE INDEX meshattn_operators_lru ON meshattn_operators (last_used, key);
)sql";

// Each finished job's result size (blob or inline): the deployment's result budget prunes by it.
constexpr const char* kResultSizes = R"sql(
ALTER TABLE meshattn_jobs ADD COLUMN result_bytes bigint NOT NULL DEFAULT 0;
)sql";

}  // namespace

const std::vector<Migration>& schemaMigrations() {
  static const std::vector<Migration> migrations = {{1, "initial", kInitial},
                                                    {2, "inline_results", kInlineResults},
                                                    {3, "upload_maps", kUploadMaps},
                                                    {4, "operator_usage", kOperatorUsage},
                                                    {5, "result_sizes", kResultSizes}};
  return migrations;
}

absl::StatusOr<int> applyMigrations(PostgresPool& pool) {
  int version = 0;
  absl::Status s = pool.run([&](pqxx::connection& c) -> absl::Status {
    pqxx::work tx(c);
    tx.exec_params("SELECT pg_advisory_xact_lock($1)", kMigrationLock);
    tx.exec(
        "CREATE TABLE IF NOT EXISTS meshattn_schema_migrations (version int PRIMARY KEY, name text NOT NULL, "
        "applied_at timestamptz NOT NULL DEFAULT clock_timestamp())");
    version = tx.exec("SELECT coalesce(max(version), 0) FROM meshattn_schema_migrations")[0][0].as<int>();
    const std::vector<Migration>& all = schemaMigrations();
    if (version > all.back().version) {
      return absl::FailedPreconditionError(
          absl::StrCat("the database's schema is version ", version, "; this build knows up to ", all.back().version));
    }
    for (const Migration& m : all) {
      if (m.version <= version) continue;
      tx.exec(m.sql);
      tx.exec_params("INSERT INTO meshattn_schema_migrations (version, name) VALUES ($1, $2)", m.version, m.name);
      version = m.version;
    }
    tx.commit();
    return absl::OkStatus();
  });
  if (!s.ok()) return s;
  return version;
}

}  // namespace meshattn::cluster
