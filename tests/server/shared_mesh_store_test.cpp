// The mesh store in the distributed mode: two stores on one PostgreSQL and one blob volume stand
// for two front ends (any front end answers for any mesh; deletion is seen everywhere; damage is
// DATA_LOSS; the budget is the deployment's).
#include <gtest/gtest.h>

#include <fstream>

#include "server/mesh_store.h"
#include "tests/postgres_fixture.h"
#include "tests/scratch_directory.h"
#include "tests/test_meshes.h"
#include "worker/cluster/blob_store.h"
#include "worker/cluster/schema_migrations.h"
#include "worker/cluster/shared_mesh_index.h"

namespace meshattn::server {
namespace {

geometry::LoadedMesh loaded(const geometry::SurfaceMesh& m) { return geometry::cleanMesh(m, {}); }

// One front end's view of the shared state.
struct FrontEnd {
  std::unique_ptr<cluster::PostgresPool> pool;
  std::unique_ptr<cluster::SharedMeshIndex> index;
  std::unique_ptr<cluster::VolumeBlobStore> blobs;
  std::unique_ptr<MeshStore> store;
};

class SharedMeshStoreTest : public testing::PostgresTest {
 protected:
  void SetUp() override {
    PostgresTest::SetUp();
    volume_ = testing::scratchDirectory("volume");
  }
  FrontEnd frontEnd(int64_t budget = 0) {
    FrontEnd f;
    f.pool = newPool();
    EXPECT_TRUE(cluster::applyMigrations(*f.pool).ok());
    f.index = std::make_unique<cluster::SharedMeshIndex>(*f.pool);
    f.blobs = *cluster::VolumeBlobStore::open({volume_, 0});  // no memory cache: every read is checked
    MeshStoreOptions o;
    o.shared_index = f.index.get();
    o.blobs = f.blobs.get();
    o.disk_budget_bytes = budget;
    f.store = *MeshStore::open(o);
    return f;
  }
  void wipe() { emptyTable("meshattn_meshes"); }

