// Checksummed files: magic | payload | SHA-256 of the magic and the payload. The one format of
// meshattn's files that must detect damage (stored meshes, operator cache entries, dataset caches,
// model packages): a truncated, overwritten or foreign file is DATA_LOSS, never read as data.
#pragma once

#include <string>
#include <string_view>

#include "absl/status/statusor.h"

namespace meshattn::cache {

// The sealed bytes of `payload`.
std::string sealChecksummed(std::string_view magic, std::string_view payload);
// The payload of sealed bytes (a view into them). DATA_LOSS: "<what> has a bad magic number",
// "<what> is truncated: N bytes", "<what> fails its checksum".
absl::StatusOr<std::string_view> unsealChecksummed(std::string_view bytes, std::string_view magic,
                                                   std::string_view what);

// Seals and writes atomically (worker/storage/atomic_file.h), creating the folder. `file_sha256`,
// when given, receives the hex SHA-256 of the whole file written.
absl::Status writeChecksummedFile(const std::string& path, std::string_view magic, std::string_view payload,
                                  std::string* file_sha256 = nullptr);
// Reads and unseals; NOT_FOUND for a missing file, DATA_LOSS naming the path for a damaged one.
// `file_sha256`, when given, receives the hex SHA-256 of the whole file read.
absl::StatusOr<std::string> readChecksummedFile(const std::string& path, std::string_view magic,
                                                std::string* file_sha256 = nullptr);

}  // namespace meshattn::cache
