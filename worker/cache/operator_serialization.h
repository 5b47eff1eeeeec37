// Binary serialisation of an OperatorSet, for the on-disk cache.
//
// A checksummed file (checksummed_file.h) with the magic "MSHAOPS\0" whose payload is
// (little-endian, native doubles):
//   format version u32 | reserved u32 | key (32) | the operator set's fields in a fixed order,
//   sparse matrices as CSC arrays.
// `decodeOperatorSet` verifies magic, checksum, version and key before it trusts a byte, so a
// truncated or corrupt entry is reported (DATA_LOSS) and never returned.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "absl/status/statusor.h"
#include "worker/cache/content_hash.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::cache {

inline constexpr uint32_t kOperatorFormatVersion = 3;  // 3: one entry per operator tier

std::string encodeOperatorSet(const geometry::OperatorSet& ops, const Digest& key);

// The bytes at the start of an entry that say its format version, and the version they say
// (nullopt: too short or not an operator entry). Lets a cache drop entries of an older format
// without reading them whole.
inline constexpr size_t kOperatorEntryPrefixBytes = 12;
std::optional<uint32_t> operatorEntryVersion(std::string_view prefix);
absl::StatusOr<geometry::OperatorSet> decodeOperatorSet(std::string_view bytes, const Digest& expected_key);

}  // namespace meshattn::cache
