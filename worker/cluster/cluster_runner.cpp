#include "worker/cluster/cluster_runner.h"

#include <unistd.h>

#include <chrono>
#include <iostream>
#include <random>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "worker/tasks/task_codec.h"

namespace meshattn::cluster {
namespace {

using Seconds = std::chrono::duration<double>;

// The status a finished local job reports to the queue: a cancellation after the deadline is the
// deadline's (Job::endState says which).
absl::Status outcomeOf(const pool::Job& job, const absl::Status& status) {
  if (absl::IsCancelled(status) && job.endState(status) == pool::JobState::kExpired) {
    return absl::DeadlineExceededError(status.message());
  }
  return status;
}

}  // namespace

std::string ClusterRunner::newRunnerId() {
  char host[256] = {0};
  if (::gethostname(host, sizeof host - 1) != 0) host[0] = 0;
  std::random_device rd;
  return absl::StrFormat("%s:%d:%08x", host, ::getpid(), rd());
}

ClusterRunner::ClusterRunner(SharedJobQueue& queue, BlobStore& blobs, MeshLoader meshes, ClusterRunnerOptions options)
    : queue_(queue),
      blobs_(blobs),
      meshes_(std::move(meshes)),
      options_(std::move(options)),
      listener_(queue.database(), {kQueueChannel}) {
  if (options_.runner_id.empty()) options_.runner_id = newRunnerId();
  if (options_.heartbeat_seconds <= 0) options_.heartbeat_seconds = queue_.options().lease_seconds / 3;
  heartbeat_ = std::thread([this] { heartbeatLoop(); });
}

ClusterRunner::~ClusterRunner() {
  close();
  {
    std::lock_guard<std::mutex> lock(mutex_);
    held_.clear();
  }
  if (heartbeat_.joinable()) heartbeat_.join();
}

void ClusterRunner::close() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    closed_ = true;
    wake_.notify_all();
  }
  listener_.wakeAll();
}

void ClusterRunner::handBack() {
  std::vector<pool::JobPtr> running;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    handing_back_ = true;
    for (auto& [id, h] : held_) running.push_back(h.job);
  }
  for (const pool::JobPtr& j : running) j->cancel();
}

int64_t ClusterRunner::held() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return int64_t(held_.size());
}

pool::JobPtr ClusterRunner::next() {
  while (true) {
    {
      std::unique_lock<std::mutex> lock(mutex_);
      if (closed_) return nullptr;
    }
    const uint64_t seen = listener_.count();  // before the claim: a submission after it wakes us
    absl::StatusOr<std::optional<SharedJobRecord>> claim = queue_.claim(options_.runner_id, options_.models);
    if (claim.ok() && claim->has_value()) {
      if (pool::JobPtr job = adopt(**claim)) return job;
      continue;
    }
    if (!claim.ok()) {
      std::cerr << "meshattn runner: cannot claim: " << claim.status() << "\n";
      std::unique_lock<std::mutex> lock(mutex_);
      wake_.wait_for(lock, Seconds(options_.idle_poll_seconds), [this] { return closed_; });
      continue;
    }
    // Idle: until a job becomes claimable, the bound passes, or close() (it wakes the listener).
    listener_.waitAfter(seen, options_.idle_poll_seconds);
  }
}

pool::JobPtr ClusterRunner::adopt(const SharedJobRecord& record) {
  ++claimed_;
  const std::string& id = record.spec.id;
  absl::StatusOr<tasks::TaskSpec> spec = tasks::decodeTaskSpec(record.spec.spec);
  absl::Status problem = spec.status();
  if (spec.ok()) {
    std::visit(
        [&](auto& t) {
          auto load = [&](tasks::MeshRef& ref) {
            if (!problem.ok()) return;
            absl::StatusOr<std::shared_ptr<const geometry::SurfaceMesh>> m = meshes_(ref.id);
            if (m.ok()) {
              ref.mesh = *m;
            } else {
              problem = absl::Status(m.status().code(), absl::StrCat("mesh ", ref.id, ": ", m.status().message()));
            }
          };
          if constexpr (std::is_same_v<std::decay_t<decltype(t)>, tasks::CorrespondTask>) {
            load(t.source);
            load(t.target);
          } else {
            load(t.mesh);
          }
        },
        *spec);
  }
  if (!problem.ok()) {
    if (absl::Status s = queue_.finish(id, options_.runner_id, problem, ""); !s.ok()) {
      std::cerr << "meshattn runner: cannot end job " << id << ": " << s << "\n";
    }
    return nullptr;
  }
  auto job = std::make_shared<pool::Job>(id, *std::move(spec), record.spec.priority, record.localDeadline());
  std::lock_guard<std::mutex> lock(mutex_);
  held_[id] = Held{job};
  return job;
}

