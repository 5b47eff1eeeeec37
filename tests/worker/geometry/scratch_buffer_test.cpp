#include "worker/geometry/scratch_buffer.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <thread>

namespace meshattn::geometry {
namespace {

constexpr size_t kMiB = size_t{1} << 20;

TEST(ScratchBuffer, ReusesTheThreadsBufferWhenItIsLargeEnough) {
  double* first = nullptr;
  {
    ScratchBuffer a(ScratchSlot::kKrylovBasis, 3 * kMiB, 64 * kMiB);
    first = a.data();
    EXPECT_GE(a.bytes(), 3 * kMiB);
    EXPECT_EQ(reinterpret_cast<uintptr_t>(first) % 64, 0u);
    first[0] = 1.0;
    first[3 * kMiB / sizeof(double) - 1] = 2.0;  // the whole requested range is writable
  }
  {
    ScratchBuffer b(ScratchSlot::kKrylovBasis, 1 * kMiB, 64 * kMiB);
    EXPECT_EQ(b.data(), first);  // a smaller request takes the retained buffer
    // While it is taken, the slot is empty: a nested request gets its own memory.
    ScratchBuffer nested(ScratchSlot::kKrylovBasis, 1 * kMiB, 64 * kMiB);
    EXPECT_NE(nested.data(), b.data());
  }
  {
    // The other slot has its own buffer.
    ScratchBuffer other(ScratchSlot::kSupernodalSolve, 1 * kMiB, 64 * kMiB);
    EXPECT_NE(other.data(), first);
  }
}

TEST(ScratchBuffer, BuffersAboveTheRetainLimitAreNotKept) {
  { ScratchBuffer small(ScratchSlot::kSupernodalSolve, 2 * kMiB, 8 * kMiB); }
  double* retained = nullptr;
  {
    ScratchBuffer again(ScratchSlot::kSupernodalSolve, 2 * kMiB, 8 * kMiB);
    retained = again.data();
  }
  { ScratchBuffer large(ScratchSlot::kSupernodalSolve, 16 * kMiB, 8 * kMiB); }  // freed, not kept
  ScratchBuffer after(ScratchSlot::kSupernodalSolve, 2 * kMiB, 8 * kMiB);
  EXPECT_EQ(after.data(), retained);  // the 2 MiB buffer is still the retained one
}

TEST(ScratchBuffer, ThreadsDoNotShareBuffers) {
  double* mine = nullptr;
  {
    ScratchBuffer a(ScratchSlot::kKrylovBasis, kMiB, 64 * kMiB);
    mine = a.data();
  }
  // This thread's buffer stays allocated in its slot, so another thread can only get the same
  // address by taking it from this thread's slot.
  std::thread t([&] {
    ScratchBuffer b(ScratchSlot::kKrylovBasis, kMiB, 64 * kMiB);
    EXPECT_NE(b.data(), mine);
  });
  t.join();
  ScratchBuffer again(ScratchSlot::kKrylovBasis, kMiB, 64 * kMiB);
  EXPECT_EQ(again.data(), mine);  // the other thread did not take this thread's buffer
}

// Bytes in use and kept are counted process-wide, a thread's kept buffers leave the count when it
// ends, and the process-wide cap keeps nothing beyond it. A fresh thread starts with empty slots;
// the test's other threads are idle, so the counts move by this thread's buffers only.
TEST(ScratchBuffer, RetainedAndInUseBytesAreCountedAndCapped) {
  const int64_t limit = scratchRetainLimit();
  const int64_t before = scratchBytesRetained();
  std::thread t([&] {
    const int64_t kept0 = scratchBytesRetained(), used0 = scratchBytesInUse();
    int64_t size = 0;
    {
      ScratchBuffer a(ScratchSlot::kKrylovBasis, 3 * kMiB, 64 * kMiB);
      size = static_cast<int64_t>(a.bytes());
      EXPECT_EQ(scratchBytesInUse(), used0 + size);
      EXPECT_EQ(scratchBytesRetained(), kept0);
    }
    EXPECT_EQ(scratchBytesInUse(), used0);
    EXPECT_EQ(scratchBytesRetained(), kept0 + size);  // kept for the next call
    {
      ScratchBuffer b(ScratchSlot::kKrylovBasis, kMiB, 64 * kMiB);  // takes the kept one
      EXPECT_EQ(scratchBytesRetained(), kept0);
      EXPECT_EQ(scratchBytesInUse(), used0 + size);
    }
    EXPECT_EQ(scratchBytesRetained(), kept0 + size);
    // Over the process-wide cap a returned buffer is freed.
    setScratchRetainLimit(kept0 + size + int64_t{kMiB});
    { ScratchBuffer c(ScratchSlot::kSupernodalSolve, 2 * kMiB, 64 * kMiB); }
    EXPECT_EQ(scratchBytesRetained(), kept0 + size);
    EXPECT_EQ(scratchBytesInUse(), used0);
    setScratchRetainLimit(limit);
    { ScratchBuffer d(ScratchSlot::kSupernodalSolve, 2 * kMiB, 64 * kMiB); }
    EXPECT_EQ(scratchBytesRetained(), kept0 + size + int64_t{2 * kMiB});
  });
  t.join();
  EXPECT_EQ(scratchBytesRetained(), before);  // the thread's buffers were freed with it
  EXPECT_EQ(scratchRetainLimit(), limit);
}

TEST(ScratchBuffer, SwapExchangesBuffers) {
  ScratchBuffer a(ScratchSlot::kKrylovBasis, kMiB, 64 * kMiB);
  ScratchBuffer b(ScratchSlot::kKrylovBasis, 2 * kMiB, 64 * kMiB);
  double* pa = a.data();
  double* pb = b.data();
  const size_t bb = b.bytes();
  a.swap(b);
  EXPECT_EQ(a.data(), pb);
  EXPECT_EQ(b.data(), pa);
  EXPECT_EQ(a.bytes(), bb);
}

}  // namespace
}  // namespace meshattn::geometry
