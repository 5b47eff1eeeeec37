#include "server/idle_streams.h"

#include <grpcpp/server_context.h>

namespace meshattn::server {

IdleStreams::IdleStreams() : thread_([this] { loop(); }) {}

IdleStreams::~IdleStreams() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  thread_.join();
}

void IdleStreams::watch(const void* key, grpc::ServerContextBase* ctx, double timeout_seconds) {
  if (!(timeout_seconds > 0)) return;
  const auto timeout = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(timeout_seconds));
  std::lock_guard<std::mutex> lock(mutex_);
  entries_[key] = Entry{ctx, timeout, Clock::now()};
}

void IdleStreams::touch(const void* key) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = entries_.find(key);
  if (it != entries_.end()) it->second.last = Clock::now();
}

void IdleStreams::forget(const void* key) {
  std::lock_guard<std::mutex> lock(mutex_);
  entries_.erase(key);
}

int64_t IdleStreams::cancelled() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return cancelled_;
}

void IdleStreams::loop() {
  std::unique_lock<std::mutex> lock(mutex_);
  while (!stop_) {
    wake_.wait_for(lock, std::chrono::milliseconds(100));
    const Clock::time_point now = Clock::now();
    for (auto it = entries_.begin(); it != entries_.end();) {
      if (now - it->second.last > it->second.timeout) {
        it->second.ctx->TryCancel();  // the reactor sees a failed read and finishes CANCELLED
        ++cancelled_;
        it = entries_.erase(it);
      } else {
        ++it;
      }
    }
  }
}

}  // namespace meshattn::server
