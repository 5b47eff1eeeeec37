// Process-wide setup that every meshattn executable does once, first thing in main():
// - one thread budget for OpenMP (its pool is started here), and so for OpenBLAS (OpenMP build) and CHOLMOD, which read
// it;
//   LibTorch's intra-op threads take the same budget;
// - glibc malloc tuning: large blocks come from the heap and stay there when freed, so the
//   eigensolver's and the networks' #V x b temporaries do not page-fault on every allocation (a
//   first touch of a 4 KiB page is a kernel fault; `meshattn-bench operators` reports the first
//   computation of a process beside the warm ones).
#pragma once

namespace meshattn::runtime {

struct ProcessOptions {
  int threads = 0;  // 0: the number of cores
  bool tune_malloc = true;
};

// Returns the thread budget it set.
int configureProcess(const ProcessOptions& options = {});

}  // namespace meshattn::runtime
