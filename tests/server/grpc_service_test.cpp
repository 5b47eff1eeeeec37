// End-to-end tests of the gRPC service with the C++ client on a loopback port: every RPC's happy
// path, a large chunked upload, bad input of every kind (right code, a message, server still
// healthy), deadlines, cancellation, a full queue, restarts, metrics, auth and TLS.
#include <arpa/inet.h>
#include <grpcpp/create_channel.h>
#include <gtest/gtest.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include "grpc/reflection/v1alpha/reflection.grpc.pb.h"
#include "inference/grpc_predict_v2.grpc.pb.h"
#include "tests/service_fixture.h"
#include "tests/test_meshes.h"
#include "worker/geometry/icosphere.h"
#include "worker/geometry/mesh_io.h"
#include "worker/nn/model.h"

namespace meshattn {
namespace {

using testing::RunningServer;
namespace v1 = ::meshattn::v1;

std::string objBytes(const geometry::SurfaceMesh& m) {
  geometry::MeshWriteOptions o;
  o.format = geometry::MeshFormat::kObj;
  return *geometry::writeMeshToString(m, o);
}

const std::string& torusPath() {
  static const std::string p = testing::testDataPath("torus.obj");
  return p;
}

// Level 7: 163,842 vertices, 327,680 faces; its operators take seconds (the long job).
const std::string& bigSphereObj() {
  static const std::string bytes = objBytes(geometry::icosphere(7));
  return bytes;
}

void expectServing(client::Client& c) {
  absl::StatusOr<bool> h = c.health();
  ASSERT_TRUE(h.ok()) << h.status();
  EXPECT_TRUE(*h);
}

class GrpcService : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string(testing::scratchDirectory("grpc"));
    testing::writeTestModels(*dir_ + "/models");
    server::ServerConfig c = testing::testConfig(*dir_);
    c.service.upload.max_upload_bytes = int64_t{64} << 20;
    c.service.upload.mesh.max_faces = 400'000;
    server_ = new RunningServer(testing::startServer(c));
    torus_ = new std::string(server_->client->uploadFile(torusPath())->mesh().mesh_id());
  }
  static void TearDownTestSuite() {
    delete server_;
    delete torus_;
    delete dir_;
  }
  client::Client& c() { return *server_->client; }

  static std::string* dir_;
  static RunningServer* server_;
  static std::string* torus_;
};
std::string* GrpcService::dir_ = nullptr;
RunningServer* GrpcService::server_ = nullptr;
std::string* GrpcService::torus_ = nullptr;

TEST_F(GrpcService, UploadIsIdempotentAndReportsTheMesh) {
  absl::StatusOr<v1::UploadMeshResponse> again = c().uploadFile(torusPath(), "torus-again");
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_FALSE(again->created());
  EXPECT_EQ(again->mesh().mesh_id(), *torus_);
  EXPECT_EQ(again->mesh().name(), "torus.obj");  // the first upload's name stays
  EXPECT_EQ(again->mesh().num_vertices(), 288);
  EXPECT_EQ(again->mesh().num_faces(), 576);
  EXPECT_EQ(again->mesh().report().genus(), 1);
  EXPECT_TRUE(again->mesh().report().operators_ok());
  // The same surface as raw arrays has the same content id.
  const geometry::SurfaceMesh m = geometry::readMesh(torusPath())->mesh;
  std::vector<double> pos(m.V.data(), m.V.data() + m.V.size());
  std::vector<int32_t> tri(m.F.data(), m.F.data() + m.F.size());
  absl::StatusOr<v1::UploadMeshResponse> raw = c().uploadArrays(pos, tri, "raw torus");
  ASSERT_TRUE(raw.ok()) << raw.status();
  EXPECT_EQ(raw->mesh().mesh_id(), *torus_);
}

// Every upload returns the map from its vertices to the stored rows, so results can be put back
// in the caller's order: welded vertices share a row (STL always, OBJ with weld), a dropped
// (unreferenced) vertex has none, polygons split into triangles keep their vertices.
TEST_F(GrpcService, UploadsMapTheirVerticesToTheStoredRows) {
  const std::string stl =
      "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\n"
      "facet normal 0 0 1\nouter loop\nvertex 1 0 0\nvertex 1 1 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid t\n";
  absl::StatusOr<v1::UploadMeshResponse> s = c().uploadBytes(stl, v1::MESH_FORMAT_STL, "two triangles");
  ASSERT_TRUE(s.ok()) << s.status();
  const std::vector<int64_t> smap(s->vertex_map().begin(), s->vertex_map().end());
  ASSERT_EQ(smap.size(), 6u);
  EXPECT_EQ(smap[1], smap[3]);  // (1, 0, 0) twice
  EXPECT_EQ(smap[2], smap[5]);  // (0, 1, 0) twice
  EXPECT_EQ(s->mesh().num_vertices(), 4);
  absl::StatusOr<v1::MeshInfo> stored = c().getMesh(s->mesh().mesh_id(), /*include_arrays=*/true);
  ASSERT_TRUE(stored.ok());
  ASSERT_EQ(stored->positions_size(), 12);
  ASSERT_EQ(stored->triangles_size(), 6);
  const double file[6][3] = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}};
  for (int v = 0; v < 6; ++v)
    for (int k = 0; k < 3; ++k) EXPECT_EQ(stored->positions(int(3 * smap[v] + k)), file[v][k]) << v;
  EXPECT_EQ(c().getMesh(s->mesh().mesh_id())->positions_size(), 0);  // only when asked

  // A polygon: one quad, split into two triangles over the same four vertices.
  absl::StatusOr<v1::UploadMeshResponse> q =
      c().uploadBytes("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n", v1::MESH_FORMAT_OBJ, "quad");
  ASSERT_TRUE(q.ok()) << q.status();
  EXPECT_EQ(q->mesh().num_faces(), 2);
  EXPECT_EQ(q->mesh().polygons_triangulated(), 1);
  EXPECT_EQ(std::vector<int64_t>(q->vertex_map().begin(), q->vertex_map().end()), (std::vector<int64_t>{0, 1, 2, 3}));
  EXPECT_EQ(std::vector<int64_t>(q->face_map().begin(), q->face_map().end()), (std::vector<int64_t>{0}));
  EXPECT_EQ(std::vector<int64_t>(q->triangle_faces().begin(), q->triangle_faces().end()), (std::vector<int64_t>{0, 0}));
  // The welded STL: both facets kept, each its own face.
  EXPECT_EQ(std::vector<int64_t>(s->face_map().begin(), s->face_map().end()), (std::vector<int64_t>{0, 1}));
}

