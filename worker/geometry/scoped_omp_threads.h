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
    if (!active_) return;
    omp_set_num_threads(threads);
    ++depth();
  }
  ~ScopedOmpThreads() {
    if (!active_) return;
    omp_set_num_threads(previous_);
    --depth();
  }
  // Whether a scope on the calling thread holds the count now (the worker pool's thread share
  // then waits for it to end: pool::applyThreadShare).
  static bool active() { return depth() > 0; }
  ScopedOmpThreads(const ScopedOmpThreads&) = delete;
  ScopedOmpThreads& operator=(const ScopedOmpThreads&) = delete;

 private:
  static int& depth() {
    thread_local int scopes = 0;
    return scopes;
  }
  int previous_;
  bool active_;
};

}  // namespace meshattn::geometry
