#include "worker/cache/operator_serialization.h"

#include <cstring>

#include "absl/strings/str_cat.h"
#include "worker/cache/checksummed_file.h"

namespace meshattn::cache {
namespace {

constexpr char kMagic[8] = {'M', 'S', 'H', 'A', 'O', 'P', 'S', '\0'};
constexpr size_t kHeaderSize = 4 + 4 + 32;  // version, reserved, key

class Writer {
 public:
  template <typename T>
  void value(const T& v) {
    bytes_.append(reinterpret_cast<const char*>(&v), sizeof v);
  }
  void raw(const void* data, size_t size) { bytes_.append(static_cast<const char*>(data), size); }
  template <typename Derived>
  void dense(const Eigen::PlainObjectBase<Derived>& m) {
    value<int64_t>(m.rows());
    value<int64_t>(m.cols());
    raw(m.data(), sizeof(typename Derived::Scalar) * static_cast<size_t>(m.size()));
  }
  void sparse(const geometry::SparseMatrix& A) {
    geometry::SparseMatrix c = A;
    c.makeCompressed();
    value<int64_t>(c.rows());
    value<int64_t>(c.cols());
    value<int64_t>(c.nonZeros());
    raw(c.outerIndexPtr(), sizeof(int) * static_cast<size_t>(c.outerSize() + 1));
    raw(c.innerIndexPtr(), sizeof(int) * static_cast<size_t>(c.nonZeros()));
    raw(c.valuePtr(), sizeof(double) * static_cast<size_t>(c.nonZeros()));
  }
  std::string& bytes() { return bytes_; }

 private:
  std::string bytes_;
};

class Reader {
 public:
  explicit Reader(std::string_view bytes) : bytes_(bytes) {}
  template <typename T>
  bool value(T& v) {
    return raw(&v, sizeof v);
  }
  bool raw(void* out, size_t size) {
    if (size > bytes_.size() - pos_) return false;
    std::memcpy(out, bytes_.data() + pos_, size);
    pos_ += size;
    return true;
  }
  template <typename Derived>
  bool dense(Eigen::PlainObjectBase<Derived>& m) {
    int64_t rows = 0, cols = 0;
    if (!value(rows) || !value(cols) || rows < 0 || cols < 0) return false;
    if (Derived::ColsAtCompileTime != Eigen::Dynamic && cols != Derived::ColsAtCompileTime) return false;
    if (Derived::RowsAtCompileTime != Eigen::Dynamic && rows != Derived::RowsAtCompileTime) return false;
    const size_t size = sizeof(typename Derived::Scalar) * static_cast<size_t>(rows) * static_cast<size_t>(cols);
    if (size > bytes_.size() - pos_) return false;
    m.resize(rows, cols);
    return raw(m.data(), size);
  }
  bool sparse(geometry::SparseMatrix& A) {
    int64_t rows = 0, cols = 0, nnz = 0;
    if (!value(rows) || !value(cols) || !value(nnz) || rows < 0 || cols < 0 || nnz < 0) return false;
    const size_t need = sizeof(int) * static_cast<size_t>(cols + 1 + nnz) + sizeof(double) * static_cast<size_t>(nnz);
    if (need > bytes_.size() - pos_) return false;
    A.resize(rows, cols);
    A.resizeNonZeros(nnz);
    return raw(A.outerIndexPtr(), sizeof(int) * static_cast<size_t>(cols + 1)) &&
           raw(A.innerIndexPtr(), sizeof(int) * static_cast<size_t>(nnz)) &&
           raw(A.valuePtr(), sizeof(double) * static_cast<size_t>(nnz));
  }
  bool atEnd() const { return pos_ == bytes_.size(); }