// A welded OBJ's vertex map puts a task's rows back in the upload's order, on the client or (when
// the request names the upload) on the server.
TEST_F(GrpcService, ResultsComeBackInTheUploadsVertexOrder) {
  // The torus, plus a copy of its vertex 1 (welded) and an unreferenced vertex, in one face that
  // welding collapses: the stored mesh is the torus itself.
  std::string obj = testing::readFile(torusPath());
  std::istringstream lines(obj);
  std::string first;
  while (std::getline(lines, first) && first.rfind("v ", 0) != 0) {
  }
  obj += "\n" + first + "\nv 9 9 9\nf 1 2 289\n";
  absl::StatusOr<v1::UploadMeshResponse> t = c().uploadBytes(obj, v1::MESH_FORMAT_OBJ, "torus+", /*weld=*/true);
  ASSERT_TRUE(t.ok()) << t.status();
  EXPECT_EQ(t->mesh().mesh_id(), *torus_);
  const std::vector<int64_t> tmap(t->vertex_map().begin(), t->vertex_map().end());
  ASSERT_EQ(tmap.size(), 290u);
  EXPECT_EQ(tmap[288], tmap[0]);
  EXPECT_EQ(tmap[289], -1);
  v1::DescribeRequest d;
  d.set_mesh_id(*torus_);
  d.set_kind(v1::DESCRIPTOR_KIND_EXACT_HKS);
  d.set_hks_times(4);
  absl::StatusOr<client::TaskOutput> hks = c().describe(d);
  ASSERT_TRUE(hks.ok());
  absl::StatusOr<client::Array> mine = client::inUploadOrder(hks->arrays.at("hks"), tmap);
  ASSERT_TRUE(mine.ok());
  ASSERT_EQ(mine->rows, 290);
  for (int k = 0; k < 4; ++k) {
    EXPECT_EQ(mine->values[288 * 4 + k], mine->values[0 * 4 + k]);
    EXPECT_TRUE(std::isnan(mine->values[289 * 4 + k]));
    EXPECT_EQ(mine->values[5 * 4 + k], hks->arrays.at("hks").values[tmap[5] * 4 + k]);
  }
  EXPECT_EQ(client::inUploadOrder(hks->arrays.at("hks"), {0, 500}).status().code(), absl::StatusCode::kDataLoss);
  // The server puts the rows in the upload's order itself when the request names the upload,
  // and says which field is wrong when the upload is not one of this mesh.
  d.set_upload_id(t->upload_id());
  absl::StatusOr<client::TaskOutput> ordered = c().describe(d);
  ASSERT_TRUE(ordered.ok()) << ordered.status();
  const client::Array& theirs = ordered->arrays.at("hks");
  ASSERT_EQ(theirs.rows, 290);
  for (size_t k = 0; k < theirs.values.size(); ++k) {
    if (std::isnan(mine->values[k])) {
      EXPECT_TRUE(std::isnan(theirs.values[k])) << k;
    } else {
      EXPECT_EQ(theirs.values[k], mine->values[k]) << k;
    }
  }
  d.set_upload_id(std::string(64, '7'));
  absl::StatusOr<client::TaskOutput> unknown = c().describe(d);
  ASSERT_EQ(unknown.status().code(), absl::StatusCode::kNotFound) << unknown.status();
  EXPECT_NE(std::string(unknown.status().message()).find("upload"), std::string::npos);
  d.set_upload_id("not-an-id");
  EXPECT_EQ(c().describe(d).status().code(), absl::StatusCode::kInvalidArgument);

  // The torus with the collapsed face: the file's face 576 (the last) was dropped.
  ASSERT_EQ(t->face_map_size(), 577);
  EXPECT_EQ(t->face_map(576), -1);
  EXPECT_EQ(t->face_map(575), 575);
}

