#include "server/shared_job_table.h"

#include <iostream>

#include "absl/strings/str_cat.h"
#include "worker/geometry/mesh_parsers.h"
#include "worker/runtime/status_details.h"
#include "worker/tasks/task_codec.h"

namespace meshattn::server {

SharedJobTable::SharedJobTable(cluster::SharedJobQueue& queue, cluster::BlobStore& blobs, SharedJobTableOptions options)
    : queue_(queue), blobs_(blobs), options_(options), listener_(queue.database(), {cluster::kJobChannel}) {
  poller_ = std::thread([this] { pollLoop(); });
}

SharedJobTable::~SharedJobTable() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
    wake_.notify_all();
  }
  listener_.wakeAll();
  poller_.join();
}

absl::StatusOr<pool::JobPtr> SharedJobTable::submit(tasks::TaskSpec spec, const cluster::SharedJobSpec& shared) {
  absl::StatusOr<cluster::SharedJobRecord> r = queue_.submit(shared);
  if (!r.ok()) return r.status();
  return mirror(*r, std::move(spec));
}

pool::JobPtr SharedJobTable::mirror(const cluster::SharedJobRecord& record, std::optional<tasks::TaskSpec> spec) {
  pool::JobPtr job;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = mirrors_.find(record.spec.id);
    if (it != mirrors_.end()) {
      job = it->second.job;
    } else {
      if (!spec) {
        absl::StatusOr<tasks::TaskSpec> decoded = tasks::decodeTaskSpec(record.spec.spec);
        spec = decoded.ok() ? *std::move(decoded) : tasks::TaskSpec{};
      }
      job = std::make_shared<pool::Job>(record.spec.id, *std::move(spec), record.spec.priority, record.localDeadline());
      mirrors_[record.spec.id] = Mirror{job, 0};
      order_.push_back(record.spec.id);
      // Forget the oldest finished mirrors past the bound (the database keeps the jobs).
      while (int64_t(order_.size()) > options_.mirrors) {
        auto old = mirrors_.find(order_.front());
        if (old != mirrors_.end() && !pool::isTerminal(old->second.job->snapshot().state)) break;
        if (old != mirrors_.end()) {
          result_bytes_ -= old->second.result_bytes;
          mirrors_.erase(old);
        }
        order_.pop_front();
      }
      wake_.notify_all();
    }
  }
  apply(*job, record);
  return job;
}

void SharedJobTable::setCallbacks(Finished finished, std::function<void(int64_t queued)> backlog) {
  std::lock_guard<std::mutex> lock(mutex_);
  on_finished_ = std::move(finished);
  on_backlog_ = std::move(backlog);
}

void SharedJobTable::apply(pool::Job& job, const cluster::SharedJobRecord& r) {
  Finished on_finished;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    on_finished = on_finished_;
    auto it = mirrors_.find(r.spec.id);
    if (it != mirrors_.end()) {
      if (r.version <= it->second.version) return;
      it->second.version = r.version;
    }
  }
  if (pool::isTerminal(job.snapshot().state)) return;
  auto wall = [](double unix_seconds) {
    return unix_seconds <= 0 ? pool::WallClock::time_point{}
                             : pool::WallClock::time_point(std::chrono::duration_cast<pool::WallClock::duration>(
                                   std::chrono::duration<double>(unix_seconds)));
  };
  job.setRecordedTimes(wall(r.submitted_at), wall(r.started_at), wall(r.finished_at));
  if (r.state == pool::JobState::kRunning) {
    if (job.snapshot().state == pool::JobState::kQueued) job.markRunning();
    job.setProgress(r.stage, r.fraction);
    return;
  }
  if (!pool::isTerminal(r.state)) return;
  if (r.state != pool::JobState::kSucceeded) {
    job.finish(r.status);
    if (on_finished) on_finished(job, r.status);
    return;
  }
  absl::StatusOr<tasks::TaskResult> result = absl::DataLossError("the job's result is missing");
  if (!r.result_inline.empty()) {
    result = tasks::decodeTaskResult(r.result_inline);
  } else if (absl::StatusOr<std::shared_ptr<const std::string>> bytes = blobs_.get(r.result_blob); bytes.ok()) {
    result = tasks::decodeTaskResult(**bytes);
  } else {
    result = absl::DataLossError(absl::StrCat("the job's result is lost: ", bytes.status().message()));
  }
  if (job.snapshot().state == pool::JobState::kQueued) job.markRunning();
  const int64_t bytes = result.ok() ? result->arrayBytes() : 0;
  job.finish(result);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (auto it = mirrors_.find(r.spec.id); it != mirrors_.end()) {
      it->second.result_bytes = bytes;
      result_bytes_ += bytes;
      enforceResultBudgetLocked();
    }
  }
  if (on_finished) on_finished(job, result);
}

