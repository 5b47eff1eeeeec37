// Error details carried inside absl::Status, so plain classes (the task runner's validation, the
// service's admission) can say which field was wrong or when to retry without depending on gRPC.
// server/status_mapping.h turns them into the standard google.rpc.BadRequest / RetryInfo /
// ErrorInfo details of the gRPC status.
#pragma once

#include <optional>
#include <string>
#include <string_view>

#include "absl/status/status.h"

namespace meshattn::runtime {

// INVALID_ARGUMENT naming `field` (a request field path, e.g. "pose").
absl::Status invalidField(std::string_view field, std::string_view message);
// Adds a field to any status (keeps code and message).
absl::Status withField(absl::Status status, std::string_view field);
// Adds a retry delay (RESOURCE_EXHAUSTED, UNAVAILABLE).
absl::Status withRetryDelay(absl::Status status, double seconds);
// Adds a machine-readable reason ("QUEUE_FULL").
absl::Status withReason(absl::Status status, std::string_view reason);

std::optional<std::string> fieldOf(const absl::Status& status);
std::optional<double> retryDelayOf(const absl::Status& status);
std::optional<std::string> reasonOf(const absl::Status& status);

}  // namespace meshattn::runtime
