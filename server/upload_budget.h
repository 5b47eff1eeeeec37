// UploadBudget: what all uploads in flight may hold together, so that many concurrent or slow
// uploads cannot exhaust the process: a bound on how many are open and on the bytes they buffer.
// Each open upload holds a Ticket; bytes are reserved as chunks arrive and released with the
// ticket. Refusals are RESOURCE_EXHAUSTED with a retry delay. Thread safe.
#pragma once

#include <cstdint>
#include <memory>
#include <mutex>

#include "absl/status/statusor.h"

namespace meshattn::server {

struct UploadBudgetOptions {
  int64_t max_open = 16;                          // uploads open at once
  int64_t max_buffered_bytes = int64_t{1} << 30;  // bytes all open uploads buffer together
  double retry_delay_seconds = 1.0;               // suggested to refused clients
};

class UploadBudget {
 public:
  explicit UploadBudget(UploadBudgetOptions options = {}) : options_(options) {}

  class Ticket {
   public:
    ~Ticket();
    Ticket(const Ticket&) = delete;
    Ticket& operator=(const Ticket&) = delete;
    // Reserves `bytes` more for this upload; RESOURCE_EXHAUSTED when the budget cannot hold them.
    absl::Status reserve(int64_t bytes);

   private:
    friend class UploadBudget;
    explicit Ticket(UploadBudget& budget) : budget_(budget) {}
    UploadBudget& budget_;
    int64_t bytes_ = 0;
  };

  // RESOURCE_EXHAUSTED (retry delay) when max_open uploads are open.
  absl::StatusOr<std::unique_ptr<Ticket>> open();

  int64_t openUploads() const;
  int64_t bufferedBytes() const;

 private:
  UploadBudgetOptions options_;
  mutable std::mutex mutex_;
  int64_t open_ = 0;
  int64_t bytes_ = 0;
};

}  // namespace meshattn::server
