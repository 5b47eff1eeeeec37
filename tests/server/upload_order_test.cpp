#include "server/upload_order.h"

#include <gtest/gtest.h>

#include <cmath>

namespace meshattn::server {
namespace {

std::shared_ptr<const cache::UploadMap> mapOf(std::vector<int64_t> vertex_map) {
  auto m = std::make_shared<cache::UploadMap>();
  m->vertex_map = std::move(vertex_map);
  return m;
}

tasks::TaskResult result() {
  tasks::TaskResult r;
  r.num_vertices = 3;
  r.arrays.push_back({"hks", 3, 2, {0, 1, 10, 11, 20, 21}, {}});
  r.arrays.push_back({"source_vertex", 3, 1, {}, {2, 0, 1}});
  r.arrays.push_back({"other", 2, 1, {5, 6}, {}});  // not per vertex: untouched
  return r;
}

TEST(UploadOrder, RowsFollowTheUploadWithDroppedAndWeldedVertices) {
  // Upload vertices: 0 -> row 2, 1 dropped, 2 -> row 0, 3 -> row 1, 4 welded into row 0.
  const tasks::TaskResult out = inUploadOrder(result(), {mapOf({2, -1, 0, 1, 0}), nullptr});
  const tasks::ResultArray& hks = out.arrays[0];
  EXPECT_EQ(hks.rows, 5);
  ASSERT_EQ(hks.values.size(), 10u);
  EXPECT_EQ(hks.values[0], 20);
  EXPECT_EQ(hks.values[1], 21);
  EXPECT_TRUE(std::isnan(hks.values[2]) && std::isnan(hks.values[3]));
  EXPECT_EQ(hks.values[4], 0);
  EXPECT_EQ(hks.values[6], 10);
  EXPECT_EQ(hks.values[8], hks.values[4]);
  EXPECT_EQ(out.arrays[1].indices, (std::vector<int64_t>{1, -1, 2, 0, 2}));  // rows moved, values kept
  EXPECT_EQ(out.arrays[2].values, (std::vector<float>{5, 6}));
}

TEST(UploadOrder, SourceIndicesBecomeTheSourceUploadsFirstVertex) {
  // Source upload: vertices 0, 1 welded to row 0; 2 -> row 2; 3 -> row 1.
  const tasks::TaskResult out = inUploadOrder(result(), {nullptr, mapOf({0, 0, 2, 1})});
  EXPECT_EQ(out.arrays[1].indices, (std::vector<int64_t>{2, 0, 3}));
  EXPECT_EQ(out.arrays[0].values, result().arrays[0].values);  // rows unchanged without a target upload
}

}  // namespace
}  // namespace meshattn::server
