#include "server/upload_budget.h"

#include "absl/strings/str_cat.h"
#include "worker/runtime/status_details.h"

namespace meshattn::server {

absl::StatusOr<std::unique_ptr<UploadBudget::Ticket>> UploadBudget::open() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (open_ >= options_.max_open) {
    return runtime::withRetryDelay(
        absl::ResourceExhaustedError(absl::StrCat(open_, " uploads are open, the limit of max_concurrent_uploads")),
        options_.retry_delay_seconds);
  }
  ++open_;
  return std::unique_ptr<Ticket>(new Ticket(*this));
}

absl::Status UploadBudget::Ticket::reserve(int64_t bytes) {
  std::lock_guard<std::mutex> lock(budget_.mutex_);
  if (budget_.bytes_ + bytes > budget_.options_.max_buffered_bytes) {
    return runtime::withRetryDelay(absl::ResourceExhaustedError(absl::StrCat(
                                       "uploads in flight hold ", budget_.bytes_, " bytes; another ", bytes,
                                       " would pass max_buffered_upload_bytes ", budget_.options_.max_buffered_bytes)),
                                   budget_.options_.retry_delay_seconds);
  }
  budget_.bytes_ += bytes;
  bytes_ += bytes;
  return absl::OkStatus();
}

UploadBudget::Ticket::~Ticket() {
  std::lock_guard<std::mutex> lock(budget_.mutex_);
  budget_.bytes_ -= bytes_;
  --budget_.open_;
}

int64_t UploadBudget::openUploads() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return open_;
}

int64_t UploadBudget::bufferedBytes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return bytes_;
}

}  // namespace meshattn::server
