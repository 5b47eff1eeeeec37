// ParallelExceptions: an exception must not leave an OpenMP region (the process would terminate),
// so regions whose bodies can throw (allocations: std::bad_alloc; GeometryError) run each body
// through run(), which keeps the first exception, and call rethrow() after the region.
#pragma once

#include <exception>

namespace meshattn::geometry {

class ParallelExceptions {
 public:
  template <typename Fn>
  void run(Fn&& body) noexcept {
    try {
      body();
    } catch (...) {
#pragma omp critical(meshattn_parallel_exceptions)
      if (!error_) error_ = std::current_exception();
    }
  }
  void rethrow() const {
    if (error_) std::rethrow_exception(error_);
  }

 private:
  std::exception_ptr error_;
};

}  // namespace meshattn::geometry
