// TaskRunnerOptions: the limits and cache sizes of a TaskRunner, in a header of their own so the
// service's configuration can name them without pulling in LibTorch.
#pragma once

#include <cstdint>
#include <functional>

namespace meshattn::tasks {

struct TaskRunnerOptions {
  int mesh_tensor_entries = 16;  // meshes whose tensors stay prepared
  // Models run on one thread for meshes below this many vertices: their products are too small
  // for a second thread to win back what waking it costs at every parallel region.
  int64_t single_thread_below_vertices = 4096;
  int max_eigenpairs = 512;  // upper limit on OperatorRequest::eigenpairs
  int max_hks_times = 256;
  // What all running tasks may use together; a task whose estimated peak exceeds it is refused
  // (RESOURCE_EXHAUSTED), one that does not fit beside the running ones waits. 0: three quarters
  // of the cgroup limit or of physical memory (worker/runtime/memory_limit.h).
  int64_t memory_budget_bytes = 0;
  // Runs on the worker thread before each queued task, outside every check point: tests hold a
  // job in it to make a job that no cancellation reaches. Empty in production.
  std::function<void()> before_task;
};

}  // namespace meshattn::tasks
