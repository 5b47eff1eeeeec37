#include "worker/cluster/shared_job_queue.h"

#include <algorithm>
#include <pqxx/pqxx>
#include <regex>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "worker/cluster/notification_listener.h"
#include "worker/runtime/status_details.h"

namespace meshattn::cluster {
namespace {

// Every query that returns jobs returns these columns, read by recordOf.
constexpr const char* kColumns =
    "id, kind, model, spec, priority, coalesce(idempotency_key, ''), trace_id, seq, state, stage, fraction, version, "
    "attempts, coalesce(lease_owner, ''), cancel_requested, error_code, error_message, result_blob, "
    "extract(epoch from submitted_at)::float8, coalesce(extract(epoch from started_at), 0)::float8, "
    "coalesce(extract(epoch from finished_at), 0)::float8, extract(epoch from deadline - clock_timestamp())::float8, "
    "extract(epoch from deadline - submitted_at)::float8";

// kColumns with every column qualified by `table` (a CTE over the table's rows).
std::string columnsOf(const std::string& table) {
  std::string out = kColumns;
  for (const char* column : {"id",           "kind",          "model",
                             "spec",         "priority",      "idempotency_key",
                             "trace_id",     "seq",           "state",
                             "stage",        "fraction",      "version",
                             "attempts",     "lease_owner",   "cancel_requested",
                             "error_code",   "error_message", "result_blob",
                             "submitted_at", "started_at",    "finished_at",
                             "deadline"}) {
    out = std::regex_replace(out, std::regex(std::string("\\b") + column + "\\b"), table + "." + column);
  }
  return out;
}

SharedJobRecord recordOf(const pqxx::row& row) {
  SharedJobRecord r;
  r.spec.id = row[0].as<std::string>();
  r.spec.kind = row[1].as<std::string>();
  r.spec.model = row[2].as<std::string>();
  r.spec.spec = row[3].as<std::string>();
  r.spec.priority = row[4].as<int>();
  r.spec.idempotency_key = row[5].as<std::string>();
  r.spec.trace_id = row[6].as<std::string>();
  r.sequence = row[7].as<int64_t>();
  r.state = parseJobState(row[8].as<std::string>());
  r.stage = row[9].as<std::string>();
  r.fraction = row[10].as<double>();
  r.version = row[11].as<int64_t>();
  r.attempts = row[12].as<int>();
  r.lease_owner = row[13].as<std::string>();
  r.cancel_requested = row[14].as<bool>();
  const int code = row[15].as<int>();
  if (code != 0) r.status = absl::Status(absl::StatusCode(code), row[16].as<std::string>());
  r.result_blob = row[17].as<std::string>();
  r.submitted_at = row[18].as<double>();
  r.started_at = row[19].as<double>();
  r.finished_at = row[20].as<double>();
  if (!row[21].is_null()) r.seconds_to_deadline = row[21].as<double>();
  if (!row[22].is_null()) r.spec.timeout_seconds = row[22].as<double>();
  if (row.size() > 23 && !row[23].is_null()) r.result_inline = pqxx::binarystring(row[23]).str();
  return r;
}

// A PostgreSQL array literal of text values.
std::string textArray(const std::vector<std::string>& values) {
  std::string out = "{";
  for (size_t i = 0; i < values.size(); ++i) {
    if (i) out += ',';
    out += '"';
    for (char c : values[i]) {
      if (c == '"' || c == '\\') out += '\\';
      out += c;
    }
    out += '"';
  }
  return out + "}";
}

// Delivered when the transaction commits (notification_listener.h).
void notify(pqxx::work& tx, const char* channel, const std::string& payload = "") {
  tx.exec_params("SELECT pg_notify($1, $2)", channel, payload);
}

const char* endStateOf(const absl::Status& s) {
  if (s.ok()) return "succeeded";
  if (absl::IsCancelled(s)) return "cancelled";
  if (absl::IsDeadlineExceeded(s)) return "expired";
  return "failed";
}

}  // namespace

pool::JobState parseJobState(const std::string& name) {
  for (pool::JobState s : {pool::JobState::kQueued, pool::JobState::kRunning, pool::JobState::kSucceeded,
                           pool::JobState::kFailed, pool::JobState::kCancelled, pool::JobState::kExpired}) {
    if (name == pool::toString(s)) return s;
  }
  return pool::JobState::kFailed;
}

SharedJobQueue::SharedJobQueue(PostgresPool& pool, SharedJobQueueOptions options) : pool_(pool), options_(options) {}

absl::StatusOr<SharedJobRecord> SharedJobQueue::submit(const SharedJobSpec& spec) {
  // One autocommit statement on the common path: admitted only below capacity, a used idempotency
  // key inserts nothing, and the notifications go with the row. (Front ends admitting at the same
  // instant can pass the capacity by the few rows they insert together.)
  static const std::string kInsertedColumns = columnsOf("ins");
  return pool_.fetch<SharedJobRecord>([&](pqxx::connection& c) -> absl::StatusOr<SharedJobRecord> {
    pqxx::nontransaction tx(c);
    pqxx::result r = tx.exec_params(
        absl::StrCat("WITH ins AS (INSERT INTO meshattn_jobs (id, kind, model, spec, priority, idempotency_key, "
                     "trace_id, submitted_at, deadline, max_attempts) SELECT $1, $2, $3, $4, $5, NULLIF($6, ''), $7, "
                     "t.now, CASE WHEN $8::float8 < 0 THEN NULL ELSE t.now + $8::float8 * interval '1 second' END, $9 "
                     "FROM (SELECT clock_timestamp() AS now) t "
                     "WHERE (SELECT count(*) FROM meshattn_jobs WHERE state = 'queued') < $10 "
                     "ON CONFLICT (idempotency_key) DO NOTHING RETURNING *) SELECT ",
                     kInsertedColumns, ", pg_notify('", kQueueChannel, "', ''), pg_notify('", kJobChannel,
                     "', ins.id) FROM ins"),
        spec.id, spec.kind, spec.model, spec.spec, spec.priority, spec.idempotency_key, spec.trace_id,
        spec.timeout_seconds ? std::max(0.0, *spec.timeout_seconds) : -1.0, options_.max_attempts, options_.capacity);
    if (!r.empty()) return recordOf(r[0]);
    if (!spec.idempotency_key.empty()) {
      pqxx::result old = tx.exec_params(
          absl::StrCat("SELECT ", kColumns, " FROM meshattn_jobs WHERE idempotency_key = $1"), spec.idempotency_key);
      if (!old.empty()) return recordOf(old[0]);
    }
    const int64_t queued = tx.exec("SELECT count(*) FROM meshattn_jobs WHERE state = 'queued'")[0][0].as<int64_t>();
    return runtime::withRetryDelay(
        absl::ResourceExhaustedError(absl::StrCat("the deployment's job queue is full (", queued, " of ",
                                                  options_.capacity, " jobs queued); retry later")),
        options_.retry_delay_seconds);
  });
}

absl::StatusOr<std::optional<SharedJobRecord>> SharedJobQueue::claim(const std::string& runner,
                                                                     const std::vector<std::string>& models) {
  // One autocommit statement; a queued job past its deadline is never claimed (reapExpired ends it).
  static const std::string kClaimedColumns = columnsOf("c");
  return pool_.fetch<std::optional<SharedJobRecord>>(
      [&](pqxx::connection& c) -> absl::StatusOr<std::optional<SharedJobRecord>> {
        pqxx::nontransaction tx(c);
        pqxx::result r = tx.exec_params(
            absl::StrCat("WITH c AS (UPDATE meshattn_jobs SET state = 'running', stage = 'started', attempts = "
                         "attempts + 1, lease_owner = $1, lease_expires = clock_timestamp() + $2::float8 * interval "
                         "'1 second', started_at = coalesce(started_at, clock_timestamp()), version = version + 1 "
                         "WHERE id = (SELECT id FROM meshattn_jobs WHERE state = 'queued' AND (model = '' OR model = "
                         "ANY($3::text[])) AND (deadline IS NULL OR deadline > clock_timestamp()) ORDER BY priority "
                         "DESC, seq LIMIT 1 FOR UPDATE SKIP LOCKED) RETURNING *) SELECT ",
                         kClaimedColumns, ", pg_notify('", kJobChannel, "', c.id) FROM c"),
            runner, options_.lease_seconds, textArray(models));
        if (r.empty()) return std::optional<SharedJobRecord>();
        return std::optional<SharedJobRecord>(recordOf(r[0]));
      });
}

absl::StatusOr<SharedJobQueue::Heartbeat> SharedJobQueue::heartbeat(const std::string& id, const std::string& runner,
                                                                    const std::string& stage, double fraction) {
  return pool_.fetch<Heartbeat>([&](pqxx::connection& c) -> absl::StatusOr<Heartbeat> {
    pqxx::nontransaction tx(c);
    pqxx::result r = tx.exec_params(
        absl::StrCat("WITH h AS (UPDATE meshattn_jobs SET lease_expires = clock_timestamp() + $3::float8 * interval "
                     "'1 second', stage = $4, fraction = $5, version = version + 1 WHERE id = $1 AND state = 'running' "
                     "AND lease_owner = $2 RETURNING id, cancel_requested) SELECT h.cancel_requested, pg_notify('",
                     kJobChannel, "', h.id) FROM h"),
        id, runner, options_.lease_seconds, stage, fraction);
    return r.empty() ? Heartbeat{false, true} : Heartbeat{r[0][0].as<bool>(), false};
  });
}

absl::Status SharedJobQueue::finish(const std::string& id, const std::string& runner, const absl::Status& status,
                                    const std::string& result_blob, const std::string& result_inline,
                                    int64_t result_bytes) {
  if (result_inline.size() > kInlineResultBytes) {
    return absl::InvalidArgumentError("an inline result must be at most kInlineResultBytes; store it as a blob");
  }
  return pool_.run([&](pqxx::connection& c) -> absl::Status {
    pqxx::nontransaction tx(c);
    pqxx::result r = tx.exec_params(
        absl::StrCat("WITH f AS (UPDATE meshattn_jobs SET state = $3, stage = $3, fraction = CASE WHEN $3 = "
                     "'succeeded' THEN 1 ELSE fraction END, finished_at = clock_timestamp(), error_code = $4, "
                     "error_message = $5, result_blob = $6, result_inline = NULLIF($7, ''::bytea), result_bytes = $8, "
                     "lease_owner = NULL, "
                     "lease_expires = NULL, version = "
                     "version + 1 WHERE id = $1 AND state = 'running' AND lease_owner = $2 RETURNING id) "
                     "SELECT pg_notify('",
                     kJobChannel, "', f.id) FROM f"),
        id, runner, endStateOf(status), int(status.code()), std::string(status.message()), result_blob,
        pqxx::binarystring(result_inline), std::max<int64_t>(result_bytes, int64_t(result_inline.size())));
    if (r.empty()) return absl::FailedPreconditionError(absl::StrCat("job ", id, " is no longer held by ", runner));
    return absl::OkStatus();
  });
}

absl::Status SharedJobQueue::release(const std::string& id, const std::string& runner) {
  return pool_.run([&](pqxx::connection& c) -> absl::Status {
    pqxx::work tx(c);
    tx.exec_params(
        "UPDATE meshattn_jobs SET state = CASE WHEN cancel_requested THEN 'cancelled' ELSE 'queued' END, "
        "stage = CASE WHEN cancel_requested THEN 'cancelled' ELSE 'queued' END, "
        "finished_at = CASE WHEN cancel_requested THEN clock_timestamp() END, "
        "error_code = CASE WHEN cancel_requested THEN 1 ELSE 0 END, "
        "error_message = CASE WHEN cancel_requested THEN 'the job was cancelled' ELSE '' END, "
        "attempts = greatest(attempts - 1, 0), lease_owner = NULL, lease_expires = NULL, version = version + 1 "
        "WHERE id = $1 AND state = 'running' AND lease_owner = $2",
        id, runner);
    notify(tx, kQueueChannel);
    notify(tx, kJobChannel, id);
    tx.commit();
    return absl::OkStatus();
  });
}

absl::StatusOr<int64_t> SharedJobQueue::reapExpired() {
  return pool_.fetch<int64_t>([&](pqxx::connection& c) -> absl::StatusOr<int64_t> {
    pqxx::work tx(c);
    // Queued jobs whose deadline passed end expired (claims skip them).
    const int64_t expired =
        tx.exec(
              "UPDATE meshattn_jobs SET state = 'expired', stage = 'expired', finished_at = clock_timestamp(), "
              "error_code = 4, error_message = 'the job''s deadline passed while it was queued', version = version + 1 "
              "WHERE id IN (SELECT id FROM meshattn_jobs WHERE state = 'queued' AND deadline <= clock_timestamp() "
              "FOR UPDATE SKIP LOCKED)")
            .affected_rows();
    pqxx::result r = tx.exec(
        "UPDATE meshattn_jobs SET "
        "state = CASE WHEN cancel_requested THEN 'cancelled' WHEN attempts >= max_attempts THEN 'failed' "
        "ELSE 'queued' END, "
        "stage = CASE WHEN cancel_requested THEN 'cancelled' WHEN attempts >= max_attempts THEN 'failed' "
        "ELSE 'queued' END, "
        "finished_at = CASE WHEN cancel_requested OR attempts >= max_attempts THEN clock_timestamp() END, "
        "error_code = CASE WHEN cancel_requested THEN 1 WHEN attempts >= max_attempts THEN 13 ELSE 0 END, "
        "error_message = CASE WHEN cancel_requested THEN 'the job was cancelled' "
        "WHEN attempts >= max_attempts THEN format('the job was tried %s times and each time its runner stopped "
        "before finishing (crashed, killed or cut off); it is not tried again', attempts) ELSE '' END, "
        "lease_owner = NULL, lease_expires = NULL, version = version + 1 "
        "WHERE id IN (SELECT id FROM meshattn_jobs WHERE state = 'running' AND lease_expires < clock_timestamp() "
        "FOR UPDATE SKIP LOCKED)");
    const int64_t changed = expired + int64_t(r.affected_rows());
    if (changed > 0) {
      notify(tx, kQueueChannel);
      notify(tx, kJobChannel);
    }
    tx.commit();
    return changed;
  });
}

absl::StatusOr<SharedJobRecord> SharedJobQueue::get(const std::string& id) {
  return pool_.fetch<SharedJobRecord>([&](pqxx::connection& c) -> absl::StatusOr<SharedJobRecord> {
    SharedJobRecord out;
    pqxx::nontransaction tx(c);
    pqxx::result r =
        tx.exec_params(absl::StrCat("SELECT ", kColumns, ", result_inline FROM meshattn_jobs WHERE id = $1"), id);
    if (r.empty()) return absl::NotFoundError(absl::StrCat("no job ", id));
    out = recordOf(r[0]);
    return out;
  });
}

absl::StatusOr<SharedJobRecord> SharedJobQueue::cancel(const std::string& id) {
  return pool_.fetch<SharedJobRecord>([&](pqxx::connection& c) -> absl::StatusOr<SharedJobRecord> {
    SharedJobRecord out;
    pqxx::work tx(c);
    pqxx::result r = tx.exec_params(
        absl::StrCat("UPDATE meshattn_jobs SET "
                     "state = CASE WHEN state = 'queued' THEN 'cancelled' ELSE state END, "
                     "stage = CASE WHEN state = 'queued' THEN 'cancelled' ELSE stage END, "
                     "finished_at = CASE WHEN state = 'queued' THEN clock_timestamp() ELSE finished_at END, "
                     "error_code = CASE WHEN state = 'queued' THEN 1 ELSE error_code END, "
                     "error_message = CASE WHEN state = 'queued' THEN 'the job was cancelled' ELSE error_message END, "
                     "cancel_requested = cancel_requested OR state IN ('queued', 'running'), "
                     "version = version + CASE WHEN state IN ('queued', 'running') THEN 1 ELSE 0 END "
                     "WHERE id = $1 RETURNING ",
                     kColumns),
        id);
    if (r.empty()) return absl::NotFoundError(absl::StrCat("no job ", id));
    out = recordOf(r[0]);
    notify(tx, kJobChannel, id);
    tx.commit();
    return out;
  });
}

absl::StatusOr<std::pair<std::vector<SharedJobRecord>, std::string>> SharedJobQueue::list(
    int page_size, const std::string& token, std::optional<pool::JobState> state) {
  int64_t below = 0;
  if (!token.empty() && (!absl::SimpleAtoi(token, &below) || below <= 0)) {
    return runtime::invalidField("page_token", absl::StrCat("page token \"", token.substr(0, 40), "\" is not valid"));
  }
  const int limit = std::clamp(page_size <= 0 ? 100 : page_size, 1, 1000);
  return pool_.fetch<std::pair<std::vector<SharedJobRecord>, std::string>>(
      [&](pqxx::connection& c) -> absl::StatusOr<std::pair<std::vector<SharedJobRecord>, std::string>> {
        std::pair<std::vector<SharedJobRecord>, std::string> out;
        pqxx::nontransaction tx(c);
        pqxx::result r = tx.exec_params(
            absl::StrCat("SELECT ", kColumns,
                         " FROM meshattn_jobs WHERE ($1::bigint = 0 OR seq < $1::bigint) AND ($2 = '' OR "
                         "state = $2) ORDER BY seq DESC LIMIT $3"),
            below, state ? pool::toString(*state) : "", limit + 1);
        out.first.clear();
        for (int i = 0; i < int(r.size()) && i < limit; ++i) out.first.push_back(recordOf(r[i]));
        out.second = int(r.size()) > limit ? std::to_string(out.first.back().sequence) : "";
        return out;
      });
}

absl::StatusOr<std::vector<SharedJobRecord>> SharedJobQueue::changedSince(
    const std::vector<std::pair<std::string, int64_t>>& seen) {
  std::vector<SharedJobRecord> out;
  if (seen.empty()) return out;
  std::vector<std::string> ids, versions;
  for (const auto& [id, v] : seen) {
    ids.push_back(id);
    versions.push_back(std::to_string(v));
  }
  absl::Status s = pool_.run([&](pqxx::connection& c) -> absl::Status {
    pqxx::nontransaction tx(c);
    pqxx::result r = tx.exec_params(
        absl::StrCat("SELECT ", kColumns, ", result_inline",
                     " FROM meshattn_jobs JOIN unnest($1::text[], $2::bigint[]) AS seen(sid, sversion) ON id = sid "
                     "WHERE version > sversion"),
        textArray(ids), textArray(versions));
    out.clear();
    for (const pqxx::row& row : r) out.push_back(recordOf(row));
    return absl::OkStatus();
  });
  if (!s.ok()) return s;
  return out;
}

absl::StatusOr<int64_t> SharedJobQueue::backlog() {
  int64_t n = 0;
  absl::Status s = pool_.run([&](pqxx::connection& c) -> absl::Status {
    pqxx::nontransaction tx(c);
    n = tx.exec("SELECT count(*) FROM meshattn_jobs WHERE state = 'queued'")[0][0].as<int64_t>();
    return absl::OkStatus();
  });
  if (!s.ok()) return s;
  return n;
}

absl::StatusOr<std::vector<std::string>> SharedJobQueue::pruneFinished(int64_t keep, int64_t result_budget_bytes) {
  using Keys = std::vector<std::string>;
  return pool_.fetch<Keys>([&](pqxx::connection& c) -> absl::StatusOr<Keys> {
    pqxx::work tx(c);
    std::vector<std::string> deleted;
    // Newest first: each finished job's rank and the result bytes of it and the newer ones.
    for (const pqxx::row& row : tx.exec_params(
             "DELETE FROM meshattn_jobs WHERE id IN (SELECT id FROM (SELECT id, row_number() OVER w AS rank, "
             "sum(result_bytes) OVER w AS newer_bytes FROM meshattn_jobs WHERE finished_at IS NOT NULL "
             "WINDOW w AS (ORDER BY seq DESC)) f WHERE rank > $1::bigint OR ($2::bigint > 0 AND rank > 1 AND "
             "newer_bytes > "
             "$2::bigint)) "
             "RETURNING result_blob",
             keep, result_budget_bytes)) {
      if (!row[0].as<std::string>().empty()) deleted.push_back(row[0].as<std::string>());
    }
    // Of their blobs, those no remaining job names (results are content addressed, so two jobs
    // can share one); this statement sees the deletion above.
    Keys unused;
    for (const pqxx::row& row :
         tx.exec_params("SELECT DISTINCT k FROM unnest($1::text[]) AS k WHERE NOT EXISTS (SELECT 1 FROM "
                        "meshattn_jobs WHERE result_blob = k)",
                        textArray(deleted))) {
      unused.push_back(row[0].as<std::string>());
    }
    tx.commit();
    return unused;
  });
}

absl::StatusOr<int64_t> SharedJobQueue::finishedResultBytes() {
  return pool_.fetch<int64_t>([&](pqxx::connection& c) -> absl::StatusOr<int64_t> {
    pqxx::nontransaction tx(c);
    return tx.exec("SELECT coalesce(sum(result_bytes), 0) FROM meshattn_jobs WHERE finished_at IS NOT NULL")[0][0]
        .as<int64_t>();
  });
}

}  // namespace meshattn::cluster
