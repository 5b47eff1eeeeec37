// Content hashes: SHA-256 over byte ranges, for cache keys, mesh ids and file checksums.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <string_view>

namespace meshattn::cache {

using Digest = std::array<uint8_t, 32>;

// Incremental SHA-256 (OpenSSL).
class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;

  Sha256& update(const void* data, size_t size);
  Sha256& update(std::string_view bytes) { return update(bytes.data(), bytes.size()); }
  template <typename T>
  Sha256& updateValue(const T& value) {
    return update(&value, sizeof value);
  }
  Digest finish();

 private:
  void* context_;  // EVP_MD_CTX, not owned by anyone else
};

Digest sha256(std::string_view bytes);
std::string toHex(const Digest& digest);

}  // namespace meshattn::cache
