#include "server/bearer_auth.h"

#include <openssl/crypto.h>

namespace meshattn::server {

BearerAuth::BearerAuth(std::vector<std::string> tokens) : tokens_(std::move(tokens)) {}

absl::Status BearerAuth::check(const std::multimap<grpc::string_ref, grpc::string_ref>& metadata) const {
  if (tokens_.empty()) return absl::OkStatus();
  auto it = metadata.find("authorization");
  if (it == metadata.end()) {
    return absl::UnauthenticatedError("missing \"authorization: Bearer <token>\" metadata");
  }
  return checkHeader(std::string_view(it->second.data(), it->second.size()));
}

absl::Status BearerAuth::checkHeader(std::string_view value) const {
  if (tokens_.empty()) return absl::OkStatus();
  if (value.empty()) return absl::UnauthenticatedError("missing \"authorization: Bearer <token>\"");
  constexpr std::string_view kPrefix = "Bearer ";
  if (value.compare(0, kPrefix.size(), kPrefix) != 0) {
    return absl::UnauthenticatedError("the authorization metadata is not a Bearer token");
  }
  const std::string_view token = value.substr(kPrefix.size());
  bool ok = false;
  for (const std::string& t : tokens_) {
    ok |= t.size() == token.size() && CRYPTO_memcmp(t.data(), token.data(), t.size()) == 0;
  }
  if (!ok) return absl::UnauthenticatedError("the bearer token is not valid");
  return absl::OkStatus();
}

}  // namespace meshattn::server
