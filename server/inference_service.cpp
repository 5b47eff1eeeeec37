#include "server/inference_service.h"

#include <filesystem>
#include <random>
#include <thread>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "server/shared_job_table.h"
#include "worker/cluster/advisory_lock.h"
#include "worker/cluster/blob_store.h"
#include "worker/cluster/cluster_runner.h"
#include "worker/cluster/postgres_pool.h"
#include "worker/cluster/schema_migrations.h"
#include "worker/cluster/shared_job_queue.h"
#include "worker/cluster/shared_mesh_index.h"
#include "worker/cluster/shared_operator_index.h"
#include "worker/geometry/scratch_buffer.h"
#include "worker/runtime/status_details.h"
#include "worker/tasks/model_registry.h"
#include "worker/tasks/task_codec.h"
#include "worker/tasks/task_runner.h"

namespace meshattn::server {

namespace {

std::string newJobId() {
  static std::mutex mutex;
  static std::mt19937_64 rng(std::random_device{}());
  std::lock_guard<std::mutex> lock(mutex);
  return absl::StrFormat("job-%016x", rng());
}

}  // namespace

absl::StatusOr<std::unique_ptr<InferenceService>> InferenceService::create(InferenceServiceOptions options,
                                                                           std::unique_ptr<tasks::ModelRegistry> models,
                                                                           ServiceMetrics* metrics) {
  if (!models)
    models = std::make_unique<tasks::ModelRegistry>(std::vector<std::shared_ptr<const tasks::ServedModel>>{});
  std::unique_ptr<InferenceService> s(new InferenceService(std::move(options), std::move(models), metrics));
  const bool distributed = !s->options_.cluster.database.empty();
  if (distributed) {
    if (absl::Status c = s->openCluster(); !c.ok()) return c;
  }
  if (absl::Status st = s->openStores(); !st.ok()) return st;
  s->runner_ = std::make_unique<tasks::TaskRunner>(*s->cache_, *s->models_, s->options_.runner);
  if (metrics) {
    metrics->setMeshesStored(s->meshes_->size());
    metrics->addMeshRecordsQuarantined(s->meshes_->quarantined());
    s->queue_.on_depth = [metrics](int64_t depth) { metrics->setQueueDepth(depth); };
    s->queue_.on_taken = [metrics](const pool::Job&, double wait) { metrics->observeQueueWait(wait); };
    s->queue_.on_dropped = [metrics](const pool::Job& job) {
      metrics->recordJob(tasks::taskKindName(job.spec()), pool::toString(job.snapshot().state));
    };
  }
  InferenceService* raw = s.get();
  pool::JobSource* source = &s->queue_;
  if (distributed) {
    SharedJobTableOptions to;
    to.poll_seconds = s->options_.cluster.poll_seconds;
    to.mirrors = s->options_.job_retention;
    to.result_memory_bytes = s->options_.result_memory_bytes;
    to.job_retention = s->options_.job_retention;
    to.result_budget_bytes = s->options_.cluster.result_budget_bytes;
    s->shared_jobs_ = std::make_unique<SharedJobTable>(*s->shared_queue_, *s->blobs_, to);
    if (metrics) {
      s->shared_jobs_->setCallbacks(
          [metrics](const pool::Job& job, const absl::StatusOr<tasks::TaskResult>&) {
            metrics->recordJob(tasks::taskKindName(job.spec()), pool::toString(job.snapshot().state));
          },
          [metrics](int64_t queued) { metrics->setQueueDepth(queued); });
    }
    if (s->options_.cluster.front_end_only) return s;  // a front end only: no pool
    cluster::ClusterRunnerOptions ro;
    for (const auto& m : s->models_->models()) ro.models.push_back(m->qualifiedName());
    s->cluster_runner_ = std::make_unique<cluster::ClusterRunner>(
        *s->shared_queue_, *s->blobs_, [raw](const std::string& id) { return raw->meshes_->mesh(id); }, ro);
    source = s->cluster_runner_.get();
  }
  s->startPool(*source);
  return s;
}

absl::Status InferenceService::openStores() {
  const bool distributed = !options_.cluster.database.empty();
  MeshStoreOptions mo;
  mo.directory = (std::filesystem::path(options_.data_directory) / "meshes").string();
  mo.memory_budget_bytes = options_.mesh_memory_bytes;
  mo.disk_budget_bytes = options_.mesh_store_bytes;
  mo.shared_index = mesh_index_.get();
  mo.blobs = blobs_.get();
  absl::StatusOr<std::unique_ptr<MeshStore>> store = MeshStore::open(mo);
  if (!store.ok()) return store.status();
  meshes_ = *std::move(store);
  cache::OperatorCacheOptions co;
  // Distributed: on the shared volume, so what one process computed every other reads.
  co.directory =
      (std::filesystem::path(distributed ? options_.cluster.blob_directory : options_.data_directory) / "operators")
          .string();
  co.memory_budget_bytes = options_.cache_memory_bytes;
  co.disk_budget_bytes = options_.cache_disk_bytes;
  if (distributed) {
    cluster::PostgresPool* db = database_.get();
    co.cross_process_lock = [db](const std::string& key, const std::function<bool()>& cancelled) {
      return cluster::acquireAdvisoryLock(*db, "operators/" + key, cancelled);
    };
    co.shared_index = operator_index_.get();  // cache_disk_bytes is the deployment's budget
  }
  cache_ = std::make_unique<cache::OperatorCache>(co);
  return absl::OkStatus();
}

void InferenceService::startPool(pool::JobSource& source) {
  pool::WorkerPoolOptions po;
  po.workers = options_.workers;
  po.thread_budget = options_.thread_budget;
  po.memory_budget_bytes = runner_->memoryBudgetBytes();
  po.held_bytes = geometry::scratchBytesRetained;
  pool_ = std::make_unique<pool::WorkerPool>(source, *runner_, po);
  pool_->on_start = [this](const pool::Job&) {
    if (metrics_) metrics_->setRunningJobs(pool_->running());
  };
  pool_->on_result = [this](const pool::Job& job, const absl::StatusOr<tasks::TaskResult>& result) {
    if (cluster_runner_) {
      // Counted before the result is published: a client that sees the job end sees it counted.
      if (metrics_ && result.ok()) {
        for (const auto& [stage, seconds] : result->operator_stages.seconds) {
          metrics_->observeOperatorStage(stage, seconds);
        }
      }
      cluster_runner_->complete(job, result);  // the job's mirrors end from the shared row
      return;
    }
    recordOutcome(job, result);
  };
  pool_->on_end = [this](const pool::Job&) {
    if (metrics_) metrics_->setRunningJobs(pool_->running());
  };
}

InferenceService::InferenceService(InferenceServiceOptions options, std::unique_ptr<tasks::ModelRegistry> models,
                                   ServiceMetrics* metrics)
    : options_(std::move(options)),
      upload_budget_(options_.upload_budget),
      models_(std::move(models)),
      metrics_(metrics),
      queue_(pool::JobQueueOptions{options_.queue_capacity}) {}

InferenceService::~InferenceService() {
  drain(std::chrono::milliseconds(0));
  // Threads still stuck in an abandoned job end with the process; joining them would never return.
  if (abandoned_ > 0 && pool_ && pool_->running() > 0) pool_.release();
}

absl::Status InferenceService::openCluster() {
  const ClusterOptions& c = options_.cluster;
  if (c.blob_directory.empty()) {
    return absl::InvalidArgumentError("the distributed mode (database) needs blob_directory, a shared volume");
  }
  database_ = std::make_unique<cluster::PostgresPool>(cluster::PostgresOptions{c.database});
  absl::StatusOr<int> schema = cluster::applyMigrations(*database_);
  if (!schema.ok()) return schema.status();
  absl::StatusOr<std::unique_ptr<cluster::VolumeBlobStore>> blobs =
      cluster::VolumeBlobStore::open({(std::filesystem::path(c.blob_directory) / "blobs").string()});
  if (!blobs.ok()) return blobs.status();
  blobs_ = *std::move(blobs);
  mesh_index_ = std::make_unique<cluster::SharedMeshIndex>(*database_);
  operator_index_ = std::make_unique<cluster::SharedOperatorIndex>(*database_);
  cluster::SharedJobQueueOptions qo;
  qo.capacity = options_.queue_capacity;
  qo.retry_delay_seconds = options_.retry_delay_seconds;
  qo.max_attempts = c.max_attempts;
  qo.lease_seconds = c.lease_seconds;
  shared_queue_ = std::make_unique<cluster::SharedJobQueue>(*database_, qo);
  return absl::OkStatus();
}

namespace {

// Pins a task's model to the one this front end resolved, so a runner runs that name (and the
// queue matches its version), whatever its own default is.
void pinModel(tasks::TaskSpec& spec, const std::string& name) {
  std::visit(
      [&](auto& t) {
        if constexpr (!std::is_same_v<std::decay_t<decltype(t)>, tasks::ComputeOperatorsTask>) t.model = name;
      },
      spec);
}

}  // namespace

absl::StatusOr<pool::JobPtr> InferenceService::submitShared(Submission sub) {
  cluster::SharedJobSpec shared;
  shared.id = newJobId();
  shared.kind = tasks::taskKindName(sub.spec);
  if (const std::shared_ptr<const tasks::ServedModel> m = runner_->modelOf(sub.spec)) {
    pinModel(sub.spec, m->card.name);
    shared.model = m->qualifiedName();
  }
  shared.spec = tasks::encodeTaskSpec(sub.spec);
  shared.priority = sub.priority;
  if (sub.deadline) {
    shared.timeout_seconds = std::chrono::duration<double>(*sub.deadline - pool::Clock::now()).count();
  }
  absl::StatusOr<pool::JobPtr> job = shared_jobs_->submit(std::move(sub.spec), shared);
  if (!job.ok() && absl::IsResourceExhausted(job.status())) {
    return runtime::withReason(job.status(), "QUEUE_FULL");
  }
  return job;
}

absl::StatusOr<UploadSession> InferenceService::newUpload() {
  absl::StatusOr<std::unique_ptr<UploadBudget::Ticket>> ticket = upload_budget_.open();
  if (!ticket.ok()) return ticket.status();
  return UploadSession(options_.upload, *std::move(ticket));
}

absl::StatusOr<MeshStore::PutResult> InferenceService::finishUpload(UploadSession& session,
                                                                    const geometry::CheckPoint& check_point) {
  if (metrics_) metrics_->addUploadedBytes(session.bytesReceived());
  const int64_t bytes = session.bytesReceived();
  uint64_t parse = 0;
  {
    std::lock_guard<std::mutex> lock(parses_mutex_);
    parse = next_parse_++;
    parses_[parse] = pool::Clock::now();
  }
  absl::StatusOr<geometry::LoadedMesh> loaded = session.finish([&]() -> absl::Status {
    {
      std::lock_guard<std::mutex> lock(parses_mutex_);
      parses_[parse] = pool::Clock::now();
    }
    return check_point ? check_point() : absl::OkStatus();
  });
  {
    std::lock_guard<std::mutex> lock(parses_mutex_);
    parses_.erase(parse);
  }
  if (!loaded.ok()) {
    absl::Status s = loaded.status();
    if (s.code() != absl::StatusCode::kInvalidArgument) return s;  // cancelled, deadline, budget
    return runtime::fieldOf(s) ? s : runtime::withField(s, "chunk");
  }
  absl::StatusOr<MeshStore::PutResult> put =
      meshes_->put(*loaded, session.spec().name, toString(session.spec().format), bytes);
  if (put.ok() && metrics_) metrics_->setMeshesStored(meshes_->size());
  return put;
}

absl::StatusOr<std::pair<std::vector<MeshRecord>, std::string>> InferenceService::listMeshes(
    int page_size, const std::string& token) const {
  const int size = page_size <= 0 || page_size > 1000 ? 1000 : page_size;
  int64_t start = 0;
  if (!token.empty() && (!absl::SimpleAtoi(token, &start) || start < 0)) {
    return runtime::invalidField("page_token",
                                 absl::StrCat(geometry::quoteInput(token, 80), " is not a page token from ListMeshes"));
  }
  std::vector<MeshRecord> all = meshes_->list();
  std::vector<MeshRecord> page;
  for (int64_t i = start; i < int64_t(all.size()) && int64_t(page.size()) < size; ++i) page.push_back(all[i]);
  const int64_t next = start + int64_t(page.size());
  return std::make_pair(std::move(page), next < int64_t(all.size()) ? std::to_string(next) : std::string());
}

absl::Status InferenceService::deleteMesh(const std::string& id) {
  absl::Status s = meshes_->remove(id);
  if (s.ok()) runner_->forgetMesh(id);  // its operators go with it
  if (metrics_) metrics_->setMeshesStored(meshes_->size());
  return s;
}

absl::Status InferenceService::resolve(tasks::MeshRef& ref, const char* field, const char* upload_field) {
  absl::StatusOr<std::shared_ptr<const geometry::SurfaceMesh>> m = meshes_->mesh(ref.id);
  if (!m.ok()) return runtime::withField(m.status(), field);
  ref.mesh = *m;
  if (!ref.upload_id.empty()) {
    if (absl::Status s = meshes_->uploadMap(ref.id, ref.upload_id).status(); !s.ok()) {
      return runtime::withField(s, upload_field);
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<UploadOrder> InferenceService::uploadOrder(const tasks::TaskSpec& spec) {
  UploadOrder order;
  auto load = [&](const tasks::MeshRef& ref, std::shared_ptr<const cache::UploadMap>& out) -> absl::Status {
    if (ref.upload_id.empty()) return absl::OkStatus();
    absl::StatusOr<std::shared_ptr<const cache::UploadMap>> map = meshes_->uploadMap(ref.id, ref.upload_id);
    if (!map.ok()) return map.status();
    out = *std::move(map);
    return absl::OkStatus();
  };
  if (const auto* c = std::get_if<tasks::CorrespondTask>(&spec)) {
    if (absl::Status s = load(c->source, order.source); !s.ok()) return s;
  }
  if (absl::Status s = load(tasks::primaryMesh(spec), order.rows); !s.ok()) return s;
  return order;
}

absl::StatusOr<pool::JobPtr> InferenceService::submit(Submission sub) {
  if (draining_) {
    return runtime::withRetryDelay(
        runtime::withReason(absl::UnavailableError("the server is draining and accepts no new work"), "DRAINING"),
        options_.retry_delay_seconds);
  }
  if (sub.priority < 0 || sub.priority > 9) {
    return runtime::invalidField("priority", absl::StrCat(sub.priority, " is outside [0, 9]"));
  }
  absl::Status resolved = std::visit(
      [&](auto& t) -> absl::Status {
        if constexpr (std::is_same_v<std::decay_t<decltype(t)>, tasks::CorrespondTask>) {
          if (absl::Status s = resolve(t.source, "source_mesh_id", "source_upload_id"); !s.ok()) return s;
          return resolve(t.target, "target_mesh_id", "target_upload_id");
        } else {
          return resolve(t.mesh, "mesh_id", "upload_id");
        }
      },
      sub.spec);
  if (!resolved.ok()) return resolved;
  if (absl::Status s = runner_->validate(sub.spec); !s.ok()) return s;  // with its field (status_details.h)
  if (sub.deadline && pool::Clock::now() >= *sub.deadline) {
    return absl::DeadlineExceededError("the request's deadline passed before it was queued");
  }
  if (shared_jobs_) return submitShared(std::move(sub));
  auto job = std::make_shared<pool::Job>(newJobId(), std::move(sub.spec), sub.priority, sub.deadline);
  if (absl::Status s = queue_.push(job); !s.ok()) {
    if (s.code() == absl::StatusCode::kResourceExhausted) {
      return runtime::withRetryDelay(runtime::withReason(s, "QUEUE_FULL"), options_.retry_delay_seconds);
    }
    return runtime::withRetryDelay(runtime::withReason(s, "DRAINING"), options_.retry_delay_seconds);
  }
  remember(job);
  return job;
}

void InferenceService::remember(const pool::JobPtr& job) {
  std::lock_guard<std::mutex> lock(jobs_mutex_);
  jobs_.emplace(job->id(), job);
  job_order_.emplace_back(++job_sequence_, job->id());
  // Forget the oldest finished jobs beyond the retention; unfinished ones are always kept.
  while (int64_t(job_order_.size()) > options_.job_retention) {
    auto it = jobs_.find(job_order_.front().second);
    if (it != jobs_.end() && !pool::isTerminal(it->second->snapshot().state)) break;
    if (it != jobs_.end()) jobs_.erase(it);
    job_order_.pop_front();
  }
}

void InferenceService::enforceResultBudget(int64_t incoming_bytes) {
  // The arriving result is kept; then newest first while the budget lasts.
  std::lock_guard<std::mutex> lock(jobs_mutex_);
  int64_t kept = incoming_bytes;
  for (auto it = job_order_.rbegin(); it != job_order_.rend(); ++it) {
    auto j = jobs_.find(it->second);
    if (j == jobs_.end()) continue;
    const pool::JobSnapshot s = j->second->snapshot();
    if (!s.result || s.arrays_released) continue;
    kept += s.result->arrayBytes();
    if (kept > options_.result_memory_bytes) kept -= j->second->releaseArrays();
  }
}

void InferenceService::recordOutcome(const pool::Job& job, const absl::StatusOr<tasks::TaskResult>& result) {
  enforceResultBudget(result.ok() ? result->arrayBytes() : 0);
  if (metrics_) metrics_->recordOutcome(job, result);
}

absl::StatusOr<pool::JobPtr> InferenceService::job(const std::string& id) const {
  if (shared_jobs_) return shared_jobs_->job(id);
  std::lock_guard<std::mutex> lock(jobs_mutex_);
  auto it = jobs_.find(id);
  if (it == jobs_.end()) {
    return runtime::withField(absl::NotFoundError(absl::StrCat("no job with id ", geometry::quoteInput(id, 80))),
                              "job_id");
  }
  return it->second;
}

absl::StatusOr<pool::JobPtr> InferenceService::cancel(const std::string& id) {
  if (shared_jobs_) return shared_jobs_->cancel(id);
  absl::StatusOr<pool::JobPtr> j = job(id);
  if (!j.ok()) return j;
  (*j)->cancel();
  // A queued job ends now; a running one at its next check point.
  if (queue_.remove(**j)) {
    (*j)->finish(absl::CancelledError("cancelled while queued"));
    if (metrics_) metrics_->recordJob(tasks::taskKindName((*j)->spec()), pool::toString((*j)->snapshot().state));
  }
  return j;
}

absl::StatusOr<std::pair<std::vector<pool::JobPtr>, std::string>> InferenceService::listJobs(
    int limit, std::optional<pool::JobState> state, const std::string& token) const {
  const int n = limit <= 0 || limit > 1000 ? 1000 : limit;
  if (shared_jobs_) return shared_jobs_->jobs(n, state, token);
  // The token is the submission sequence to continue below, as in the distributed mode.
  uint64_t below = 0;
  if (!token.empty() && (!absl::SimpleAtoi(token, &below) || below == 0)) {
    return runtime::invalidField("page_token", absl::StrCat("page token \"", token.substr(0, 40), "\" is not valid"));
  }
  std::lock_guard<std::mutex> lock(jobs_mutex_);
  std::pair<std::vector<pool::JobPtr>, std::string> out;
  uint64_t last = 0;  // sequence of the last job returned
  for (auto it = job_order_.rbegin(); it != job_order_.rend(); ++it) {
    if (below != 0 && it->first >= below) continue;
    auto j = jobs_.find(it->second);
    if (j == jobs_.end()) continue;
    if (state && j->second->snapshot().state != *state) continue;
    if (int(out.first.size()) == n) {
      out.second = std::to_string(last);  // there are more below it
      break;
    }
    out.first.push_back(j->second);
    last = it->first;
  }
  return out;
}

void InferenceService::drainRunner(std::chrono::milliseconds grace, std::chrono::milliseconds cancel_grace) {
  // Claim nothing more; let the held jobs finish for the grace, then hand the rest back to the
  // deployment's queue (no attempt counted) rather than cancelling them.
  cluster_runner_->close();
  const auto until = pool::Clock::now() + grace;
  while (pool::Clock::now() < until && pool_->running() > 0) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  cluster_runner_->handBack();
  const auto stop_by = pool::Clock::now() + cancel_grace;
  while (pool::Clock::now() < stop_by && pool_->running() > 0) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  drained_ = true;
  if (pool_->running() > 0) {
    abandoned_ = pool_->running();  // its lease runs out and the reaper of another process requeues it
    return;
  }
  pool_->join();
}

double InferenceService::longestStallSeconds() const {
  double longest = pool_ ? pool_->longestStallSeconds() : 0.0;
  const pool::Clock::time_point now = pool::Clock::now();
  std::lock_guard<std::mutex> lock(parses_mutex_);
  for (const auto& [id, last] : parses_) longest = std::max(longest, std::chrono::duration<double>(now - last).count());
  return longest;
}

void InferenceService::drain(std::chrono::milliseconds grace, std::chrono::milliseconds cancel_grace) {
  std::lock_guard<std::mutex> lock(drain_mutex_);
  if (drained_) return;
  draining_ = true;
  if (!pool_) {  // a front end only: its jobs are the deployment's and go on without it
    drained_ = true;
    return;
  }
  if (cluster_runner_) {
    drainRunner(grace, cancel_grace);
    return;
  }
  queue_.close(/*cancel_queued=*/false);
  const auto until = pool::Clock::now() + grace;
  while (pool::Clock::now() < until && (queue_.size() > 0 || pool_->running() > 0)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  // Out of time: cancel what is left; workers stop at their next check point.
  queue_.close(/*cancel_queued=*/true);
  {
    std::lock_guard<std::mutex> jl(jobs_mutex_);
    for (auto& [id, j] : jobs_) j->cancel();
  }
  const auto stop_by = pool::Clock::now() + cancel_grace;
  while (pool::Clock::now() < stop_by && pool_->running() > 0) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  drained_ = true;
  if (pool_->running() > 0) {
    abandoned_ = pool_->running();  // stuck past every check point: joining would never return
    return;
  }
  pool_->join();
}

}  // namespace meshattn::server
