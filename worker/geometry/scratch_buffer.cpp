#include "worker/geometry/scratch_buffer.h"

#include <sys/mman.h>

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <new>
#include <utility>

namespace meshattn::geometry {
namespace {

constexpr size_t kHugePage = size_t{2} << 20;
constexpr int kSlots = 3;

struct Retained {
  double* data = nullptr;
  size_t bytes = 0;
  ~Retained() { std::free(data); }
};

Retained& retained(ScratchSlot slot) {
  thread_local Retained slots[kSlots];
  return slots[static_cast<int>(slot)];
}

}  // namespace

ScratchBuffer::ScratchBuffer(ScratchSlot slot, size_t bytes, size_t retain_bytes)
    : slot_(slot), retain_bytes_(retain_bytes) {
  Retained& kept = retained(slot);
  if (kept.data != nullptr && kept.bytes >= bytes) {
    data_ = std::exchange(kept.data, nullptr);
    bytes_ = std::exchange(kept.bytes, 0);
    return;
  }
  const bool huge = bytes >= kHugePage;
  const size_t alignment = huge ? kHugePage : 64;
  bytes_ = (std::max<size_t>(bytes, 1) + alignment - 1) / alignment * alignment;
  data_ = static_cast<double*>(std::aligned_alloc(alignment, bytes_));
  if (data_ == nullptr) throw std::bad_alloc();
  if (huge) ::madvise(data_, bytes_, MADV_HUGEPAGE);  // advice only: 4 KiB pages if refused
}

ScratchBuffer::~ScratchBuffer() {
  if (data_ == nullptr) return;
  Retained& kept = retained(slot_);
  if (bytes_ <= retain_bytes_ && bytes_ > kept.bytes) {
    std::free(kept.data);
    kept.data = data_;
    kept.bytes = bytes_;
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
