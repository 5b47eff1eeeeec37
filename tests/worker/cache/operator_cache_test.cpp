#include "worker/cache/operator_cache.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <thread>

#include "worker/cache/operator_serialization.h"
#include "worker/geometry/icosphere.h"

namespace meshattn::cache {
namespace {

namespace fs = std::filesystem;

class OperatorCacheTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = (fs::temp_directory_path() / ("meshattn_cache_test_" + std::to_string(::getpid()) + "_" +
                                         ::testing::UnitTest::GetInstance()->current_test_info()->name()))
               .string();
    fs::remove_all(dir_);
    mesh_ = geometry::icosphere(3);
    options_.eigen.k = 16;
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string dir_;
  geometry::SurfaceMesh mesh_;
  geometry::OperatorOptions options_;
};

void expectIdentical(const geometry::OperatorSet& a, const geometry::OperatorSet& b) {
  EXPECT_EQ(a.num_vertices, b.num_vertices);
  EXPECT_EQ(a.faces, b.faces);
  EXPECT_EQ(a.edge_lengths, b.edge_lengths);
  EXPECT_EQ((a.L - b.L).norm(), 0.0);
  EXPECT_EQ((a.G - b.G).norm(), 0.0);
  EXPECT_EQ(a.M, b.M);
  EXPECT_EQ(a.frames.basis_x, b.frames.basis_x);
  EXPECT_EQ((a.vertex_gradient.grad_y - b.vertex_gradient.grad_y).norm(), 0.0);
  EXPECT_EQ(a.eigenbasis.values, b.eigenbasis.values);
  EXPECT_EQ(a.eigenbasis.vectors, b.eigenbasis.vectors);
}

TEST_F(OperatorCacheTest, HitReturnsIdenticalOperatorsFromMemoryAndDisk) {
  OperatorCache cache({dir_, int64_t{1} << 30});
  absl::StatusOr<OperatorSetPtr> first = cache.get(mesh_, options_);
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_EQ(cache.stats().misses, 1);
  absl::StatusOr<OperatorSetPtr> again = cache.get(mesh_, options_);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->get(), first->get());  // the same object from memory
  EXPECT_EQ(cache.stats().memory_hits, 1);

  // A new cache over the same directory (a restart) reads it back from disk.
  OperatorCache restarted({dir_, int64_t{1} << 30});
  absl::StatusOr<OperatorSetPtr> disk = restarted.get(mesh_, options_);
  ASSERT_TRUE(disk.ok());
  EXPECT_EQ(restarted.stats().disk_hits, 1);
  EXPECT_EQ(restarted.stats().misses, 0);
  expectIdentical(**first, **disk);
}

TEST_F(OperatorCacheTest, KeyDependsOnContentAndOptions) {
  const Digest a = operatorKey(mesh_, options_);
  geometry::OperatorOptions other = options_;
  other.eigen.k = 17;
  EXPECT_NE(a, operatorKey(mesh_, other));
  geometry::SurfaceMesh moved = mesh_;
  moved.V(0, 0) += 1e-12;
  EXPECT_NE(a, operatorKey(moved, options_));
  EXPECT_EQ(a, operatorKey(geometry::icosphere(3), options_));
}

TEST_F(OperatorCacheTest, CorruptAndTruncatedEntriesAreRecomputed) {
  {
    OperatorCache cache({dir_, int64_t{1} << 30});
    ASSERT_TRUE(cache.get(mesh_, options_).ok());
  }
  const std::string path = OperatorCache({dir_, 0}).pathFor(operatorKey(mesh_, options_));
  ASSERT_TRUE(fs::exists(path));
  const auto size = fs::file_size(path);
  {  // flip one payload byte
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(size / 2));
    char c;
    f.read(&c, 1);
    f.seekp(static_cast<std::streamoff>(size / 2));
    c = static_cast<char>(c ^ 0x5a);
    f.write(&c, 1);
  }
  OperatorCache corrupt({dir_, int64_t{1} << 30});
  absl::StatusOr<OperatorSetPtr> recomputed = corrupt.get(mesh_, options_);
  ASSERT_TRUE(recomputed.ok());
  EXPECT_EQ(corrupt.stats().corrupt_entries, 1);
  EXPECT_EQ(corrupt.stats().misses, 1);
  ASSERT_TRUE(fs::exists(path));  // rewritten
  fs::resize_file(path, size - 100);
  OperatorCache truncated({dir_, int64_t{1} << 30});
  ASSERT_TRUE(truncated.get(mesh_, options_).ok());
  EXPECT_EQ(truncated.stats().corrupt_entries, 1);
  EXPECT_EQ(truncated.stats().misses, 1);
  // And the rewritten entry is good again.
  OperatorCache good({dir_, int64_t{1} << 30});
  ASSERT_TRUE(good.get(mesh_, options_).ok());
  EXPECT_EQ(good.stats().disk_hits, 1);
}

