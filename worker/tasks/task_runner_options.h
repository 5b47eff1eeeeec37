// TaskRunnerOptions: the limits and cache sizes of a TaskRunner, in a header of their own so the
// service's configuration can name them without pulling in LibTorch.
#pragma once

namespace meshattn::tasks {

struct TaskRunnerOptions {
  int mesh_tensor_entries = 16;  // meshes whose tensors stay prepared
  int max_eigenpairs = 512;      // upper limit on OperatorRequest::eigenpairs
  int max_hks_times = 256;
};

}  // namespace meshattn::tasks
