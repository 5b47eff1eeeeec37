#include "worker/pool/job.h"

#include <vector>

#include "worker/pool/worker_pool.h"

namespace meshattn::pool {

const char* toString(JobState state) {
  switch (state) {
    case JobState::kQueued:
      return "queued";
    case JobState::kRunning:
      return "running";
    case JobState::kSucceeded:
      return "succeeded";
    case JobState::kFailed:
      return "failed";
    case JobState::kCancelled:
      return "cancelled";
    case JobState::kExpired:
      return "expired";
  }
  return "?";
}

Job::Job(std::string id, tasks::TaskSpec spec, int priority, std::optional<Clock::time_point> deadline)
    : id_(std::move(id)),
      spec_(std::move(spec)),
      priority_(priority),
      deadline_(deadline),
      submitted_(Clock::now()),
      submitted_wall_(WallClock::now()) {
  state_.submitted_at = submitted_wall_;
}

bool Job::cancel() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (isTerminal(state_.state)) return false;
    cancel_requested_ = true;
  }
  return true;
}

void Job::markRunning() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (isTerminal(state_.state)) return;
    started_ = Clock::now();
    beat();
    state_.state = JobState::kRunning;
    state_.stage = "started";
    state_.fraction = 0;
    if (!times_recorded_) {
      state_.started_at = WallClock::now();
      state_.queue_seconds = std::chrono::duration<double>(started_ - submitted_).count();
    }
    ++state_.version;
  }
  notify();
}

void Job::setProgress(std::string_view stage, double fraction) {
  beat();
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (isTerminal(state_.state)) return;
    state_.stage = std::string(stage);
    state_.fraction = fraction;
    ++state_.version;
  }
  notify();
}

JobState Job::endState(const absl::Status& s) const {
  if (s.ok()) return JobState::kSucceeded;
  if (s.code() == absl::StatusCode::kCancelled) {
    return deadlinePassed() && !cancel_requested_ ? JobState::kExpired : JobState::kCancelled;
  }
  return s.code() == absl::StatusCode::kDeadlineExceeded ? JobState::kExpired : JobState::kFailed;
}

void Job::finish(absl::StatusOr<tasks::TaskResult> result) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (isTerminal(state_.state)) return;
    const Clock::time_point now = Clock::now();
    if (state_.state == JobState::kQueued && !times_recorded_) {
      state_.queue_seconds = std::chrono::duration<double>(now - submitted_).count();
    }
    if (!times_recorded_) state_.finished_at = WallClock::now();
    if (result.ok()) {
      state_.state = JobState::kSucceeded;
      state_.stage = "done";
      state_.fraction = 1;
      state_.result = std::make_shared<const tasks::TaskResult>(*std::move(result));
    } else {
      absl::Status s = result.status();
      if (s.code() == absl::StatusCode::kCancelled && deadlinePassed(now) && !cancel_requested_) {
        s = absl::DeadlineExceededError("the job's deadline passed during " + state_.stage);
      }
      state_.status = s;
      state_.state = endState(s);
    }
    ++state_.version;
  }
  notify();
}

geometry::Progress Job::progress() {
  geometry::Progress p;
  p.report = [this](std::string_view stage, double fraction) { setProgress(stage, fraction); };
  p.is_cancelled = [this] {
    beat();
    applyThreadShare();  // a check point on the worker thread takes the job's current thread share
    return cancel_requested_.load() || deadlinePassed();
  };
  return p;
}

void Job::setRecordedTimes(WallClock::time_point submitted, WallClock::time_point started,
                           WallClock::time_point finished) {
  std::lock_guard<std::mutex> lock(mutex_);
  times_recorded_ = true;
  state_.submitted_at = submitted;
  if (started != WallClock::time_point{}) {
    state_.started_at = started;
    state_.queue_seconds = std::chrono::duration<double>(started - submitted).count();
  }
  if (finished != WallClock::time_point{}) state_.finished_at = finished;
}

JobSnapshot Job::snapshot() const {
  std::lock_guard<std::mutex> lock(mutex_);
  JobSnapshot s = state_;
  if (s.state == JobState::kQueued && !times_recorded_)
    s.queue_seconds = std::chrono::duration<double>(Clock::now() - submitted_).count();
  return s;
}

int64_t Job::releaseArrays() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (!state_.result || state_.arrays_released) return 0;
  const int64_t bytes = state_.result->arrayBytes();
  auto summary_only = std::make_shared<tasks::TaskResult>(*state_.result);
  summary_only->arrays.clear();
  state_.result = std::move(summary_only);
  state_.arrays_released = true;
  return bytes;
}

uint64_t Job::subscribe(std::function<void()> listener) {
  std::lock_guard<std::mutex> lock(listeners_mutex_);
  const uint64_t token = next_token_++;
  listeners_.emplace(token, std::move(listener));
  return token;
}

void Job::unsubscribe(uint64_t token) {
  std::lock_guard<std::mutex> lock(listeners_mutex_);
  listeners_.erase(token);
}

void Job::notify() {
  std::lock_guard<std::mutex> lock(listeners_mutex_);
  for (auto& [token, listener] : listeners_) listener();
}

}  // namespace meshattn::pool