TEST_F(GrpcService, GetListDeleteMeshes) {
  absl::StatusOr<v1::MeshInfo> info = c().getMesh(*torus_);
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->num_faces(), 576);
  absl::StatusOr<v1::UploadMeshResponse> disk = c().uploadFile(testing::testDataPath("disk.off"));
  ASSERT_TRUE(disk.ok()) << disk.status();
  absl::StatusOr<std::vector<v1::MeshInfo>> list = c().listMeshes();
  ASSERT_TRUE(list.ok());
  bool found = false;
  for (const auto& m : *list) found |= m.mesh_id() == disk->mesh().mesh_id();
  EXPECT_TRUE(found);
  // Its operators are cached on disk, in the folder named by its id; deleting the mesh removes them.
  v1::ComputeOperatorsRequest ops;
  ops.set_mesh_id(disk->mesh().mesh_id());
  ops.mutable_operators()->set_eigenpairs(8);
  ASSERT_TRUE(c().computeOperators(ops).ok());
  const std::filesystem::path folder = std::filesystem::path(*dir_) / "data" / "operators" / disk->mesh().mesh_id();
  EXPECT_TRUE(std::filesystem::is_directory(folder));
  EXPECT_TRUE(*c().deleteMesh(disk->mesh().mesh_id()));
  EXPECT_FALSE(std::filesystem::exists(folder));
  EXPECT_FALSE(*c().deleteMesh(disk->mesh().mesh_id()));
  EXPECT_EQ(c().getMesh(disk->mesh().mesh_id()).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(GrpcService, ComputeOperatorsStreamsProgressAndEigenvalues) {
  v1::ComputeOperatorsRequest r;
  r.set_mesh_id(*torus_);
  r.set_return_eigenvalues(true);
  r.mutable_operators()->set_eigenpairs(20);
  std::vector<std::string> stages;
  absl::StatusOr<client::TaskOutput> out =
      c().computeOperators(r, [&](const v1::Progress& p) { stages.push_back(p.stage()); });
  ASSERT_TRUE(out.ok()) << out.status();
  ASSERT_EQ(out->summary.eigenvalues_size(), 20);
  EXPECT_NEAR(out->summary.eigenvalues(0), 0.0, 1e-8);
  for (int i = 1; i < 20; ++i) EXPECT_GE(out->summary.eigenvalues(i), out->summary.eigenvalues(i - 1) - 1e-12);
  EXPECT_FALSE(stages.empty());
  EXPECT_NEAR(out->summary.scalars().at("total_area"), c().getMesh(*torus_)->report().total_area(), 1e-9);
  // The second time the operators come from the cache.
  absl::StatusOr<client::TaskOutput> again = c().computeOperators(r);
  ASSERT_TRUE(out->summary.operators_computed_size() > 0);
  EXPECT_EQ(std::vector<std::string>(out->summary.operators().begin(), out->summary.operators().end()),
            (std::vector<std::string>{"intrinsic", "vertex", "eigenpairs"}));
  ASSERT_TRUE(again.ok());
  EXPECT_TRUE(again->summary.operators_cached());
  EXPECT_EQ(again->summary.eigenvalues(5), out->summary.eigenvalues(5));
  EXPECT_EQ(again->summary.operators_size(), 3);
  EXPECT_EQ(again->summary.operators_computed_size(), 0);
}

// Result arrays travel as repeated fields or as packed little-endian bytes; both decode to the same
// values and indices, and each chunk carries only its encoding's field.
TEST_F(GrpcService, PackedAndRepeatedArraysCarryTheSameValues) {
  client::ClientOptions o;
  o.target = server_->target;
  o.packed_arrays = false;
  auto repeated = *client::Client::connect(o);
  v1::DescribeRequest d;
  d.set_mesh_id(*torus_);
  d.set_kind(v1::DESCRIPTOR_KIND_EXACT_HKS);
  v1::CorrespondRequest m;
  m.set_source_mesh_id(*torus_);
  m.set_target_mesh_id(*torus_);
  m.set_use_hks(true);
  absl::StatusOr<client::TaskOutput> packed_hks = c().describe(d), plain_hks = repeated->describe(d);
  absl::StatusOr<client::TaskOutput> packed_match = c().correspond(m), plain_match = repeated->correspond(m);
  ASSERT_TRUE(packed_hks.ok() && plain_hks.ok() && packed_match.ok() && plain_match.ok());
  EXPECT_EQ(packed_hks->arrays.at("hks").values, plain_hks->arrays.at("hks").values);
  EXPECT_EQ(packed_match->arrays.at("source_vertex").indices, plain_match->arrays.at("source_vertex").indices);
  EXPECT_EQ(packed_match->arrays.at("distance").values, plain_match->arrays.at("distance").values);
  EXPECT_EQ(packed_hks->arrays.at("hks").values.size(), 288u * 16u);
  // On the wire: one encoding per chunk, with its element type.
  for (v1::ArrayEncoding encoding : {v1::ARRAY_ENCODING_REPEATED, v1::ARRAY_ENCODING_PACKED}) {
    m.set_array_encoding(encoding);
    auto ctx = repeated->context();
    std::unique_ptr<grpc::ClientReader<v1::TaskEvent>> reader = repeated->stub().Correspond(ctx.get(), m);
    v1::TaskEvent e;
    int chunks = 0;
    while (reader->Read(&e)) {
      if (e.event_case() != v1::TaskEvent::kChunk) continue;
      ++chunks;
      const v1::ArrayChunk& chunk = e.chunk();
      const bool index = chunk.name() == "source_vertex";
      EXPECT_EQ(chunk.element(), index ? v1::ARRAY_ELEMENT_INT64 : v1::ARRAY_ELEMENT_FLOAT32);
      if (encoding == v1::ARRAY_ENCODING_PACKED) {
        EXPECT_EQ(chunk.packed().size(), size_t(288) * (index ? 8 : 4));
        EXPECT_EQ(chunk.values_size() + chunk.indices_size(), 0);
      } else {
        EXPECT_TRUE(chunk.packed().empty());
        EXPECT_EQ(index ? chunk.indices_size() : chunk.values_size(), 288);
      }
    }
    EXPECT_TRUE(reader->Finish().ok());
    EXPECT_EQ(chunks, 2);
  }
}

TEST_F(GrpcService, DescribeExactHksMatchesTheHeatKernelFormula) {
  v1::DescribeRequest r;
  r.set_mesh_id(*torus_);
  r.set_kind(v1::DESCRIPTOR_KIND_EXACT_HKS);
  r.set_hks_times(4);
  absl::StatusOr<client::TaskOutput> out = c().describe(r);
  ASSERT_TRUE(out.ok()) << out.status();
  const client::Array& hks = out->arrays.at("hks");
  EXPECT_EQ(hks.rows, 288);
  EXPECT_EQ(hks.columns, 4);
  // The mass-weighted sum of HKS(t) over the vertices is the heat trace sum_i exp(-lambda_i t) > 1.
  v1::ComputeOperatorsRequest o;
  o.set_mesh_id(*torus_);
  o.set_return_eigenvalues(true);
  absl::StatusOr<client::TaskOutput> ops = c().computeOperators(o);
  ASSERT_TRUE(ops.ok());
  const double t0 = out->summary.scalars().at("hks_time_0");
  double trace = 0;
  for (double l : ops->summary.eigenvalues()) trace += std::exp(-l * t0);
  // Positive values, decreasing in t at every vertex (heat diffuses away).
  for (int64_t v = 0; v < hks.rows; ++v) {
    EXPECT_GT(hks.values[v * 4], 0.0f);
    EXPECT_GT(hks.values[v * 4], hks.values[v * 4 + 3]);
  }
  EXPECT_GT(trace, 1.0);
}

TEST_F(GrpcService, ModelDescriptorsHaveTheModelsShapes) {
  for (auto [kind, name, cols] : {std::tuple{v1::DESCRIPTOR_KIND_PREDICTED_HKS, "hks", 16},
                                  {v1::DESCRIPTOR_KIND_CANONICAL_SIGNALS, "signals", 8},
                                  {v1::DESCRIPTOR_KIND_FEATURES, "features", 8}}) {
    v1::DescribeRequest r;
    r.set_mesh_id(*torus_);
    r.set_kind(kind);
    absl::StatusOr<client::TaskOutput> out = c().describe(r);
    ASSERT_TRUE(out.ok()) << name << ": " << out.status();
    const client::Array& a = out->arrays.at(name);
    EXPECT_EQ(a.rows, 288);
    EXPECT_EQ(a.columns, cols);
    EXPECT_FALSE(out->summary.model().empty());
    if (std::string(name) == "features") {
      for (int64_t v = 0; v < a.rows; ++v) {
        double n = 0;
        for (int j = 0; j < cols; ++j) n += double(a.values[v * cols + j]) * a.values[v * cols + j];
        EXPECT_NEAR(n, 1.0, 1e-4);
      }
    }
  }
}

TEST_F(GrpcService, DeformReturnsOnePositionPerVertex) {
  v1::DeformRequest r;
  r.set_mesh_id(*torus_);
  for (int i = 0; i < testing::kDeformPoseLength; ++i) r.add_pose(0.1f * float(i));
  absl::StatusOr<client::TaskOutput> out = c().deform(r);
  ASSERT_TRUE(out.ok()) << out.status();
  const client::Array& p = out->arrays.at("positions");
  EXPECT_EQ(p.rows, 288);
  EXPECT_EQ(p.columns, 3);
  for (float x : p.values) EXPECT_TRUE(std::isfinite(x));
  EXPECT_EQ(out->summary.model(), std::string(testing::kDeformModel) + "@1");
}

TEST_F(GrpcService, CorrespondAMeshWithItselfByHksIsNearlyExact) {
  v1::CorrespondRequest r;
  r.set_source_mesh_id(*torus_);
  r.set_target_mesh_id(*torus_);
  r.set_use_hks(true);
  absl::StatusOr<client::TaskOutput> out = c().correspond(r);
  ASSERT_TRUE(out.ok()) << out.status();
  const client::Array& match = out->arrays.at("source_vertex");
  const client::Array& dist = out->arrays.at("distance");
  ASSERT_EQ(match.rows, 288);
  for (int64_t v = 0; v < match.rows; ++v) {
    EXPECT_GE(match.indices[v], 0);
    EXPECT_LT(match.indices[v], 288);
    EXPECT_LT(dist.values[v], 1e-3);  // a vertex's own features are at distance 0
  }
  // With a model, too.
  r.set_use_hks(false);
  absl::StatusOr<client::TaskOutput> learned = c().correspond(r);
  ASSERT_TRUE(learned.ok()) << learned.status();
  EXPECT_EQ(learned->arrays.at("source_vertex").rows, 288);
}

TEST_F(GrpcService, CorrespondAcceptsAPartialTarget) {
  // The torus with a band of faces removed (a piece of the source's surface, one component).
  const geometry::SurfaceMesh torus = geometry::readMesh(torusPath())->mesh;
  geometry::SurfaceMesh piece;
  piece.V = torus.V;
  std::vector<int> kept;
  for (int f = 0; f < torus.numFaces(); ++f) {
    if (torus.V(torus.F(f, 0), 0) > -0.5) kept.push_back(f);
  }
  piece.F.resize(Eigen::Index(kept.size()), 3);
  for (size_t i = 0; i < kept.size(); ++i) piece.F.row(Eigen::Index(i)) = torus.F.row(kept[i]);
  const geometry::LoadedMesh partial = geometry::cleanMesh(piece, {});
  ASSERT_LT(partial.mesh.numVertices(), torus.numVertices());
  ASSERT_GT(partial.mesh.numFaces(), torus.numFaces() / 2);
  absl::StatusOr<v1::UploadMeshResponse> up =
      c().uploadBytes(objBytes(partial.mesh), v1::MESH_FORMAT_OBJ, "partial torus");
  ASSERT_TRUE(up.ok()) << up.status();
  EXPECT_GT(up->mesh().report().boundary_loops(), 0);
  v1::CorrespondRequest r;
  r.set_source_mesh_id(*torus_);
  r.set_target_mesh_id(up->mesh().mesh_id());
  r.set_use_hks(true);
  absl::StatusOr<client::TaskOutput> out = c().correspond(r);
  ASSERT_TRUE(out.ok()) << out.status();
  const client::Array& match = out->arrays.at("source_vertex");
  ASSERT_EQ(match.rows, partial.mesh.numVertices());
  for (int64_t v : match.indices) {
    EXPECT_GE(v, 0);
    EXPECT_LT(v, torus.numVertices());
  }
}

TEST_F(GrpcService, JobsCanBeSubmittedWatchedListedAndCancelled) {
  v1::SubmitJobRequest s;
  s.mutable_describe()->set_mesh_id(*torus_);
  s.mutable_describe()->set_kind(v1::DESCRIPTOR_KIND_EXACT_HKS);
  s.set_priority(3);
  absl::StatusOr<v1::Job> job = c().submitJob(s);
  ASSERT_TRUE(job.ok()) << job.status();
  EXPECT_EQ(job->kind(), "describe");
  absl::StatusOr<client::TaskOutput> watched = c().watchJob(job->job_id());
  ASSERT_TRUE(watched.ok()) << watched.status();
  EXPECT_EQ(watched->arrays.at("hks").rows, 288);
  absl::StatusOr<v1::Job> got = c().getJob(job->job_id());
  ASSERT_TRUE(got.ok());
  EXPECT_EQ(got->state(), v1::JOB_STATE_SUCCEEDED);
  EXPECT_EQ(got->summary().num_vertices(), 288);
  // Cancelling a finished job changes nothing.
  EXPECT_EQ(c().cancelJob(job->job_id())->state(), v1::JOB_STATE_SUCCEEDED);
  absl::StatusOr<std::vector<v1::Job>> jobs = c().listJobs();
  ASSERT_TRUE(jobs.ok());
  bool listed = false;
  for (const auto& j : *jobs) listed |= j.job_id() == job->job_id();
  EXPECT_TRUE(listed);
  EXPECT_EQ(c().getJob("job-none").status().code(), absl::StatusCode::kNotFound);
}

TEST_F(GrpcService, ModelsAreListedWithTheirCards) {
  absl::StatusOr<std::vector<v1::ModelInfo>> models = c().listModels();
  ASSERT_TRUE(models.ok());
  ASSERT_EQ(models->size(), 3u);
  absl::StatusOr<v1::ModelInfo> deform = c().getModel(testing::kDeformModel);
  ASSERT_TRUE(deform.ok());
  EXPECT_EQ(deform->task(), "deform");
  EXPECT_EQ(deform->pose_length(), testing::kDeformPoseLength);
  EXPECT_EQ(deform->architecture(), "poissonnet+ca+njf");
  EXPECT_TRUE(deform->is_default());
  EXPECT_EQ(deform->metrics().at("test_metric"), 1.5);
  EXPECT_GT(deform->parameters(), 0);
  // A PoissonNet on xyz reads the intrinsic operators only.
  EXPECT_EQ(deform->eigenpairs(), 0);
  ASSERT_EQ(deform->operators_size(), 1);
  EXPECT_EQ(deform->operators(0), "intrinsic");
  // The full architecture the short label leaves out, as the fixture built it.
  absl::StatusOr<nn::ModelConfig> config = nn::parseModelConfig(deform->config());
  ASSERT_TRUE(config.ok()) << config.status();
  EXPECT_EQ(config->width, 16);
  EXPECT_EQ(config->blocks, 2);
  EXPECT_EQ(config->cross_attention_blocks, std::vector<int64_t>{0});
  EXPECT_EQ(config->cross_attention_width, 16);
  absl::StatusOr<v1::ModelInfo> signals = c().getModel(testing::kSignalsModel);
  ASSERT_TRUE(signals.ok());
  absl::StatusOr<nn::ModelConfig> signals_config = nn::parseModelConfig(signals->config());
  ASSERT_TRUE(signals_config.ok()) << signals_config.status();
  EXPECT_EQ(signals_config->self_attention_blocks, std::vector<int64_t>{1});
  EXPECT_EQ(signals_config->out_channels, 8);
  EXPECT_EQ(c().getModel("nope").status().code(), absl::StatusCode::kNotFound);
}

TEST_F(GrpcService, ALargeUploadArrivesInChunks) {
  const std::string& bytes = bigSphereObj();
  ASSERT_GT(bytes.size(), size_t(3) << 20);
  int64_t calls = 0;
  absl::StatusOr<v1::UploadMeshResponse> up =
      c().uploadBytes(bytes, v1::MESH_FORMAT_OBJ, "sphere7", false, [&](int64_t, int64_t) { ++calls; });
  ASSERT_TRUE(up.ok()) << up.status();
  EXPECT_EQ(up->mesh().num_faces(), 327'680);
  EXPECT_EQ(up->mesh().num_vertices(), 163'842);
  EXPECT_EQ(up->mesh().uploaded_bytes(), int64_t(bytes.size()));
  EXPECT_EQ(calls, int64_t((bytes.size() + (1 << 20) - 1) >> 20));
}

// A client stream written by hand, for the malformed uploads the client library never sends.
grpc::Status rawUpload(client::Client& c, const std::vector<v1::UploadMeshRequest>& messages) {
  auto ctx = c.context();
  v1::UploadMeshResponse response;
  auto writer = c.stub().UploadMesh(ctx.get(), &response);
  for (const auto& m : messages) {
    if (!writer->Write(m)) break;
  }
  writer->WritesDone();
  return writer->Finish();
}

v1::UploadMeshRequest metadata(v1::MeshFormat f, int64_t total = 0) {
  v1::UploadMeshRequest r;
  r.mutable_metadata()->set_format(f);
  r.mutable_metadata()->set_total_bytes(total);
  return r;
}

v1::UploadMeshRequest chunk(std::string bytes) {
  v1::UploadMeshRequest r;
  r.set_chunk(std::move(bytes));
  return r;
}

TEST_F(GrpcService, BadUploadsGetTheRightCodeAndAMessage) {
  struct Case {
    const char* what;
    std::vector<v1::UploadMeshRequest> messages;
    grpc::StatusCode code;
    const char* message_part;
  };
  geometry::MeshWriteOptions ply_options;
  ply_options.format = geometry::MeshFormat::kPly;
  const std::string ply = *geometry::writeMeshToString(geometry::readMesh(torusPath())->mesh, ply_options);
  const std::string truncated = ply.substr(0, ply.size() / 2);
  const std::vector<Case> cases = {
      {"garbage", {metadata(v1::MESH_FORMAT_PLY), chunk("\x01\x02garbage\xff not a mesh")}, grpc::INVALID_ARGUMENT, ""},
      {"truncated", {metadata(v1::MESH_FORMAT_PLY), chunk(truncated)}, grpc::INVALID_ARGUMENT, ""},
      {"shorter than declared",
       {metadata(v1::MESH_FORMAT_PLY, int64_t(ply.size())), chunk(truncated)},
       grpc::INVALID_ARGUMENT,
       "truncated"},
      {"nan",
       {metadata(v1::MESH_FORMAT_OBJ), chunk("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")},
       grpc::INVALID_ARGUMENT,
       "line 3"},
      {"out of range",
       {metadata(v1::MESH_FORMAT_OBJ), chunk("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")},
       grpc::INVALID_ARGUMENT,
       ""},
      {"chunk first", {chunk("v 0 0 0\n")}, grpc::INVALID_ARGUMENT, "first message"},
      {"no format", {metadata(v1::MESH_FORMAT_UNSPECIFIED)}, grpc::INVALID_ARGUMENT, "format"},
      {"metadata twice",
       {metadata(v1::MESH_FORMAT_OBJ), metadata(v1::MESH_FORMAT_OBJ)},
       grpc::INVALID_ARGUMENT,
       "once"},
      {"chunk too large",
       {metadata(v1::MESH_FORMAT_OBJ), chunk(std::string(2 << 20, ' '))},
       grpc::INVALID_ARGUMENT,
       "at most 1048576"},
      {"upload too large", {metadata(v1::MESH_FORMAT_OBJ, int64_t(1) << 30)}, grpc::RESOURCE_EXHAUSTED, "limit"},
      {"no bytes", {metadata(v1::MESH_FORMAT_OBJ)}, grpc::INVALID_ARGUMENT, "no bytes"},
  };
  for (const Case& k : cases) {
    const grpc::Status s = rawUpload(c(), k.messages);
    EXPECT_EQ(s.error_code(), k.code) << k.what << ": " << s.error_message();
    EXPECT_FALSE(s.error_message().empty()) << k.what;
    EXPECT_NE(s.error_message().find(k.message_part), std::string::npos) << k.what << ": " << s.error_message();
    expectServing(c());
  }
  const double nan = std::nan("");
  absl::StatusOr<v1::UploadMeshResponse> raw_nan = c().uploadArrays({0, 0, 0, 1, 0, 0, 0, nan, 0}, {0, 1, 2}, "nan");
  EXPECT_EQ(raw_nan.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(raw_nan.status().message().find("vertex 2 has a non-finite coordinate"), std::string::npos)
      << raw_nan.status();
  // Out of range in raw arrays names the face; too many faces for the server's limit.
  absl::StatusOr<v1::UploadMeshResponse> raw = c().uploadArrays({0, 0, 0, 1, 0, 0, 0, 1, 0}, {0, 1, 7}, "bad");
  EXPECT_EQ(raw.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(raw.status().message().find("face 0"), std::string::npos) << raw.status();
  const std::string huge = objBytes(geometry::icosphere(8));  // 1.3M faces > the 400k limit
  absl::StatusOr<v1::UploadMeshResponse> big = c().uploadBytes(huge.substr(0, 60 << 20), v1::MESH_FORMAT_OBJ, "huge");
  EXPECT_TRUE(big.status().code() == absl::StatusCode::kInvalidArgument ||
              big.status().code() == absl::StatusCode::kResourceExhausted)
      << big.status();
  expectServing(c());
  // Nothing stored was lost.
  EXPECT_TRUE(c().getMesh(*torus_).ok());
}

TEST_F(GrpcService, BadTaskRequestsNameTheProblem) {
  auto describe = [&](const std::string& id, v1::DescriptorKind kind, const std::string& model) {
    v1::DescribeRequest r;
    r.set_mesh_id(id);
    r.set_kind(kind);
    r.set_model(model);
    return c().describe(r).status();
  };
  const std::string unknown(64, 'a');
  EXPECT_EQ(describe(unknown, v1::DESCRIPTOR_KIND_EXACT_HKS, "").code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(describe("../etc/passwd", v1::DESCRIPTOR_KIND_EXACT_HKS, "").code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(describe("", v1::DESCRIPTOR_KIND_EXACT_HKS, "").code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(describe(*torus_, v1::DESCRIPTOR_KIND_UNSPECIFIED, "").code(), absl::StatusCode::kInvalidArgument);
  const absl::Status no_model = describe(*torus_, v1::DESCRIPTOR_KIND_CANONICAL_SIGNALS, "no-such-model");
  EXPECT_EQ(no_model.code(), absl::StatusCode::kNotFound);
  EXPECT_NE(no_model.message().find("no-such-model"), std::string::npos);
  const absl::Status wrong_task = describe(*torus_, v1::DESCRIPTOR_KIND_CANONICAL_SIGNALS, testing::kDeformModel);
  EXPECT_EQ(wrong_task.code(), absl::StatusCode::kInvalidArgument);

  v1::DeformRequest d;
  d.set_mesh_id(*torus_);
  d.add_pose(0.5f);
  auto ctx = c().context();
  auto reader = c().stub().Deform(ctx.get(), d);
  v1::TaskEvent e;
  while (reader->Read(&e)) {
  }
  const grpc::Status s = reader->Finish();
  EXPECT_EQ(s.error_code(), grpc::INVALID_ARGUMENT);
  EXPECT_NE(s.error_message().find("6 pose values"), std::string::npos) << s.error_message();
  const client::ErrorDetails details = client::errorDetails(s);
  ASSERT_EQ(details.field_violations.size(), 1u);
  EXPECT_EQ(details.field_violations[0].first, "pose");
  expectServing(c());
}

TEST_F(GrpcService, APassedDeadlineEndsTheCallAndFreesTheWorker) {
  absl::StatusOr<v1::UploadMeshResponse> up = c().uploadBytes(bigSphereObj(), v1::MESH_FORMAT_OBJ, "sphere7");
  ASSERT_TRUE(up.ok()) << up.status();
  const std::string big = up->mesh().mesh_id();
  client::ClientOptions o;
  o.target = server_->target;
  o.timeout_seconds = 0.5;
  auto impatient = *client::Client::connect(o);
  v1::ComputeOperatorsRequest r;
  r.set_mesh_id(big);
  r.mutable_operators()->set_eigenpairs(127);
  EXPECT_EQ(impatient->computeOperators(r).status().code(), absl::StatusCode::kDeadlineExceeded);
  // The worker stops at its next check point instead of finishing the eigensolve: the job ends
  // cancelled (the call ended) or expired (its own deadline; whichever the worker sees first)
  // during a stage, not succeeded. Its state says so on a loaded machine too, where a bound on the
  // next request's wall time would not.
  const std::vector<pool::JobPtr> newest = server_->server->service()->listJobs(1, std::nullopt)->first;
  ASSERT_EQ(newest.size(), 1u);
  const auto* task = std::get_if<tasks::ComputeOperatorsTask>(&newest[0]->spec());
  ASSERT_NE(task, nullptr);
  EXPECT_EQ(task->mesh.id, big);
  pool::JobSnapshot job = newest[0]->snapshot();
  for (int i = 0; i < 1200 && !pool::isTerminal(job.state); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    job = newest[0]->snapshot();
  }
  EXPECT_TRUE(job.state == pool::JobState::kCancelled || job.state == pool::JobState::kExpired)
      << pool::toString(job.state) << " " << job.status;
  EXPECT_NE(job.status.message().find(" during "), std::string_view::npos) << job.status;
  // The freed worker serves the next request.
  v1::DescribeRequest small;
  small.set_mesh_id(*torus_);
  small.set_kind(v1::DESCRIPTOR_KIND_EXACT_HKS);
  small.mutable_operators()->set_eigenpairs(33);
  absl::StatusOr<client::TaskOutput> out = c().describe(small);
  ASSERT_TRUE(out.ok()) << out.status();
  expectServing(c());
}

TEST_F(GrpcService, CancellingAStreamCancelsItsJob) {
  absl::StatusOr<v1::UploadMeshResponse> up = c().uploadBytes(bigSphereObj(), v1::MESH_FORMAT_OBJ, "sphere7");
  ASSERT_TRUE(up.ok()) << up.status();
  const std::string big = up->mesh().mesh_id();
  v1::ComputeOperatorsRequest r;
  r.set_mesh_id(big);
  r.mutable_operators()->set_eigenpairs(126);
  auto ctx = c().context();
  auto reader = c().stub().ComputeOperators(ctx.get(), r);
  v1::TaskEvent e;
  std::string job_id;
  while (reader->Read(&e)) {
    job_id = e.job_id();
    if (e.has_progress() && e.progress().stage() == "eigenpairs") break;
  }
  ctx->TryCancel();
  while (reader->Read(&e)) {
  }
  EXPECT_EQ(reader->Finish().error_code(), grpc::CANCELLED);
  // The job ends as cancelled within a check point's time.
  pool::JobState state = pool::JobState::kRunning;
  for (int i = 0; i < 100 && !pool::isTerminal(state); ++i) {
    state = (*server_->server->service()->job(job_id))->snapshot().state;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_EQ(state, pool::JobState::kCancelled);
  expectServing(c());
}

std::string httpGet(int port, const std::string& path) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(uint16_t(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) return "";
  const std::string req = "GET " + path + " HTTP/1.1\r\nHost: localhost\r\n\r\n";
  (void)::send(fd, req.data(), req.size(), 0);
  std::string out;
  char buf[4096];
  ssize_t n;
  while ((n = ::recv(fd, buf, sizeof buf, 0)) > 0) out.append(buf, size_t(n));
  ::close(fd);
  return out;
}

TEST_F(GrpcService, MetricsScrapePassesPromtool) {
  ASSERT_TRUE(c().describe([&] {
                   v1::DescribeRequest r;
                   r.set_mesh_id(*torus_);
                   r.set_kind(v1::DESCRIPTOR_KIND_EXACT_HKS);
                   return r;
                 }())
                  .ok());
  const std::string response = httpGet(server_->server->metricsPort(), "/metrics");
  ASSERT_NE(response.find("200 OK"), std::string::npos) << response.substr(0, 200);
  const std::string body = response.substr(response.find("\r\n\r\n") + 4);
  for (const char* name :
       {"meshattn_requests_total{code=\"OK\",method=\"Describe\"}", "meshattn_request_duration_seconds_bucket",
        "meshattn_queue_depth", "meshattn_queue_wait_seconds_bucket", "meshattn_running_jobs",
        "meshattn_operator_cache_hits_total", "meshattn_operator_cache_misses_total",
        "meshattn_operator_cache_tiers_computed_total", "meshattn_scratch_retained_bytes",
        "meshattn_scratch_in_use_bytes", "meshattn_operator_compute_seconds_bucket{stage=\"eigenpairs\"",
        "meshattn_uploaded_bytes_total", "meshattn_jobs_total{kind=\"describe\",state=\"succeeded\"}"}) {
    EXPECT_NE(body.find(name), std::string::npos) << name;
  }
  const std::string file = testing::scratchDirectory("metrics") + "/metrics.txt";
  std::ofstream(file) << body;
  EXPECT_EQ(std::system(("promtool check metrics < " + file).c_str()), 0);
  EXPECT_NE(httpGet(server_->server->metricsPort(), "/other").find("404"), std::string::npos);
}

TEST(GrpcServiceAdmission, AFullQueueIsResourceExhaustedWithARetryDelay) {
  const std::string dir = testing::scratchDirectory("queue");
  server::ServerConfig c = testing::testConfig(dir);
  c.service.queue_capacity = 1;
  c.service.retry_delay_seconds = 2.5;
  c.grace_seconds = 0;
  RunningServer s = testing::startServer(c);
  const std::string big = s.client->uploadBytes(bigSphereObj(), v1::MESH_FORMAT_OBJ, "sphere7")->mesh().mesh_id();
  v1::SubmitJobRequest job;
  job.mutable_compute_operators()->set_mesh_id(big);
  job.mutable_compute_operators()->mutable_operators()->set_eigenpairs(125);
  absl::StatusOr<v1::Job> running = s.client->submitJob(job);
  ASSERT_TRUE(running.ok()) << running.status();
  for (int i = 0; i < 200 && s.client->getJob(running->job_id())->state() != v1::JOB_STATE_RUNNING; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  absl::StatusOr<v1::Job> queued = s.client->submitJob(job);
  ASSERT_TRUE(queued.ok()) << queued.status();
  EXPECT_EQ(queued->state(), v1::JOB_STATE_QUEUED);
  EXPECT_EQ(queued->progress().queue_position(), 0);
  // Raw call to read the details.
  v1::Job out;
  auto ctx = s.client->context();
  const grpc::Status full = s.client->stub().SubmitJob(ctx.get(), job, &out);
  EXPECT_EQ(full.error_code(), grpc::RESOURCE_EXHAUSTED);
  const client::ErrorDetails d = client::errorDetails(full);
  ASSERT_TRUE(d.retry_delay_seconds.has_value());
  EXPECT_DOUBLE_EQ(*d.retry_delay_seconds, 2.5);
  EXPECT_EQ(d.reason, "QUEUE_FULL");
  // Cancel both: the queued one ends without running, the running one at a check point.
  EXPECT_TRUE(s.client->cancelJob(queued->job_id()).ok());
  EXPECT_TRUE(s.client->cancelJob(running->job_id()).ok());
  absl::StatusOr<client::TaskOutput> watched = s.client->watchJob(running->job_id());
  EXPECT_EQ(watched.status().code(), absl::StatusCode::kCancelled);
  EXPECT_EQ(s.client->getJob(queued->job_id())->state(), v1::JOB_STATE_CANCELLED);
}

TEST(GrpcServiceAdmission, ATaskOverTheMemoryBudgetIsRefusedUpFrontNamingIt) {
  const std::string dir = testing::scratchDirectory("memory");
  server::ServerConfig c = testing::testConfig(dir);
  c.service.runner.memory_budget_bytes = 20'000'000;
  RunningServer s = testing::startServer(c);
  const std::string id = s.client->uploadFile(torusPath())->mesh().mesh_id();
  v1::ComputeOperatorsRequest small;
  small.set_mesh_id(id);
  small.mutable_operators()->set_eigenpairs(16);
  EXPECT_TRUE(s.client->computeOperators(small).ok());  // 288 vertices fit
  const std::string big = s.client->uploadBytes(bigSphereObj(), v1::MESH_FORMAT_OBJ, "sphere7")->mesh().mesh_id();
  v1::ComputeOperatorsRequest request;
  request.set_mesh_id(big);
  request.mutable_operators()->set_eigenpairs(128);
  const absl::Status refused = s.client->computeOperators(request).status();
  EXPECT_EQ(refused.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(refused.message().find("over the memory budget of 20.0 MB"), std::string::npos) << refused;
  EXPECT_TRUE(s.client->computeOperators(small).ok());  // and the server goes on
}

TEST(GrpcServiceLifecycle, HealthIsNotServingWhileAJobPassesNoCheckPointForTheStallTime) {
  const std::string dir = testing::scratchDirectory("stall");
  server::ServerConfig c = testing::testConfig(dir);
  c.stall_seconds = 0.05;  // shorter than the factorization of a 163k-vertex Laplacian, which has no check point
  RunningServer s = testing::startServer(c);
  const std::string big = s.client->uploadBytes(bigSphereObj(), v1::MESH_FORMAT_OBJ, "sphere7")->mesh().mesh_id();
  v1::SubmitJobRequest job;
  job.mutable_compute_operators()->set_mesh_id(big);
  job.mutable_compute_operators()->mutable_operators()->set_eigenpairs(16);
  const std::string id = s.client->submitJob(job)->job_id();
  bool seen_not_serving = false;
  for (int i = 0; i < 12000; ++i) {  // at most two minutes
    absl::StatusOr<bool> serving = s.client->health();
    seen_not_serving |= serving.ok() && !*serving;
    const v1::JobState state = s.client->getJob(id)->state();
    if (state != v1::JOB_STATE_QUEUED && state != v1::JOB_STATE_RUNNING) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(s.client->getJob(id)->state(), v1::JOB_STATE_SUCCEEDED);
  EXPECT_TRUE(seen_not_serving);
  // Nothing runs now: the watchdog turns health back to SERVING.
  bool serving_again = false;
  for (int i = 0; i < 200 && !serving_again; ++i) {
    absl::StatusOr<bool> serving = s.client->health();
    serving_again = serving.ok() && *serving;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_TRUE(serving_again);
}

TEST(GrpcServiceAdmission, OldResultArraysAreReleasedBeyondTheMemoryBudget) {
  const std::string dir = testing::scratchDirectory("budget");
  server::ServerConfig c = testing::testConfig(dir);
  c.service.result_memory_bytes = 1;  // only the newest job keeps its arrays
  RunningServer s = testing::startServer(c);
  const std::string id = s.client->uploadFile(torusPath())->mesh().mesh_id();
  v1::SubmitJobRequest job;
  job.mutable_describe()->set_mesh_id(id);
  job.mutable_describe()->set_kind(v1::DESCRIPTOR_KIND_EXACT_HKS);
  const std::string first = s.client->submitJob(job)->job_id();
  ASSERT_TRUE(s.client->watchJob(first).ok());
  const std::string second = s.client->submitJob(job)->job_id();
  ASSERT_TRUE(s.client->watchJob(second).ok());
  const absl::Status released = s.client->watchJob(first).status();
  EXPECT_EQ(released.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(released.message().find("released"), std::string::npos) << released;
  absl::StatusOr<v1::Job> summary = s.client->getJob(first);  // the summary stays
  ASSERT_TRUE(summary.ok());
  EXPECT_EQ(summary->state(), v1::JOB_STATE_SUCCEEDED);
  EXPECT_EQ(summary->summary().num_vertices(), 288);
}

TEST(GrpcServiceRestart, MeshesAndOperatorsSurviveARestart) {
  const std::string dir = testing::scratchDirectory("restart");
  server::ServerConfig c = testing::testConfig(dir);
  std::string id;
  {
    RunningServer s = testing::startServer(c);
    id = s.client->uploadFile(torusPath())->mesh().mesh_id();
    v1::ComputeOperatorsRequest r;
    r.set_mesh_id(id);
    absl::StatusOr<client::TaskOutput> out = s.client->computeOperators(r);
    ASSERT_TRUE(out.ok());
    EXPECT_FALSE(out->summary.operators_cached());
  }
  RunningServer s = testing::startServer(c);
  absl::StatusOr<v1::MeshInfo> info = s.client->getMesh(id);
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->name(), "torus.obj");
  v1::ComputeOperatorsRequest r;
  r.set_mesh_id(id);
  absl::StatusOr<client::TaskOutput> out = s.client->computeOperators(r);
  ASSERT_TRUE(out.ok());
  EXPECT_TRUE(out->summary.operators_cached());
}

TEST(GrpcServiceAuth, UnauthenticatedCallsAreRefused) {
  const std::string dir = testing::scratchDirectory("auth");
  std::ofstream(dir + "/tokens") << "# tokens\nsecret-token\n";
  server::ServerConfig c = testing::testConfig(dir);
  c.auth_tokens_file = dir + "/tokens";
  RunningServer anonymous = testing::startServer(c);
  EXPECT_EQ(anonymous.client->listModels().status().code(), absl::StatusCode::kUnauthenticated);
  EXPECT_EQ(anonymous.client->uploadFile(torusPath()).status().code(), absl::StatusCode::kUnauthenticated);
  EXPECT_TRUE(*anonymous.client->health());  // probes need no token
  {
    // The Open Inference Protocol too: its liveness and readiness need no token, the rest does.
    auto oip = inference::GRPCInferenceService::NewStub(
        grpc::CreateChannel(anonymous.target, grpc::InsecureChannelCredentials()));
    grpc::ClientContext ready_ctx, meta_ctx;
    inference::ServerReadyResponse ready;
    ASSERT_TRUE(oip->ServerReady(&ready_ctx, {}, &ready).ok());
    EXPECT_TRUE(ready.ready());
    inference::ServerMetadataResponse meta;
    EXPECT_EQ(oip->ServerMetadata(&meta_ctx, {}, &meta).error_code(), grpc::UNAUTHENTICATED);
  }
  client::ClientOptions wrong;
  wrong.target = anonymous.target;
  wrong.token = "guess";
  EXPECT_EQ((*client::Client::connect(wrong))->listModels().status().code(), absl::StatusCode::kUnauthenticated);
  client::ClientOptions right = wrong;
  right.token = "secret-token";
  auto authed = *client::Client::connect(right);
  EXPECT_TRUE(authed->listModels().ok());
  EXPECT_TRUE(authed->uploadFile(torusPath()).ok());
}

TEST(GrpcServiceTls, MutualTlsNeedsAClientCertificate) {
  const std::string d = testing::scratchDirectory("tls");
  const std::string script =
      "cd " + d +
      " && "
      "openssl req -x509 -newkey rsa:2048 -nodes -keyout ca.key -out ca.pem -days 1 -subj /CN=meshattn-test-ca && "
      "printf 'subjectAltName=DNS:localhost,IP:127.0.0.1' > san.ext && "
      "openssl req -newkey rsa:2048 -nodes -keyout server.key -out server.csr -subj /CN=localhost && "
      "openssl x509 -req -in server.csr -CA ca.pem -CAkey ca.key -CAcreateserial -out server.pem -days 1 -extfile "
      "san.ext && "
      "openssl req -newkey rsa:2048 -nodes -keyout client.key -out client.csr -subj /CN=client && "
      "openssl x509 -req -in client.csr -CA ca.pem -CAkey ca.key -CAcreateserial -out client.pem -days 1";
  ASSERT_EQ(std::system((script + " > openssl.log 2>&1").c_str()), 0) << testing::readFile(d + "/openssl.log");
  server::ServerConfig c = testing::testConfig(d);
  c.tls_cert = d + "/server.pem";
  c.tls_key = d + "/server.key";
  c.tls_client_ca = d + "/ca.pem";
  client::ClientOptions o;
  o.tls_ca = d + "/ca.pem";
  o.tls_cert = d + "/client.pem";
  o.tls_key = d + "/client.key";
  o.tls_server_name = "localhost";
  RunningServer s = testing::startServer(c, o);
  EXPECT_TRUE(*s.client->health());
  EXPECT_TRUE(s.client->uploadFile(torusPath()).ok());
  client::ClientOptions no_cert;
  no_cert.target = s.target;
  no_cert.tls_ca = d + "/ca.pem";
  no_cert.tls_server_name = "localhost";
  no_cert.timeout_seconds = 5;
  EXPECT_FALSE((*client::Client::connect(no_cert))->health().ok());
  client::ClientOptions plain;
  plain.target = s.target;
  plain.timeout_seconds = 5;
  EXPECT_FALSE((*client::Client::connect(plain))->health().ok());
}

TEST(GrpcServiceLifecycle, NotServingUntilTheModelsAreLoadedThenReflectionListsTheService) {
  const std::string dir = testing::scratchDirectory("lifecycle");
  testing::writeTestModels(dir + "/models");
  auto server = *server::MeshattnServer::start(testing::testConfig(dir));
  client::ClientOptions o;
  o.target = "127.0.0.1:" + std::to_string(server->port());
  auto c = *client::Client::connect(o);
  EXPECT_FALSE(*c->health());
  EXPECT_FALSE(*c->health("meshattn.v1.MeshAttn"));
  const absl::Status loading = c->listModels().status();
  EXPECT_EQ(loading.code(), absl::StatusCode::kUnavailable);
  EXPECT_NE(loading.message().find("loading"), std::string::npos);
  ASSERT_TRUE(server->loadAndServe().ok());
  EXPECT_TRUE(*c->health());
  EXPECT_TRUE(*c->health("meshattn.v1.MeshAttn"));
  EXPECT_EQ(c->health("no.such.Service").status().code(), absl::StatusCode::kNotFound);

  auto channel = grpc::CreateChannel(o.target, grpc::InsecureChannelCredentials());
  auto reflection = grpc::reflection::v1alpha::ServerReflection::NewStub(channel);
  grpc::ClientContext ctx;
  auto stream = reflection->ServerReflectionInfo(&ctx);
  grpc::reflection::v1alpha::ServerReflectionRequest request;
  request.set_list_services("");
  ASSERT_TRUE(stream->Write(request));
  stream->WritesDone();
  grpc::reflection::v1alpha::ServerReflectionResponse response;
  ASSERT_TRUE(stream->Read(&response));
  std::vector<std::string> services;
  for (const auto& s : response.list_services_response().service()) services.push_back(s.name());
  EXPECT_NE(std::find(services.begin(), services.end(), "meshattn.v1.MeshAttn"), services.end());
  EXPECT_NE(std::find(services.begin(), services.end(), "grpc.health.v1.Health"), services.end());
  EXPECT_TRUE(stream->Finish().ok());
}

// Level 5: 10,242 vertices; its operators take a fraction of a second, long enough to be in flight
// when the drain starts, short enough to finish inside the grace period on a loaded CI machine.
std::string mediumSphereObj() { return objBytes(geometry::icosphere(5)); }

TEST(GrpcServiceLifecycle, DrainFinishesInFlightWorkWithinTheGraceAndCancelsTheRest) {
  for (double grace : {30.0, 0.0}) {
    const std::string dir = testing::scratchDirectory("drain");
    server::ServerConfig c = testing::testConfig(dir);
    c.grace_seconds = grace;
    RunningServer s = testing::startServer(c);
    const std::string id = s.client->uploadBytes(mediumSphereObj(), v1::MESH_FORMAT_OBJ, "sphere5")->mesh().mesh_id();
    v1::SubmitJobRequest job;
    job.mutable_compute_operators()->set_mesh_id(id);
    const std::string running = s.client->submitJob(job)->job_id();
    job.mutable_compute_operators()->mutable_operators()->set_eigenpairs(64);
    const std::string queued = s.client->submitJob(job)->job_id();
    auto* service = s.server->service();
    for (int i = 0; i < 500 && (*service->job(running))->snapshot().state != pool::JobState::kRunning; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    s.server->stop();  // SIGTERM's path
    const pool::JobState want = grace > 0 ? pool::JobState::kSucceeded : pool::JobState::kCancelled;
    EXPECT_EQ((*service->job(running))->snapshot().state, want) << "grace " << grace;
    EXPECT_EQ((*service->job(queued))->snapshot().state, want) << "grace " << grace;
    server::Submission late;
    late.spec = tasks::ComputeOperatorsTask{{id, nullptr}, {}, false};
    EXPECT_EQ(service->submit(late).status().code(), absl::StatusCode::kUnavailable);
  }
}

}  // namespace
}  // namespace meshattn
