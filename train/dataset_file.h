// Binary dataset files: a writer and a bounds-checked reader for plain values and Eigen arrays,
// the payloads of the datasets' disk caches (stored as checksummed files:
// worker/cache/checksummed_file.h).
#pragma once

#include <Eigen/Core>
#include <cstring>
#include <string>
#include <string_view>

namespace meshattn::train {

class DatasetWriter {
 public:
  template <typename T>
  void put(const T& v) {
    bytes_.append(reinterpret_cast<const char*>(&v), sizeof v);
  }
  // Rows, columns, then the values (Eigen's storage order).
  template <typename Derived>
  void putMatrix(const Eigen::PlainObjectBase<Derived>& m) {
    put(int64_t(m.rows()));
    put(int64_t(m.cols()));
    bytes_.append(reinterpret_cast<const char*>(m.data()), size_t(m.size()) * sizeof(typename Derived::Scalar));
  }
  const std::string& bytes() const { return bytes_; }

 private:
  std::string bytes_;
};

class DatasetReader {
 public:
  explicit DatasetReader(std::string_view bytes) : bytes_(bytes) {}
  template <typename T>
  T get() {
    T v{};
    take(&v, sizeof v);
    return v;
  }
  template <typename Matrix>
  void getMatrix(Matrix* m) {
    const int64_t rows = get<int64_t>(), cols = get<int64_t>();
    using Scalar = typename Matrix::Scalar;
    if (!ok_ || rows < 0 || cols < 0 || (cols > 0 && rows > int64_t(bytes_.size()) / cols / int64_t(sizeof(Scalar)))) {
      ok_ = false;
      return;
    }
    if ((Matrix::ColsAtCompileTime != Eigen::Dynamic && cols != Matrix::ColsAtCompileTime)) {
      ok_ = false;
      return;
    }
    m->resize(rows, cols);
    take(m->data(), size_t(rows * cols) * sizeof(Scalar));
  }
  bool ok() const { return ok_; }
  bool done() const { return at_ == bytes_.size(); }

 private:
  void take(void* p, size_t n) {
    if (!ok_ || at_ + n > bytes_.size()) {
      ok_ = false;
      return;
    }
    std::memcpy(p, bytes_.data() + at_, n);
    at_ += n;
  }
  std::string_view bytes_;
  size_t at_ = 0;
  bool ok_ = true;
};

}  // namespace meshattn::train
