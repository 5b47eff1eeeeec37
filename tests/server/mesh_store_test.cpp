#include "server/mesh_store.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "tests/service_fixture.h"
#include "tests/test_meshes.h"

namespace meshattn::server {
namespace {

geometry::LoadedMesh loaded(const geometry::SurfaceMesh& m) { return geometry::cleanMesh(m, {}); }

TEST(MeshStore, IdsAreContentHashesAndPutIsIdempotent) {
  const std::string dir = testing::scratchDirectory("store");
  auto store = *MeshStore::open({dir});
  for (const auto& [name, mesh, closed] : testing::testMeshes()) {
    auto first = store->put(loaded(mesh), name, "obj", 10);
    ASSERT_TRUE(first.ok()) << name << ": " << first.status();
    EXPECT_TRUE(first->created);
    EXPECT_TRUE(MeshStore::checkId(first->record.id).ok());
    EXPECT_EQ(first->record.id, MeshStore::meshId(mesh));
    auto second = store->put(loaded(mesh), "other name", "ply", 20);
    ASSERT_TRUE(second.ok());
    EXPECT_FALSE(second->created);
    EXPECT_EQ(second->record.name, name);
    auto back = store->mesh(first->record.id);
    ASSERT_TRUE(back.ok());
    EXPECT_EQ((*back)->V, mesh.V);
    EXPECT_EQ((*back)->F, mesh.F);
  }
  EXPECT_EQ(store->size(), int64_t(testing::testMeshes().size()));
}

TEST(MeshStore, SurvivesReopeningAndDetectsCorruption) {
  const std::string dir = testing::scratchDirectory("store");
  const geometry::SurfaceMesh& torus = testing::testMeshes()[0].mesh;
  std::string id;
  {
    auto store = *MeshStore::open({dir});
    id = store->put(loaded(torus), "torus", "obj", 1)->record.id;
  }
  {
    auto store = *MeshStore::open({dir, /*memory_budget_bytes=*/0});
    auto r = store->record(id);
    ASSERT_TRUE(r.ok());
    EXPECT_EQ(r->name, "torus");
    EXPECT_EQ(r->report.genus, 1);
    EXPECT_EQ((*store->mesh(id))->V, torus.V);
  }
  // Flip one byte of the data file: the store reports DATA_LOSS and moves the entry to quarantine.
  const std::string path = dir + "/" + id + ".mesh";
  std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
  f.seekp(100);
  f.put('\x7f');
  f.close();
  auto store = *MeshStore::open({dir, 0});
  EXPECT_EQ(store->mesh(id).status().code(), absl::StatusCode::kDataLoss);
  EXPECT_EQ(store->record(id).status().code(), absl::StatusCode::kNotFound);
  EXPECT_FALSE(std::filesystem::exists(path));
  EXPECT_TRUE(std::filesystem::exists(dir + "/quarantine/" + id + ".mesh"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/quarantine/" + id + ".json"));
  EXPECT_EQ(store->quarantined(), 1);
}

TEST(MeshStore, RecordsThatDoNotLoadAreQuarantinedAndTemporariesSwept) {
  const std::string dir = testing::scratchDirectory("store-quarantine");
  const geometry::SurfaceMesh torus = testing::testMeshes()[0].mesh;
  std::string id;
  {
    auto store = *MeshStore::open({dir});
    id = store->put(loaded(torus), "torus", "obj", 1)->record.id;
  }
  {
    std::ofstream(dir + "/" + id + ".json") << "{ not json";
    std::ofstream(dir + "/x.mesh.tmp.999999999.0") << "left by a killed process";
  }
  auto store = *MeshStore::open({dir});
  EXPECT_EQ(store->size(), 0);
  EXPECT_EQ(store->quarantined(), 1);
  EXPECT_TRUE(std::filesystem::exists(dir + "/quarantine/" + id + ".json"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/quarantine/" + id + ".mesh"));
  EXPECT_FALSE(std::filesystem::exists(dir + "/x.mesh.tmp.999999999.0"));
}

TEST(MeshStore, ANewMeshPastTheDiskBudgetIsRefusedAndNothingStoredIsLost) {
  const std::string dir = testing::scratchDirectory("store-budget");
  const geometry::SurfaceMesh torus = testing::testMeshes()[0].mesh;
  geometry::SurfaceMesh bigger = torus;
  bigger.V *= 2.0;
  int64_t one = 0;
  std::string id;
  {
    auto store = *MeshStore::open({dir});
    id = store->put(loaded(torus), "torus", "obj", 1)->record.id;
    one = store->storedBytes();
    ASSERT_GT(one, 0);
  }
  MeshStoreOptions o{dir};
  o.disk_budget_bytes = one + one / 2;  // room for one entry: the stored one, counted at open
  auto store = *MeshStore::open(o);
  EXPECT_EQ(store->storedBytes(), one);
  const absl::Status full = store->put(loaded(bigger), "bigger", "obj", 1).status();
  EXPECT_EQ(full.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(full.message().find("mesh_store_bytes"), std::string::npos) << full;
  EXPECT_TRUE(store->record(id).ok());
  EXPECT_TRUE(store->put(loaded(torus), "again", "obj", 1).ok());  // an identical re-upload needs nothing
  ASSERT_TRUE(store->remove(id).ok());
  EXPECT_EQ(store->storedBytes(), 0);
  EXPECT_TRUE(store->put(loaded(bigger), "bigger", "obj", 1).ok());
}

TEST(MeshStore, RefusesMeshesWhoseAreaOverflows) {
  auto store = *MeshStore::open({testing::scratchDirectory("store-huge")});
  geometry::SurfaceMesh huge = testing::testMeshes()[0].mesh;
  huge.V *= 1e306;  // finite coordinates, but an area of about 1e612
  const absl::Status s = store->put(loaded(huge), "huge", "raw", 1).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("not finite"), std::string::npos) << s;
  EXPECT_EQ(store->size(), 0);
}

TEST(MeshStore, RefusesBadIdsAndUnusableMeshes) {
  auto store = *MeshStore::open({testing::scratchDirectory("store")});
  EXPECT_EQ(store->record("../../etc/passwd").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(store->record(std::string(64, 'f')).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store->remove(std::string(64, 'f')).code(), absl::StatusCode::kNotFound);
  geometry::SurfaceMesh nan = testing::testMeshes()[0].mesh;
  nan.V(5, 1) = std::nan("");
  const absl::Status s = store->put(loaded(nan), "nan", "obj", 1).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("vertex 5"), std::string::npos) << s;
  EXPECT_EQ(store->size(), 0);
}

// Each upload's maps are kept with its mesh under an upload id: two uploads of one surface share
// the mesh but not the maps; the maps survive reopening and go with the mesh.
TEST(MeshStore, KeepsEachUploadsMapsWithTheMesh) {
  const std::string dir = testing::scratchDirectory("store");
  const geometry::SurfaceMesh& torus = testing::testMeshes()[0].mesh;
  // The torus as arrays with an unreferenced vertex in front: a different map onto the same mesh.
  std::vector<double> positions = {9, 9, 9};
  for (int64_t v = 0; v < torus.numVertices(); ++v)
    for (int k = 0; k < 3; ++k) positions.push_back(torus.V(v, k));
  std::vector<int64_t> triangles;
  for (int64_t f = 0; f < torus.numFaces(); ++f)
    for (int k = 0; k < 3; ++k) triangles.push_back(torus.F(f, k) + 1);
  absl::StatusOr<geometry::LoadedMesh> shifted = geometry::meshFromArrays(positions, triangles);
  ASSERT_TRUE(shifted.ok());
  std::string id, plain_upload, shifted_upload;
  {
    auto store = *MeshStore::open({dir});
    auto a = store->put(loaded(torus), "torus", "obj", 10);
    auto b = store->put(*shifted, "torus+1", "raw", 10);
    ASSERT_TRUE(a.ok() && b.ok());
    id = a->record.id;
    EXPECT_EQ(b->record.id, id);
    EXPECT_FALSE(b->created);
    plain_upload = a->upload_id;
    shifted_upload = b->upload_id;
    EXPECT_NE(plain_upload, shifted_upload);
    EXPECT_EQ(b->upload.vertex_map[0], -1);
    EXPECT_EQ(b->upload.vertex_map[1], 0);
    // The same upload again names the same maps.
    EXPECT_EQ(store->put(*shifted, "again", "raw", 10)->upload_id, shifted_upload);
  }
  auto store = *MeshStore::open({dir});
  absl::StatusOr<std::shared_ptr<const cache::UploadMap>> map = store->uploadMap(id, shifted_upload);
  ASSERT_TRUE(map.ok()) << map.status();
  EXPECT_EQ((*map)->mesh_id, id);
  EXPECT_EQ((*map)->vertex_map, shifted->vertex_map);
  EXPECT_EQ((*map)->face_map, shifted->face_map);
  EXPECT_EQ((*map)->triangle_face, shifted->triangle_face);
  EXPECT_EQ(store->uploadMap(id, std::string(64, 'c')).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store->uploadMap(id, "nope").status().code(), absl::StatusCode::kInvalidArgument);
  // An upload of another mesh is not an upload of this one.
  auto other = store->put(loaded(testing::testMeshes()[1].mesh), "disk", "off", 10);
  ASSERT_TRUE(other.ok());
  EXPECT_EQ(store->uploadMap(id, other->upload_id).status().code(), absl::StatusCode::kNotFound);
  // A damaged map file is DATA_LOSS, not data.
  const std::string file = dir + "/" + id + ".uploads/" + shifted_upload + ".map";
  ASSERT_TRUE(std::filesystem::exists(file));
  {
    std::fstream f(file, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(100);
    f.put('\x7f');
  }
  EXPECT_EQ(store->uploadMap(id, shifted_upload).status().code(), absl::StatusCode::kDataLoss);
  ASSERT_TRUE(store->remove(id).ok());
  EXPECT_FALSE(std::filesystem::exists(dir + "/" + id + ".uploads"));
  EXPECT_EQ(store->uploadMap(id, plain_upload).status().code(), absl::StatusCode::kNotFound);
}

// The maps count against the disk budget: the same small surface uploaded with ever other
// unreferenced vertices is refused once the budget is spent, and what is stored stays.
TEST(MeshStore, UploadMapsCountAgainstTheDiskBudget) {
  const std::string dir = testing::scratchDirectory("store");
  const geometry::SurfaceMesh& torus = testing::testMeshes()[0].mesh;
  auto withUnused = [&](int unused) {
    std::vector<double> positions;
    for (int k = 0; k < unused; ++k) positions.insert(positions.end(), {9.0 + k, 9.0, 9.0});
    for (int64_t v = 0; v < torus.numVertices(); ++v)
      for (int c = 0; c < 3; ++c) positions.push_back(torus.V(v, c));
    std::vector<int64_t> triangles;
    for (int64_t f = 0; f < torus.numFaces(); ++f)
      for (int c = 0; c < 3; ++c) triangles.push_back(torus.F(f, c) + unused);
    return *geometry::meshFromArrays(positions, triangles);
  };
  int64_t first_bytes = 0;
  {
    auto probe = *MeshStore::open({dir + "_probe"});
    ASSERT_TRUE(probe->put(withUnused(1), "t", "raw", 0).ok());
    first_bytes = probe->storedBytes();
  }
  MeshStoreOptions o{dir};
  o.disk_budget_bytes = first_bytes + 500;  // the first upload and little more
  auto store = *MeshStore::open(o);
  auto a = store->put(withUnused(1), "t", "raw", 0);
  ASSERT_TRUE(a.ok()) << a.status();
  auto b = store->put(withUnused(2000), "t", "raw", 0);  // a map of 2,288 moved rows: 9 KB
  ASSERT_EQ(b.status().code(), absl::StatusCode::kResourceExhausted) << b.status();
  EXPECT_NE(std::string(b.status().message()).find("maps"), std::string::npos);
  EXPECT_TRUE(store->uploadMap(a->record.id, a->upload_id).ok());
  EXPECT_LE(store->storedBytes(), o.disk_budget_bytes);
}

TEST(MeshRecord, JsonRoundTrip) {
  MeshRecord r;
  r.id = std::string(64, 'a');
  r.name = "x";
  r.format = "ply";
  r.num_vertices = 3;
  r.report = geometry::validateMesh(testing::testMeshes()[1].mesh);
  r.created_at = std::chrono::system_clock::time_point(std::chrono::milliseconds(1234567));
  auto back = meshRecordFromJson(meshRecordToJson(r));
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(back->report.boundary_loops, r.report.boundary_loops);
  EXPECT_EQ(back->report.bounding_box.max, r.report.bounding_box.max);
  EXPECT_EQ(back->created_at, r.created_at);
  EXPECT_EQ(meshRecordFromJson("{").status().code(), absl::StatusCode::kDataLoss);
}

}  // namespace
}  // namespace meshattn::server
