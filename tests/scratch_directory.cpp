#include "tests/scratch_directory.h"

#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <mutex>
#include <vector>

namespace meshattn::testing {
namespace {

namespace fs = std::filesystem;

// Every folder handed out, removed at static destruction (after main returns).
class ScratchRegistry {
 public:
  ~ScratchRegistry() {
    std::error_code ec;
    for (const fs::path& p : paths_) fs::remove_all(p, ec);
  }
  void add(const fs::path& p) {
    std::lock_guard<std::mutex> lock(mutex_);
    paths_.push_back(p);
  }

 private:
  std::mutex mutex_;
  std::vector<fs::path> paths_;
};

ScratchRegistry& registry() {
  static ScratchRegistry r;
  return r;
}

}  // namespace

std::string scratchDirectory(const std::string& name) {
  static std::atomic<int> counter{0};
  const fs::path p = fs::temp_directory_path() /
                     ("meshattn-" + name + "-" + std::to_string(::getpid()) + "-" + std::to_string(counter++));
  fs::remove_all(p);
  fs::create_directories(p);
  registry().add(p);
  return p.string();
}

}  // namespace meshattn::testing
