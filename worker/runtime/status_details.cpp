#include "worker/runtime/status_details.h"

#include <string>

#include "absl/strings/numbers.h"

namespace meshattn::runtime {

namespace {
constexpr char kFieldUrl[] = "meshattn/field";
constexpr char kRetryUrl[] = "meshattn/retry_delay_seconds";
constexpr char kReasonUrl[] = "meshattn/reason";

std::optional<std::string> payload(const absl::Status& status, const char* url) {
  auto p = status.GetPayload(url);
  if (!p) return std::nullopt;
  return std::string(*p);
}
}  // namespace

absl::Status invalidField(std::string_view field, std::string_view message) {
  return withField(absl::InvalidArgumentError(std::string(field) + ": " + std::string(message)), field);
}

absl::Status withField(absl::Status status, std::string_view field) {
  status.SetPayload(kFieldUrl, absl::Cord(std::string(field)));
  return status;
}

absl::Status withRetryDelay(absl::Status status, double seconds) {
  status.SetPayload(kRetryUrl, absl::Cord(std::to_string(seconds)));
  return status;
}

absl::Status withReason(absl::Status status, std::string_view reason) {
  status.SetPayload(kReasonUrl, absl::Cord(std::string(reason)));
  return status;
}

std::optional<std::string> fieldOf(const absl::Status& status) { return payload(status, kFieldUrl); }
std::optional<std::string> reasonOf(const absl::Status& status) { return payload(status, kReasonUrl); }

std::optional<double> retryDelayOf(const absl::Status& status) {
  std::optional<std::string> p = payload(status, kRetryUrl);
  double v;
  if (!p || !absl::SimpleAtod(*p, &v)) return std::nullopt;
  return v;
}

}  // namespace meshattn::runtime
