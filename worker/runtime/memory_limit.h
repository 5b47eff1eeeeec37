// The memory the process may use: the cgroup's limit when it runs under one (a container's
// memory limit; cgroup v2 memory.max, or v1 memory.limit_in_bytes), otherwise the machine's
// physical memory; under an address-space cap (RLIMIT_AS), at most what the cap leaves beside the
// process's mappings at the time of the call (call it once the models are loaded). The default memory budget of the
// service is a fraction of it, leaving room for what no estimate counts (code, LibTorch's pools, the allocator's
// slack).
#pragma once

#include <cstdint>
#include <string>

namespace meshattn::runtime {

// Bytes; the smaller of the cgroup limit (if any) and physical memory.
int64_t memoryLimitBytes();
// `fraction` of memoryLimitBytes().
int64_t defaultMemoryBudgetBytes(double fraction = 0.75);
// "3.2 GB" (powers of 1000, one decimal), for messages.
std::string formatBytes(int64_t bytes);

}  // namespace meshattn::runtime
