// BearerAuth: optional token authentication ("authorization: Bearer <token>" metadata).
//
// Checked at the start of every meshattn RPC (health and reflection stay open for probes). Works
// with and without TLS, unlike an AuthMetadataProcessor, which gRPC only accepts on secure
// credentials. Tokens are compared in constant time.
#pragma once

#include <grpcpp/support/string_ref.h>

#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"

namespace meshattn::server {

class BearerAuth {
 public:
  // No tokens: authentication is off and every call is allowed.
  explicit BearerAuth(std::vector<std::string> tokens = {});
  bool enabled() const { return !tokens_.empty(); }
  // UNAUTHENTICATED naming what is missing or wrong.
  absl::Status check(const std::multimap<grpc::string_ref, grpc::string_ref>& metadata) const;
  // The same for the value of one authorization header (HTTP /metrics); empty: missing.
  absl::Status checkHeader(std::string_view value) const;

 private:
  std::vector<std::string> tokens_;
};

}  // namespace meshattn::server
