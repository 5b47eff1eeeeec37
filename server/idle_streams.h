// IdleStreams: cancels client-streaming calls whose client sends nothing for too long, so that an
// idle or very slow client cannot hold an upload (its buffer, its share of the upload budget)
// forever. A reactor registers its call when it starts reading, touches it on every message and
// forgets it before it finishes; one thread checks the registered calls every 100 ms and calls
// TryCancel on those idle past their timeout. Thread safe.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <map>
#include <mutex>
#include <thread>

namespace grpc {
class ServerContextBase;
}

namespace meshattn::server {

class IdleStreams {
 public:
  IdleStreams();
  ~IdleStreams();
  IdleStreams(const IdleStreams&) = delete;
  IdleStreams& operator=(const IdleStreams&) = delete;

  // `ctx` must stay valid until forget(key). A timeout <= 0 watches nothing.
  void watch(const void* key, grpc::ServerContextBase* ctx, double timeout_seconds);
  void touch(const void* key);
  void forget(const void* key);
  int64_t cancelled() const;  // calls cancelled for idleness so far

 private:
  using Clock = std::chrono::steady_clock;
  struct Entry {
    grpc::ServerContextBase* ctx;
    Clock::duration timeout;
    Clock::time_point last;
  };
  void loop();

  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::map<const void*, Entry> entries_;
  int64_t cancelled_ = 0;
  bool stop_ = false;
  std::thread thread_;
};

}  // namespace meshattn::server
