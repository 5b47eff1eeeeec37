#include "bench/peak_memory.h"

#include <malloc.h>

#include <chrono>

namespace meshattn::bench {

double allocatedMegabytes() {
  const struct mallinfo2 info = mallinfo2();
  return static_cast<double>(info.uordblks + info.hblkhd) / (1024.0 * 1024.0);
}

PeakMemory::PeakMemory() : start_(allocatedMegabytes()), peak_(start_) {
  sampler_ = std::thread([this] {
    while (running_.load()) {
      const double now = allocatedMegabytes();
      if (now > peak_.load()) peak_.store(now);
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
  });
}

PeakMemory::~PeakMemory() { stopMegabytes(); }

double PeakMemory::stopMegabytes() {
  if (running_.exchange(false)) sampler_.join();
  const double now = allocatedMegabytes();
  if (now > peak_.load()) peak_.store(now);
  return peak_.load() - start_;
}

}  // namespace meshattn::bench
