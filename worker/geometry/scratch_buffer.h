// ScratchBuffer: a large scratch array that the calling thread keeps from call to call.
//
// The eigensolver's Krylov basis (37 MB at 10k vertices) and the supernodal solve's workspace are
// written fresh on every call; allocated anew, every one of their pages is faulted in again on its
// first touch (`meshattn-bench operators` shows the cost as first_total_seconds against
// total_seconds).
// A ScratchBuffer takes the thread's retained buffer for its slot when that is large enough,
// returns it on destruction (kept up to `retain_bytes`), and asks for 2 MiB pages for large
// buffers. Worker threads are long-lived, so steady-state calls touch no new pages.
//
// What the threads keep between calls is counted process-wide (scratchBytesRetained, exported as
// a metric, and subtracted from the worker pool's memory budget) and capped in total
// (setScratchRetainLimit): a buffer returned over the cap is freed instead of kept.
#pragma once

#include <cstddef>
#include <cstdint>

namespace meshattn::geometry {

enum class ScratchSlot { kSupernodalSolve, kSupernodalSolveSecond, kKrylovBasis };

// Bytes kept by threads for later calls (not in use now), and bytes in use by live buffers.
int64_t scratchBytesRetained();
int64_t scratchBytesInUse();
// The most all threads together keep between calls; default 1 GiB. Lowering it frees nothing
// already kept; it applies as buffers are returned.
void setScratchRetainLimit(int64_t bytes);
int64_t scratchRetainLimit();

class ScratchBuffer {
 public:
  // At least `bytes`, 64-byte aligned, uninitialised. Throws std::bad_alloc.
  ScratchBuffer(ScratchSlot slot, size_t bytes, size_t retain_bytes);
  ~ScratchBuffer();
  ScratchBuffer(const ScratchBuffer&) = delete;
  ScratchBuffer& operator=(const ScratchBuffer&) = delete;

  double* data() const { return data_; }
  size_t bytes() const { return bytes_; }
  // Exchanges the buffers of two objects of the same slot.
  void swap(ScratchBuffer& other);

 private:
  ScratchSlot slot_;
  double* data_ = nullptr;
  size_t bytes_ = 0;
  size_t retain_bytes_ = 0;
};

}  // namespace meshattn::geometry
