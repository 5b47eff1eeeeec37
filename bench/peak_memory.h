// PeakMemory: the peak heap memory in use during a piece of work above what was in use when it
// began, sampled from glibc's allocator statistics (mallinfo2: heap plus mmapped blocks in use) by
// a background thread every millisecond. Resident size cannot attribute a peak to one case: freed
// heap stays resident and is reused, and ru_maxrss only ever grows.
#pragma once

#include <atomic>
#include <thread>

namespace meshattn::bench {

// Bytes the allocator has handed out and not taken back, in MiB.
double allocatedMegabytes();

class PeakMemory {
 public:
  PeakMemory();  // starts sampling
  ~PeakMemory();
  double stopMegabytes();  // peak minus the starting allocation, in MiB

 private:
  double start_;
  std::atomic<double> peak_;
  std::atomic<bool> running_{true};
  std::thread sampler_;
};

}  // namespace meshattn::bench
