#include "server/upload_order.h"

#include <algorithm>
#include <limits>

namespace meshattn::server {

tasks::TaskResult inUploadOrder(const tasks::TaskResult& result, const UploadOrder& order) {
  tasks::TaskResult out = result;
  std::vector<int64_t> source_first;
  if (order.source) {
    int64_t stored = 0;
    for (int64_t row : order.source->vertex_map) stored = std::max(stored, row + 1);
    source_first = order.source->firstUploadedVertex(stored);
  }
  for (tasks::ResultArray& a : out.arrays) {
    if (order.source && a.name == "source_vertex") {
      for (int64_t& v : a.indices) v = v >= 0 && v < int64_t(source_first.size()) ? source_first[v] : -1;
    }
    if (!order.rows || a.rows != result.num_vertices) continue;
    const std::vector<int64_t>& map = order.rows->vertex_map;
    const size_t cols = size_t(a.columns), n = map.size();
    if (!a.values.empty()) {
      std::vector<float> values(n * cols, std::numeric_limits<float>::quiet_NaN());
      for (size_t v = 0; v < n; ++v) {
        if (map[v] >= 0 && map[v] < a.rows)
          std::copy_n(a.values.begin() + map[v] * cols, cols, values.begin() + v * cols);
      }
      a.values = std::move(values);
    }
    if (!a.indices.empty()) {
      std::vector<int64_t> indices(n * cols, -1);
      for (size_t v = 0; v < n; ++v) {
        if (map[v] >= 0 && map[v] < a.rows) {
          std::copy_n(a.indices.begin() + map[v] * cols, cols, indices.begin() + v * cols);
        }
      }
      a.indices = std::move(indices);
    }
    a.rows = int64_t(n);
  }
  return out;
}

}  // namespace meshattn::server
