#include "worker/geometry/scratch_buffer.h"

#include <sys/mman.h>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cstdlib>
#include <new>
#include <utility>

namespace meshattn::geometry {
namespace {

constexpr size_t kHugePage = size_t{2} << 20;
constexpr int kSlots = 3;

std::atomic<int64_t> g_retained{0};
std::atomic<int64_t> g_in_use{0};
std::atomic<int64_t> g_retain_limit{int64_t{1} << 30};

struct Retained {
  double* data = nullptr;
  size_t bytes = 0;
  ~Retained() {
    g_retained -= static_cast<int64_t>(bytes);
    std::free(data);
  }
};

Retained& retained(ScratchSlot slot) {
  thread_local Retained slots[kSlots];
  return slots[static_cast<int>(slot)];
}

}  // namespace

int64_t scratchBytesRetained() { return g_retained.load(); }
int64_t scratchBytesInUse() { return g_in_use.load(); }
void setScratchRetainLimit(int64_t bytes) { g_retain_limit = std::max<int64_t>(0, bytes); }
int64_t scratchRetainLimit() { return g_retain_limit.load(); }

ScratchBuffer::ScratchBuffer(ScratchSlot slot, size_t bytes, size_t retain_bytes)
    : slot_(slot), retain_bytes_(retain_bytes) {
  Retained& kept = retained(slot);
  if (kept.data != nullptr && kept.bytes >= bytes) {
    data_ = std::exchange(kept.data, nullptr);
    bytes_ = std::exchange(kept.bytes, 0);
    g_retained -= static_cast<int64_t>(bytes_);
    g_in_use += static_cast<int64_t>(bytes_);
    return;
  }
  const bool huge = bytes >= kHugePage;
  const size_t alignment = huge ? kHugePage : 64;
  bytes_ = (std::max<size_t>(bytes, 1) + alignment - 1) / alignment * alignment;
  data_ = static_cast<double*>(std::aligned_alloc(alignment, bytes_));
  if (data_ == nullptr) throw std::bad_alloc();
  if (huge) ::madvise(data_, bytes_, MADV_HUGEPAGE);  // advice only: 4 KiB pages if refused
  g_in_use += static_cast<int64_t>(bytes_);
}

ScratchBuffer::~ScratchBuffer() {
  if (data_ == nullptr) return;
  g_in_use -= static_cast<int64_t>(bytes_);
  Retained& kept = retained(slot_);
  const int64_t gain = static_cast<int64_t>(bytes_) - static_cast<int64_t>(kept.bytes);
  if (bytes_ <= retain_bytes_ && gain > 0 && g_retained.load() + gain <= g_retain_limit.load()) {
    std::free(kept.data);
    kept.data = data_;
    kept.bytes = bytes_;
    g_retained += gain;
  } else {
    std::free(data_);
  }
}

void ScratchBuffer::swap(ScratchBuffer& other) {
  std::swap(data_, other.data_);
  std::swap(bytes_, other.bytes_);
  std::swap(retain_bytes_, other.retain_bytes_);
}

}  // namespace meshattn::geometry
