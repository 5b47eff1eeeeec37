// Results in the caller's vertex order: the rows of a task's per-vertex arrays put in the order of
// the upload the request named (MeshStore::put's upload id) instead of the stored mesh's.
//
// Row v of an array in upload order is row vertex_map[v] of the stored array: vertices welded
// together share a value, and a vertex that was dropped (no face used it) gets NaN in float arrays
// and -1 in index arrays. For Correspond, "source_vertex" holds source vertices; with a source
// upload each becomes the first uploaded vertex of the source that was stored as it.
#pragma once

#include <memory>

#include "worker/cache/upload_map.h"
#include "worker/tasks/task.h"

namespace meshattn::server {

struct UploadOrder {
  std::shared_ptr<const cache::UploadMap> rows;    // the (target) mesh's upload: rows; null keeps them
  std::shared_ptr<const cache::UploadMap> source;  // Correspond's source upload: source_vertex values
  bool empty() const { return !rows && !source; }
};

// `result` with its arrays reordered. Arrays whose row count is not the mesh's vertex count
// (`result.num_vertices`) keep their rows.
tasks::TaskResult inUploadOrder(const tasks::TaskResult& result, const UploadOrder& order);

}  // namespace meshattn::server
