// Binary serialisation of an OperatorSet, for the on-disk cache.
//
// A checksummed file (checksummed_file.h) with the magic "MSHAOPS\0" whose payload is
// (little-endian, native doubles):
//   format version u32 | reserved u32 | key (32) | the operator set's fields in a fixed order,
//   sparse matrices as CSC arrays.
// `decodeOperatorSet` verifies magic, checksum, version and key before it trusts a byte, so a
// truncated or corrupt entry is reported (DATA_LOSS) and never returned.
#pragma once

#include <string>
#include <string_view>

#include "absl/status/statusor.h"
#include "worker/cache/content_hash.h"
#include "worker/geometry/operator_set.h"

namespace meshattn::cache {

inline constexpr uint32_t kOperatorFormatVersion = 2;

std::string encodeOperatorSet(const geometry::OperatorSet& ops, const Digest& key);
absl::StatusOr<geometry::OperatorSet> decodeOperatorSet(std::string_view bytes, const Digest& expected_key);

}  // namespace meshattn::cache