TEST_F(OperatorCacheTest, DecoderRejectsEveryKindOfDamage) {
  const geometry::OperatorSet ops = geometry::computeOperators(mesh_, options_);
  const Digest key = operatorKey(mesh_, options_);
  const std::string bytes = encodeOperatorSet(ops, key);
  ASSERT_TRUE(decodeOperatorSet(bytes, key).ok());
  EXPECT_EQ(decodeOperatorSet(bytes.substr(0, 50), key).status().code(), absl::StatusCode::kDataLoss);
  EXPECT_EQ(decodeOperatorSet(bytes.substr(0, bytes.size() - 1), key).status().code(), absl::StatusCode::kDataLoss);
  Digest other = key;
  other[0] ^= 1;
  EXPECT_EQ(decodeOperatorSet(bytes, other).status().message(), "operator cache entry belongs to another key");
  std::string bad_magic = bytes;
  bad_magic[0] = 'X';
  EXPECT_EQ(decodeOperatorSet(bad_magic, key).status().message(), "operator cache entry has a bad magic number");
  std::string bad_version = bytes;
  bad_version[8] = 99;
  EXPECT_EQ(decodeOperatorSet(bad_version, key).status().code(), absl::StatusCode::kDataLoss);
}

TEST_F(OperatorCacheTest, SingleFlightComputesOnceUnderConcurrency) {
  OperatorCache cache({dir_, int64_t{1} << 30});
  geometry::SurfaceMesh big = geometry::icosphere(4);
  std::vector<std::thread> threads;
  std::vector<OperatorSetPtr> results(8);
  for (int t = 0; t < 8; ++t) {
    threads.emplace_back([&, t] {
      absl::StatusOr<OperatorSetPtr> r = cache.get(big, options_);
      if (r.ok()) results[t] = *r;
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(cache.stats().misses, 1);
  for (const auto& r : results) {
    ASSERT_NE(r, nullptr);
    EXPECT_EQ(r.get(), results[0].get());
  }
  EXPECT_EQ(cache.stats().memory_hits + cache.stats().shared_waits, 7);
}

TEST_F(OperatorCacheTest, LruRespectsTheByteBudget) {
  const int64_t one = geometry::computeOperators(mesh_, options_).bytes();
  OperatorCache cache({"", one + one / 2});  // memory only, room for one entry
  ASSERT_TRUE(cache.get(mesh_, options_).ok());
  geometry::SurfaceMesh other = mesh_;
  other.V *= 2.0;
  ASSERT_TRUE(cache.get(other, options_).ok());
  EXPECT_EQ(cache.stats().evictions, 1);
  EXPECT_LE(cache.stats().memory_bytes, one + one / 2);
  ASSERT_TRUE(cache.get(mesh_, options_).ok());
  EXPECT_EQ(cache.stats().misses, 3);  // evicted and memory-only: recomputed
}

TEST_F(OperatorCacheTest, ErrorsAreStatusesAndNotCached) {
  OperatorCache cache({dir_, int64_t{1} << 30});
  geometry::SurfaceMesh bad = mesh_;
  bad.F(0, 0) = 100000;
  absl::StatusOr<OperatorSetPtr> r = cache.get(bad, options_);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(r.status().message(), "face 0 references vertex 100000 but the mesh has 642 vertices");
  EXPECT_EQ(cache.get(bad, options_).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(cache.stats().memory_bytes, 0);
}

}  // namespace
}  // namespace meshattn::cache