 private:
  std::string_view bytes_;
  size_t pos_ = 0;
};

}  // namespace

std::optional<uint32_t> operatorEntryVersion(std::string_view prefix) {
  if (prefix.size() < kOperatorEntryPrefixBytes ||
      prefix.substr(0, sizeof kMagic) != std::string_view(kMagic, sizeof kMagic)) {
    return std::nullopt;
  }
  uint32_t version = 0;
  std::memcpy(&version, prefix.data() + sizeof kMagic, sizeof version);
  return version;
}

std::string encodeOperatorSet(const geometry::OperatorSet& ops, const Digest& key) {
  Writer payload;
  payload.value<int64_t>(ops.num_vertices);
  payload.dense(ops.faces);
  payload.dense(ops.edge_lengths);
  payload.value<double>(ops.mollification_epsilon);
  payload.dense(ops.face_areas);
  payload.sparse(ops.L);
  payload.dense(ops.M);
  payload.sparse(ops.G);
  payload.dense(ops.frames.normal);
  payload.dense(ops.frames.basis_x);
  payload.dense(ops.frames.basis_y);
  payload.sparse(ops.vertex_gradient.grad_x);
  payload.sparse(ops.vertex_gradient.grad_y);
  payload.dense(ops.eigenbasis.values);
  payload.dense(ops.eigenbasis.vectors);
  payload.value<int32_t>(ops.eigenbasis.basis_size);
  payload.value<int32_t>(ops.eigenbasis.solves);
  payload.value<double>(ops.eigenbasis.max_residual);
  payload.value<int64_t>(ops.eigenbasis.factor_nonzeros);
  payload.value<int32_t>(ops.eigenbasis.skipped_subtractions);
  const geometry::OperatorTimings& t = ops.timings;
  for (double s : {t.laplacian, t.mass, t.face_gradient, t.frames_gradients, t.eigenpairs}) payload.value(s);

  Writer header;
  header.value<uint32_t>(kOperatorFormatVersion);
  header.value<uint32_t>(0);
  header.raw(key.data(), key.size());
  return sealChecksummed(std::string_view(kMagic, sizeof kMagic), header.bytes() + payload.bytes());
}

absl::StatusOr<geometry::OperatorSet> decodeOperatorSet(std::string_view bytes, const Digest& expected_key) {
  absl::StatusOr<std::string_view> sealed =
      unsealChecksummed(bytes, std::string_view(kMagic, sizeof kMagic), "operator cache entry");
  if (!sealed.ok()) return sealed.status();
  if (sealed->size() < kHeaderSize) return absl::DataLossError("operator cache entry has no header");
  Reader header(sealed->substr(0, kHeaderSize));
  uint32_t version = 0, reserved = 0;
  Digest key{};
  header.value(version);
  header.value(reserved);
  header.raw(key.data(), key.size());
  if (version != kOperatorFormatVersion) {
    return absl::DataLossError(
        absl::StrCat("operator cache entry has format version ", version, ", expected ", kOperatorFormatVersion));
  }
  if (key != expected_key) return absl::DataLossError("operator cache entry belongs to another key");
  const std::string_view payload = sealed->substr(kHeaderSize);

  geometry::OperatorSet ops;
  Reader r(payload);
  double t[5] = {0, 0, 0, 0, 0};
  const bool ok =
      r.value(ops.num_vertices) && r.dense(ops.faces) && r.dense(ops.edge_lengths) &&
      r.value(ops.mollification_epsilon) && r.dense(ops.face_areas) && r.sparse(ops.L) && r.dense(ops.M) &&
      r.sparse(ops.G) && r.dense(ops.frames.normal) && r.dense(ops.frames.basis_x) && r.dense(ops.frames.basis_y) &&
      r.sparse(ops.vertex_gradient.grad_x) && r.sparse(ops.vertex_gradient.grad_y) && r.dense(ops.eigenbasis.values) &&
      r.dense(ops.eigenbasis.vectors) && r.value(ops.eigenbasis.basis_size) && r.value(ops.eigenbasis.solves) &&
      r.value(ops.eigenbasis.max_residual) && r.value(ops.eigenbasis.factor_nonzeros) &&
      r.value(ops.eigenbasis.skipped_subtractions) && r.raw(t, sizeof t) && r.atEnd();
  if (!ok) return absl::DataLossError("operator cache entry has a malformed payload");
  ops.timings = {t[0], t[1], t[2], t[3], t[4]};
  return ops;
}

}  // namespace meshattn::cache