  std::string volume_;
};

TEST_F(SharedMeshStoreTest, AnyFrontEndAnswersForAnyMesh) {
  wipe();
  FrontEnd a = frontEnd(), b = frontEnd();
  for (const auto& [name, mesh, closed] : testing::testMeshes()) {
    auto put = a.store->put(loaded(mesh), name, "obj", 10);
    ASSERT_TRUE(put.ok()) << name << ": " << put.status();
    EXPECT_TRUE(put->created);
    auto record = b.store->record(put->record.id);
    ASSERT_TRUE(record.ok()) << record.status();
    EXPECT_EQ(record->name, name);
    EXPECT_EQ(record->num_faces, mesh.numFaces());
    auto back = b.store->mesh(put->record.id);
    ASSERT_TRUE(back.ok()) << back.status();
    EXPECT_EQ((*back)->V, mesh.V);  // bit for bit
    EXPECT_EQ((*back)->F, mesh.F);
    auto again = b.store->put(loaded(mesh), "another name", "ply", 20);  // idempotent across front ends
    ASSERT_TRUE(again.ok());
    EXPECT_FALSE(again->created);
    EXPECT_EQ(again->record.name, name);
  }
  EXPECT_EQ(b.store->size(), int64_t(testing::testMeshes().size()));
  EXPECT_EQ(b.store->list().size(), testing::testMeshes().size());
  EXPECT_EQ(b.store->list().front().name, testing::testMeshes().back().name);  // newest first
  EXPECT_GT(a.store->storedBytes(), 0);
  EXPECT_EQ(a.store->storedBytes(), b.store->storedBytes());
}

// An upload's maps written by one front end are read by another, and go with the mesh.
TEST_F(SharedMeshStoreTest, UploadMapsAreTheDeployments) {
  wipe();
  emptyTable("meshattn_uploads");
  FrontEnd a = frontEnd(), b = frontEnd();
  const geometry::SurfaceMesh& torus = testing::testMeshes()[0].mesh;
  auto put = a.store->put(loaded(torus), "torus", "obj", 10);
  ASSERT_TRUE(put.ok()) << put.status();
  absl::StatusOr<std::shared_ptr<const cache::UploadMap>> map = b.store->uploadMap(put->record.id, put->upload_id);
  ASSERT_TRUE(map.ok()) << map.status();
  EXPECT_EQ((*map)->vertex_map, put->upload.vertex_map);
  const std::string key = "upload/" + put->upload_id;
  ASSERT_TRUE(a.blobs->get(key).ok());
  ASSERT_TRUE(b.store->remove(put->record.id).ok());
  EXPECT_EQ(a.blobs->get(key).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(a.store->uploadMap(put->record.id, put->upload_id).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(SharedMeshStoreTest, DeletionOnOneFrontEndIsSeenByAll) {
  wipe();
  FrontEnd a = frontEnd(), b = frontEnd();
  const geometry::SurfaceMesh& torus = testing::testMeshes()[0].mesh;
  const std::string id = a.store->put(loaded(torus), "torus", "obj", 1)->record.id;
  ASSERT_TRUE(a.store->mesh(id).ok());  // now in a's memory
  ASSERT_TRUE(b.store->remove(id).ok());
  EXPECT_TRUE(absl::IsNotFound(a.store->record(id).status()));
  EXPECT_TRUE(absl::IsNotFound(a.store->mesh(id).status()));
  EXPECT_TRUE(absl::IsNotFound(a.store->remove(id)));
  EXPECT_EQ(a.store->size(), 0);
  auto again = a.store->put(loaded(torus), "torus", "obj", 1);  // the blob was removed: stored anew
  ASSERT_TRUE(again.ok());
  EXPECT_TRUE(again->created);
  EXPECT_TRUE(b.store->mesh(id).ok());
}

TEST_F(SharedMeshStoreTest, ADamagedBlobIsDataLossAndTheRecordStays) {
  wipe();
  FrontEnd a = frontEnd();
  const std::string id = a.store->put(loaded(testing::testMeshes()[0].mesh), "torus", "obj", 1)->record.id;
  auto entry = a.index->get(id);
  ASSERT_TRUE(entry.ok());
  {
    std::fstream f(a.blobs->pathFor(entry->blob), std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(40);
    f.put('\x7f');
  }
  FrontEnd b = frontEnd();  // nothing of the mesh in its memory
  auto damaged = b.store->mesh(id);
  ASSERT_TRUE(absl::IsDataLoss(damaged.status())) << damaged.status();
  EXPECT_NE(damaged.status().message().find(id), std::string::npos);
  EXPECT_TRUE(b.store->record(id).ok());  // nothing is deleted behind the operator's back
}

TEST_F(SharedMeshStoreTest, TheBudgetIsTheDeployments) {
  wipe();
  const auto& meshes = testing::testMeshes();
  FrontEnd probe = frontEnd();
  ASSERT_TRUE(probe.store->put(loaded(meshes[0].mesh), "first", "obj", 1).ok());
  const int64_t one = probe.store->storedBytes();
  FrontEnd a = frontEnd(one + 10), b = frontEnd(one + 10);
  auto refused = b.store->put(loaded(meshes[1].mesh), "second", "obj", 1);
  ASSERT_TRUE(absl::IsResourceExhausted(refused.status())) << refused.status();
  EXPECT_NE(refused.status().message().find("mesh_store_bytes"), std::string::npos);
  EXPECT_TRUE(a.store->put(loaded(meshes[0].mesh), "again", "obj", 1).ok());  // stored already: no new bytes
  ASSERT_TRUE(a.store->remove(MeshStore::meshId(meshes[0].mesh)).ok());
  EXPECT_TRUE(b.store->put(loaded(meshes[1].mesh), "second", "obj", 1).ok());
}

}  // namespace
}  // namespace meshattn::server
