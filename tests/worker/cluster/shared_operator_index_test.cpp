// The operator cache's index in PostgreSQL (worker/cluster/shared_operator_index.h): the
// deployment's least-recently-used order and byte budget, seen the same from two pools.
#include "worker/cluster/shared_operator_index.h"

#include <gtest/gtest.h>

#include <chrono>
#include <thread>

#include "tests/postgres_fixture.h"

namespace meshattn::cluster {
namespace {

class SharedOperatorIndexTest : public testing::PostgresTest {
 protected:
  void SetUp() override {
    PostgresTest::SetUp();
    emptyTable("meshattn_operators");
  }
  // clock_timestamp() has microseconds: a pause orders the uses.
  static void tick() { std::this_thread::sleep_for(std::chrono::milliseconds(2)); }
};

TEST_F(SharedOperatorIndexTest, EvictsTheLeastRecentlyUsedWhoeverWroteThem) {
  std::unique_ptr<PostgresPool> other = newPool();
  SharedOperatorIndex a(*pool_), b(*other);
  ASSERT_TRUE(a.stored("k1", "m1", 100).ok());
  tick();
  ASSERT_TRUE(b.stored("k2", "m2", 100).ok());
  tick();
  ASSERT_TRUE(a.stored("k3", "m1", 100).ok());
  tick();
  ASSERT_TRUE(b.used("k1").ok());  // another process's read counts
  EXPECT_EQ(*a.storedBytes(), 300);

  // Under the budget: nothing goes.
  absl::StatusOr<std::vector<std::pair<std::string, std::string>>> none = a.evict(300, "");
  ASSERT_TRUE(none.ok()) << none.status();
  EXPECT_TRUE(none->empty());
  // 250 bytes: the least recent goes (k2: k1's read made it the most recent).
  auto victims = b.evict(250, "");
  ASSERT_TRUE(victims.ok()) << victims.status();
  EXPECT_EQ(*victims, (std::vector<std::pair<std::string, std::string>>{{"k2", "m2"}}));
  EXPECT_EQ(*a.storedBytes(), 200);
  // 50 bytes, keeping k3 (the one just written): k1 goes, k3 stays over the budget.
  victims = a.evict(50, "k3");
  ASSERT_TRUE(victims.ok());
  EXPECT_EQ(*victims, (std::vector<std::pair<std::string, std::string>>{{"k1", "m1"}}));
  EXPECT_EQ(*b.storedBytes(), 100);
}

TEST_F(SharedOperatorIndexTest, FoundKeepsAKnownEntrysUseAndRemovedForgets) {
  SharedOperatorIndex index(*pool_);
  ASSERT_TRUE(index.stored("old", "m", 10).ok());
  tick();
  ASSERT_TRUE(index.stored("new", "m", 10).ok());
  tick();
  ASSERT_TRUE(index.found("old", "m", 10).ok());  // a cache opening: no new use
  ASSERT_TRUE(index.found("unknown", "m", 5).ok());
  EXPECT_EQ(*index.storedBytes(), 25);
  auto victims = index.evict(15, "");
  ASSERT_TRUE(victims.ok());
  EXPECT_EQ(victims->front().first, "old");
  ASSERT_TRUE(index.stored("new", "m", 30).ok());  // written again: new size
  ASSERT_TRUE(index.removed("unknown").ok());
  EXPECT_EQ(*index.storedBytes(), 30);
}

}  // namespace
}  // namespace meshattn::cluster
