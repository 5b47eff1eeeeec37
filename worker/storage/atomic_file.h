// Atomic files: the one way meshattn writes a file that readers or a restart may see.
//
// writeFileAtomically writes a sibling temporary with a name no other writer uses (pid, a process
// counter), fsyncs it, renames it over the target and fsyncs the folder, so a reader sees the old
// file or the new one, never a part, and after a crash or power loss the new file is complete or
// absent. The temporaries a killed process leaves behind are removed by sweepAtomicTemporaries.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "absl/status/status.h"

namespace meshattn::storage {

// PERMISSION_DENIED (unwritable or read-only folder), RESOURCE_EXHAUSTED (disk full or quota), or
// INTERNAL, each naming the path and the system's reason; the temporary is removed on failure.
absl::Status writeFileAtomically(const std::string& path, std::string_view bytes);

// The temporary name writeFileAtomically uses for `path` in this process: "<path>.tmp.<pid>.<n>".
std::string atomicTemporaryName(const std::string& path);
// Whether a file name is one of those temporaries.
bool isAtomicTemporary(std::string_view file_name);

// Removes from `directory` and its subfolders the temporaries whose writer is gone: its pid is not
// a live process here, or the file is older than `max_age_seconds` (a writer on another machine of
// a shared volume). Returns how many were removed.
int64_t sweepAtomicTemporaries(const std::string& directory, double max_age_seconds = 3600.0);

}  // namespace meshattn::storage
