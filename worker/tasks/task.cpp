#include "worker/tasks/task.h"

namespace meshattn::tasks {

const char* taskKindName(const TaskSpec& spec) {
  switch (spec.index()) {
    case 0:
      return "compute_operators";
    case 1:
      return "describe";
    case 2:
      return "deform";
    default:
      return "correspond";
  }
}

const MeshRef& primaryMesh(const TaskSpec& spec) {
  return std::visit(
      [](const auto& t) -> const MeshRef& {
        if constexpr (std::is_same_v<std::decay_t<decltype(t)>, CorrespondTask>) {
          return t.target;
        } else {
          return t.mesh;
        }
      },
      spec);
}

int64_t TaskResult::arrayBytes() const {
  int64_t bytes = 0;
  for (const ResultArray& a : arrays)
    bytes += int64_t(a.values.size() * sizeof(float) + a.indices.size() * sizeof(int64_t));
  return bytes;
}

}  // namespace meshattn::tasks
