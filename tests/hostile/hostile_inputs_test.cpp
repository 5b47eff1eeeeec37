// Replays every committed hostile input (tests/data/hostile/FORMAT/*: the inputs of the hostile
// suite and every failing input the fuzzers found, scripts/fuzz) through the parser of its
// folder's format, and the upload/ ones through the upload-session fuzz target's body. Each must
// end as a mesh or a clean INVALID_ARGUMENT / RESOURCE_EXHAUSTED, never a crash or a hang.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "worker/geometry/mesh_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size);  // upload_session_fuzzer.cpp

namespace meshattn::geometry {
namespace {

namespace fs = std::filesystem;

std::string bytesOf(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream out;
  out << in.rdbuf();
  return out.str();
}

std::vector<fs::path> inputs(const std::string& folder) {
  std::vector<fs::path> files;
  const fs::path dir = fs::path(MESHATTN_HOSTILE_DIR) / folder;
  if (!fs::exists(dir)) return files;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.is_regular_file()) files.push_back(e.path());
  std::sort(files.begin(), files.end());
  return files;
}

TEST(HostileInputs, EveryCommittedInputEndsCleanly) {
  int replayed = 0;
  for (const auto& [folder, format] :
       {std::pair{"obj", MeshFormat::kObj}, std::pair{"ply", MeshFormat::kPly}, std::pair{"off", MeshFormat::kOff},
        std::pair{"stl", MeshFormat::kStl}, std::pair{"gltf", MeshFormat::kGltf}, std::pair{"glb", MeshFormat::kGlb}}) {
    for (const fs::path& file : inputs(folder)) {
      SCOPED_TRACE(file.string());
      MeshReadOptions o;
      o.format = format;
      o.weld = true;
      absl::StatusOr<LoadedMesh> m = readMeshFromBytes(bytesOf(file), o);
      if (!m.ok()) {
        EXPECT_TRUE(m.status().code() == absl::StatusCode::kInvalidArgument ||
                    m.status().code() == absl::StatusCode::kResourceExhausted)
            << m.status();
        EXPECT_LE(m.status().message().size(), 600u);
      }
      ++replayed;
    }
  }
  for (const fs::path& file : inputs("upload")) {
    SCOPED_TRACE(file.string());
    const std::string bytes = bytesOf(file);
    EXPECT_EQ(LLVMFuzzerTestOneInput(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size()), 0);
    ++replayed;
  }
  EXPECT_GE(replayed, 10) << "tests/data/hostile/ should hold the suite's inputs";
}

}  // namespace
}  // namespace meshattn::geometry