void ClusterRunner::complete(const pool::Job& job, const absl::StatusOr<tasks::TaskResult>& result) {
  Held held;
  bool handing_back = false;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = held_.find(job.id());
    if (it == held_.end()) return;
    held = it->second;
    handing_back = handing_back_;
  }
  absl::Status status = outcomeOf(job, result.status());
  absl::Status reported;
  if (held.lease_lost) {
    reported = absl::OkStatus();  // another runner owns the job now; this result is dropped
  } else if (handing_back && absl::IsCancelled(status) && !held.cancelled_by_client) {
    reported = queue_.release(job.id(), options_.runner_id);
  } else {
    std::string key, encoded;
    int64_t result_bytes = 0;
    if (result.ok()) {
      encoded = tasks::encodeTaskResult(*result);
      result_bytes = static_cast<int64_t>(encoded.size());
      if (encoded.size() > SharedJobQueue::kInlineResultBytes) {  // small ones go in the job's row
        absl::StatusOr<std::string> stored = blobs_.put("result", encoded);
        encoded.clear();
        if (stored.ok()) {
          key = *stored;
        } else {
          status = absl::Status(stored.status().code(),
                                absl::StrCat("the result could not be stored: ", stored.status().message()));
        }
      }
    }
    reported = queue_.finish(job.id(), options_.runner_id, status, key, encoded, result_bytes);
  }
  if (!reported.ok()) std::cerr << "meshattn runner: job " << job.id() << ": " << reported << "\n";
  std::lock_guard<std::mutex> lock(mutex_);
  held_.erase(job.id());
}

void ClusterRunner::heartbeatLoop() {
  auto last_reap = pool::Clock::now() - std::chrono::hours(1);
  std::unique_lock<std::mutex> lock(mutex_);
  while (!(closed_ && held_.empty())) {
    wake_.wait_for(lock, Seconds(options_.heartbeat_seconds));
    std::vector<std::pair<std::string, pool::JobPtr>> jobs;
    for (auto& [id, h] : held_) jobs.emplace_back(id, h.job);
    lock.unlock();
    for (const auto& [id, job] : jobs) {
      const pool::JobSnapshot s = job->snapshot();
      if (pool::isTerminal(s.state)) continue;
      absl::StatusOr<SharedJobQueue::Heartbeat> beat = queue_.heartbeat(id, options_.runner_id, s.stage, s.fraction);
      if (!beat.ok()) continue;  // the database is away: the lease may run out, and the reaper decides
      if (beat->cancel_requested || beat->lease_lost) {
        {
          std::lock_guard<std::mutex> relock(mutex_);
          auto it = held_.find(id);
          if (it != held_.end()) {
            it->second.cancelled_by_client |= beat->cancel_requested;
            it->second.lease_lost |= beat->lease_lost;
          }
        }
        job->cancel();
      }
    }
    if (pool::Clock::now() - last_reap > Seconds(options_.reap_seconds)) {
      last_reap = pool::Clock::now();
      if (absl::StatusOr<int64_t> reaped = queue_.reapExpired(); reaped.ok() && *reaped > 0) {
        std::cerr << "meshattn runner: returned " << *reaped << " expired leases to the queue\n";
      }
    }
    lock.lock();
  }
}

}  // namespace meshattn::cluster
