// ScopedOmpThreads: sets the OpenMP thread count of the calling thread for a scope and restores it.
// OpenBLAS's OpenMP build and CHOLMOD read that count at every call, so this is how one step runs
// its BLAS and LAPACK work on fewer threads than the budget (small dense problems, where a second
// thread costs more than it brings).
#pragma once

#include <omp.h>

namespace meshattn::geometry {

class ScopedOmpThreads {
 public:
  // threads <= 0 leaves the count unchanged.
  explicit ScopedOmpThreads(int threads) : previous_(omp_get_max_threads()), active_(threads > 0) {
    if (active_) omp_set_num_threads(threads);
  }
  ~ScopedOmpThreads() {
    if (active_) omp_set_num_threads(previous_);
  }
  ScopedOmpThreads(const ScopedOmpThreads&) = delete;
  ScopedOmpThreads& operator=(const ScopedOmpThreads&) = delete;

 private:
  int previous_;
  bool active_;
};

}  // namespace meshattn::geometry
