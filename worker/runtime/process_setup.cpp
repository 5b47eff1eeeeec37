#include "worker/runtime/process_setup.h"

#include <malloc.h>
#include <omp.h>

#include <algorithm>
#include <thread>

namespace meshattn::runtime {

int configureProcess(const ProcessOptions& options) {
  const int threads =
      options.threads > 0 ? options.threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  omp_set_num_threads(threads);
  // Start the OpenMP pool now rather than inside the first request's first operator.
#pragma omp parallel
  { [[maybe_unused]] volatile int thread = omp_get_thread_num(); }
  if (options.tune_malloc) {
    mallopt(M_MMAP_THRESHOLD, 256 << 20);  // blocks below 256 MiB from the heap
    mallopt(M_TRIM_THRESHOLD, 1 << 30);    // keep up to 1 GiB of freed heap for reuse
    mallopt(M_TOP_PAD, 64 << 20);          // grow the heap in 64 MiB steps
  }
  return threads;
}

}  // namespace meshattn::runtime