void SharedJobTable::enforceResultBudgetLocked() {
  for (auto it = order_.begin(); it != order_.end() && result_bytes_ > options_.result_memory_bytes;) {
    auto m = mirrors_.find(*it);
    if (m != mirrors_.end() && m->second.result_bytes > 0 && pool::isTerminal(m->second.job->snapshot().state)) {
      result_bytes_ -= m->second.result_bytes;
      mirrors_.erase(m);
      it = order_.erase(it);
    } else {
      ++it;
    }
  }
}

void SharedJobTable::prune() {
  absl::StatusOr<std::vector<std::string>> unused =
      queue_.pruneFinished(options_.job_retention, options_.result_budget_bytes);
  if (!unused.ok()) return;  // the next round tries again
  for (const std::string& key : *unused) {
    if (absl::Status s = blobs_.remove(key); !s.ok()) std::cerr << "meshattn front end: " << s << "\n";
  }
}

absl::StatusOr<pool::JobPtr> SharedJobTable::job(const std::string& id) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = mirrors_.find(id);
    if (it != mirrors_.end()) return it->second.job;
  }
  absl::StatusOr<cluster::SharedJobRecord> r = queue_.get(id);
  if (!r.ok()) {
    if (absl::IsNotFound(r.status())) {
      return runtime::withField(absl::NotFoundError(absl::StrCat("no job with id ", geometry::quoteInput(id, 80))),
                                "job_id");
    }
    return r.status();
  }
  return mirror(*r, std::nullopt);
}

absl::StatusOr<pool::JobPtr> SharedJobTable::cancel(const std::string& id) {
  absl::StatusOr<pool::JobPtr> j = job(id);
  if (!j.ok()) return j;
  absl::StatusOr<cluster::SharedJobRecord> r = queue_.cancel(id);
  if (!r.ok()) return r.status();
  (*j)->cancel();
  apply(**j, *r);  // a queued job ends now; a running one when its runner stops
  return j;
}

absl::StatusOr<std::pair<std::vector<pool::JobPtr>, std::string>> SharedJobTable::jobs(
    int limit, std::optional<pool::JobState> state, const std::string& token) {
  absl::StatusOr<std::pair<std::vector<cluster::SharedJobRecord>, std::string>> page = queue_.list(limit, token, state);
  if (!page.ok()) return page.status();
  std::pair<std::vector<pool::JobPtr>, std::string> out;
  for (const cluster::SharedJobRecord& r : page->first) out.first.push_back(mirror(r, std::nullopt));
  out.second = page->second;
  return out;
}

void SharedJobTable::pollLoop() {
  auto last_backlog = pool::Clock::now() - std::chrono::hours(1);
  auto last_prune = pool::Clock::now();
  std::unique_lock<std::mutex> lock(mutex_);
  while (!stopping_) {
    if (pool::Clock::now() - last_prune > std::chrono::duration<double>(options_.prune_seconds)) {
      last_prune = pool::Clock::now();
      lock.unlock();
      prune();
      lock.lock();
      continue;
    }
    if (on_backlog_ && pool::Clock::now() - last_backlog > std::chrono::seconds(1)) {
      last_backlog = pool::Clock::now();
      const std::function<void(int64_t)> report = on_backlog_;
      lock.unlock();
      if (absl::StatusOr<int64_t> queued = queue_.backlog(); queued.ok()) report(*queued);
      lock.lock();
      continue;
    }
    std::vector<std::pair<std::string, int64_t>> watched;
    std::map<std::string, pool::JobPtr> jobs;
    for (const auto& [id, m] : mirrors_) {
      if (pool::isTerminal(m.job->snapshot().state)) continue;
      watched.emplace_back(id, m.version);
      jobs[id] = m.job;
    }
    if (watched.empty()) {  // nothing to follow until a new mirror
      wake_.wait_for(lock, std::chrono::duration<double>(options_.poll_seconds));
      continue;
    }
    const uint64_t seen = listener_.count();  // before the read: a change after it wakes us
    lock.unlock();
    absl::StatusOr<std::vector<cluster::SharedJobRecord>> changed = queue_.changedSince(watched);
    if (changed.ok()) {
      for (const cluster::SharedJobRecord& r : *changed) apply(*jobs[r.spec.id], r);
    } else {
      std::cerr << "meshattn front end: cannot read job changes: " << changed.status() << "\n";
    }
    listener_.waitAfter(seen, options_.poll_seconds);
    lock.lock();
  }
}

}  // namespace meshattn::server
