#include "worker/geometry/mesh_parsers.h"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstring>
#include <string>

#include "absl/strings/str_cat.h"

namespace meshattn::geometry {
namespace {

// Elements (lines, vertices, faces) between two calls of the check point.
constexpr int64_t kCheckInterval = 1 << 15;
// A PLY header longer than this is refused: real headers are a few hundred bytes.
constexpr size_t kMaxPlyHeaderBytes = 64 * 1024;
constexpr size_t kMaxPlyElements = 64;
constexpr size_t kMaxPlyProperties = 256;

absl::Status invalid(std::string message) { return absl::InvalidArgumentError(std::move(message)); }

// Counts elements and calls the check point every kCheckInterval of them.
class Ticker {
 public:
  explicit Ticker(const CheckPoint& check) : check_(check) {}
  absl::Status tick() {
    if (++count_ % kCheckInterval != 0 || !check_) return absl::OkStatus();
    return check_();
  }

 private:
  const CheckPoint& check_;
  int64_t count_ = 0;
};

bool isSpace(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\f' || c == '\v'; }

// The next whitespace-separated token of `s`, removed from it; empty at the end.
std::string_view nextToken(std::string_view& s) {
  size_t b = 0;
  while (b < s.size() && isSpace(s[b])) ++b;
  size_t e = b;
  while (e < s.size() && !isSpace(s[e])) ++e;
  std::string_view token = s.substr(b, e - b);
  s.remove_prefix(e);
  return token;
}

// Locale-independent, allocation-free number parsing of a whole token. Rejects partial tokens
// ("1x"), overflow and, for doubles, nothing else: callers check finiteness themselves.
bool parseDouble(std::string_view token, double* out) {
  if (!token.empty() && token[0] == '+') token.remove_prefix(1);
  if (token.empty()) return false;
  const auto [end, ec] = std::from_chars(token.data(), token.data() + token.size(), *out);
  return ec == std::errc() && end == token.data() + token.size();
}

bool parseInt(std::string_view token, int64_t* out) {
  if (!token.empty() && token[0] == '+') token.remove_prefix(1);
  if (token.empty()) return false;
  const auto [end, ec] = std::from_chars(token.data(), token.data() + token.size(), *out);
  return ec == std::errc() && end == token.data() + token.size();
}

// Lines of a text file, with their 1-based numbers; '\r' before '\n' is dropped.
class LineReader {
 public:
  explicit LineReader(std::string_view bytes) : rest_(bytes) {}
  bool next(std::string_view* line) {
    if (rest_.empty()) return false;
    size_t end = rest_.find('\n');
    if (end == std::string_view::npos) end = rest_.size();
    *line = rest_.substr(0, end);
    if (!line->empty() && line->back() == '\r') line->remove_suffix(1);
    rest_.remove_prefix(std::min(end + 1, rest_.size()));
    ++number_;
    return true;
  }
  int64_t number() const { return number_; }
  std::string_view rest() const { return rest_; }

 private:
  std::string_view rest_;
  int64_t number_ = 0;
};

std::string_view stripComment(std::string_view line) {
  const size_t hash = line.find('#');
  return hash == std::string_view::npos ? line : line.substr(0, hash);
}

// Accumulates the soup and enforces the vertex and triangle limits as elements arrive.
class SoupBuilder {
 public:
  explicit SoupBuilder(const MeshLimits& limits) : limits_(limits) {}

  absl::Status addVertex(double x, double y, double z) {
    if (vertexCount() >= limits_.max_vertices) return exceeded();
    soup_.positions.insert(soup_.positions.end(), {x, y, z});
    return absl::OkStatus();
  }
  // A polygon of `corners` indices (already 0-based, range-checked at the end), fan-triangulated.
  absl::Status addPolygon(const int64_t* corners, size_t n) {
    if (n < 3) return invalid(absl::StrCat("face ", faces_, " has ", n, " corners; a face needs at least 3"));
    if (triangleCount() + static_cast<int64_t>(n - 2) > limits_.max_faces) return exceeded();
    if (n > 3) ++soup_.polygons_triangulated;
    for (size_t k = 1; k + 1 < n; ++k) {
      soup_.triangles.insert(soup_.triangles.end(), {corners[0], corners[k], corners[k + 1]});
      soup_.triangle_face.push_back(faces_);
    }
    ++faces_;
    return absl::OkStatus();
  }
  void reserve(int64_t vertices, int64_t triangles) {
    soup_.positions.reserve(static_cast<size_t>(std::min(vertices, limits_.max_vertices)) * 3);
    soup_.triangles.reserve(static_cast<size_t>(std::min(triangles, limits_.max_faces)) * 3);
    soup_.triangle_face.reserve(static_cast<size_t>(std::min(triangles, limits_.max_faces)));
  }
  int64_t vertexCount() const { return static_cast<int64_t>(soup_.positions.size() / 3); }
  int64_t triangleCount() const { return static_cast<int64_t>(soup_.triangles.size() / 3); }
  int64_t faceCount() const { return faces_; }

  absl::Status exceeded() const {
    return invalid(
        absl::StrCat("exceeds the limits of ", limits_.max_vertices, " vertices or ", limits_.max_faces, " faces"));
  }

  // The soup, after checking that there is something and that every index is in range.
  absl::StatusOr<MeshSoup> finish() && {
    const int64_t nv = vertexCount();
    if (nv == 0) return invalid("has no vertices");
    if (soup_.triangles.empty()) {
      return invalid(absl::StrCat("has ", nv, " vertices but no faces with at least 3 corners"));
    }
    for (size_t i = 0; i < soup_.triangles.size(); ++i) {
      const int64_t v = soup_.triangles[i];
      if (v < 0 || v >= nv) {
        return invalid(absl::StrCat("face ", i / 3, " references vertex ", v, " but the mesh has ", nv, " vertices"));
      }
    }
    soup_.file_faces = faces_;
    return std::move(soup_);
  }

 private:
  MeshLimits limits_;
  MeshSoup soup_;
  int64_t faces_ = 0;
};

bool allFinite(double x, double y, double z) { return std::isfinite(x) && std::isfinite(y) && std::isfinite(z); }

// Reads three finite coordinates from the front of `rest`.
bool readPoint(std::string_view& rest, double p[3]) {
  for (int c = 0; c < 3; ++c) {
    if (!parseDouble(nextToken(rest), &p[c]) || !std::isfinite(p[c])) return false;
  }
  return true;
}

// ---------------------------------------------------------------------------------------------
// OBJ: "v x y z [w | r g b]" and "f a b c ..." with corners "v", "v/t", "v//n" or "v/t/n", 1-based
// or negative (relative to the vertices so far). Every other statement (vt, vn, g, o, s, usemtl,
// mtllib, l, ...) is ignored; nothing is opened.

absl::Status objLineError(const LineReader& lines, std::string_view line, const std::string& problem) {
  return invalid(absl::StrCat("line ", lines.number(), " ", quoteInput(line), " ", problem));
}

// Calls fn(lines, line) for every line, and the check point every kCheckInterval lines; stops at
// the first non-OK status.
template <typename Fn>
absl::Status forEachLine(std::string_view bytes, const CheckPoint& check, Fn&& fn) {
  Ticker ticker(check);
  LineReader lines(bytes);
  std::string_view line;
  while (lines.next(&line)) {
    if (absl::Status s = ticker.tick(); !s.ok()) return s;
    if (absl::Status s = fn(lines, line); !s.ok()) return s;
  }
  return absl::OkStatus();
}

// One "f" line; `rest` is what follows the keyword.
absl::Status parseObjFace(const LineReader& lines, std::string_view line, std::string_view rest, SoupBuilder& soup,
                          std::vector<int64_t>& corners) {
  corners.clear();
  for (std::string_view token = nextToken(rest); !token.empty(); token = nextToken(rest)) {
    int64_t index = 0;
    if (!parseInt(token.substr(0, token.find('/')), &index) || index == 0) {
      return objLineError(lines, line,
                          absl::StrCat("has corner ", quoteInput(token), ", not a vertex index (1-based or negative)"));
    }
    if (index < 0) {
      index += soup.vertexCount();  // -1 is the last vertex so far
      if (index < 0) return objLineError(lines, line, "has a relative corner before the first vertex");
    } else {
      index -= 1;
    }
    corners.push_back(index);
  }
  if (corners.size() < 3) return objLineError(lines, line, "is a face of fewer than 3 corners");
  return soup.addPolygon(corners.data(), corners.size());
}

}  // namespace

absl::StatusOr<MeshSoup> parseObj(std::string_view bytes, const MeshLimits& limits, const CheckPoint& check) {
  SoupBuilder soup(limits);
  std::vector<int64_t> corners;
  const absl::Status s = forEachLine(bytes, check, [&](const LineReader& lines, std::string_view line) {
    std::string_view rest = stripComment(line);
    const std::string_view keyword = nextToken(rest);
    if (keyword == "v") {
      double p[3];
      if (!readPoint(rest, p)) return objLineError(lines, line, "has non-finite or missing coordinates");
      return soup.addVertex(p[0], p[1], p[2]);
    }
    if (keyword == "f") return parseObjFace(lines, line, rest, soup, corners);
    return absl::OkStatus();
  });
  if (!s.ok()) return s;
  return std::move(soup).finish();
}

// ---------------------------------------------------------------------------------------------
// OFF: an optional keyword ([ST][C][N]OFF, "BINARY" after it for the binary variant), the counts
// "#V #F [#E]", #V vertex lines (three coordinates, then colours or normals that are ignored),
// #F face lines "n i1 ... in [colour]". '#' starts a comment anywhere.

namespace {

// The next line with content (comments removed), or false at the end.
bool nextContentLine(LineReader& lines, std::string_view* content) {
  std::string_view line;
  while (lines.next(&line)) {
    std::string_view c = stripComment(line);
    std::string_view probe = c;
    if (!nextToken(probe).empty()) {
      *content = c;
      return true;
    }
  }
  return false;
}

bool isOffKeyword(std::string_view token) {
  if (token.size() < 3 || token.substr(token.size() - 3) != "OFF") return false;
  for (char c : token.substr(0, token.size() - 3)) {
    if (std::strchr("STCN4n", c) == nullptr) return false;
  }
  return true;
}

// Big-endian reads for binary OFF, bounds-checked.
class BigEndianCursor {
 public:
  explicit BigEndianCursor(std::string_view bytes) : bytes_(bytes) {}
  bool readInt(int64_t* v) {
    uint32_t u;
    if (!readWord(&u)) return false;
    *v = static_cast<int32_t>(u);
    return true;
  }
  bool readFloat(double* v) {
    uint32_t u;
    if (!readWord(&u)) return false;
    float f;
    std::memcpy(&f, &u, 4);
    *v = f;
    return true;
  }
  int64_t remaining() const { return static_cast<int64_t>(bytes_.size() - pos_); }

 private:
  bool readWord(uint32_t* u) {
    if (remaining() < 4) return false;
    const auto* b = reinterpret_cast<const unsigned char*>(bytes_.data() + pos_);
    *u = (uint32_t{b[0]} << 24) | (uint32_t{b[1]} << 16) | (uint32_t{b[2]} << 8) | uint32_t{b[3]};
    pos_ += 4;
    return true;
  }
  std::string_view bytes_;
  size_t pos_ = 0;
};

absl::Status checkDeclared(int64_t vertices, int64_t faces, const MeshLimits& limits, int64_t min_vertex_bytes,
                           int64_t min_face_bytes, int64_t available) {
  if (vertices < 0 || faces < 0) {
    return invalid(absl::StrCat("header declares ", vertices, " vertices and ", faces, " faces"));
  }
  if (vertices > limits.max_vertices || faces > limits.max_faces) {
    return invalid(absl::StrCat("header declares ", vertices, " vertices and ", faces, " faces, over the limits of ",
                                limits.max_vertices, " and ", limits.max_faces));
  }
  if (vertices * min_vertex_bytes + faces * min_face_bytes > available) {
    return invalid(absl::StrCat("header declares ", vertices, " vertices and ", faces, " faces but the data has only ",
                                available, " bytes"));
  }
  return absl::OkStatus();
}

absl::StatusOr<MeshSoup> parseBinaryOff(std::string_view body, const MeshLimits& limits, const CheckPoint& check) {
  BigEndianCursor in(body);
  int64_t nv = 0, nf = 0, ne = 0;
  if (!in.readInt(&nv) || !in.readInt(&nf) || !in.readInt(&ne)) return invalid("binary OFF: the counts are cut off");
  if (absl::Status s = checkDeclared(nv, nf, limits, 12, 8, in.remaining()); !s.ok()) return s;
  SoupBuilder soup(limits);
  soup.reserve(nv, nf);
  Ticker ticker(check);
  for (int64_t i = 0; i < nv; ++i) {
    if (absl::Status s = ticker.tick(); !s.ok()) return s;
    double p[3];
    if (!in.readFloat(&p[0]) || !in.readFloat(&p[1]) || !in.readFloat(&p[2])) {
      return invalid(absl::StrCat("binary OFF: vertex ", i, " is cut off"));
    }
    if (!allFinite(p[0], p[1], p[2])) return invalid(absl::StrCat("vertex ", i, " has a non-finite coordinate"));
    if (absl::Status s = soup.addVertex(p[0], p[1], p[2]); !s.ok()) return s;
  }
  std::vector<int64_t> corners;
  for (int64_t f = 0; f < nf; ++f) {
    if (absl::Status s = ticker.tick(); !s.ok()) return s;
    int64_t n = 0, colors = 0;
    if (!in.readInt(&n)) return invalid(absl::StrCat("binary OFF: face ", f, " is cut off"));
    if (n < 0 || n > in.remaining() / 4) {
      return invalid(
          absl::StrCat("binary OFF: face ", f, " declares ", n, " corners but only ", in.remaining(), " bytes remain"));
    }
    corners.resize(static_cast<size_t>(n));
    for (int64_t& c : corners) in.readInt(&c);
    if (!in.readInt(&colors) || colors < 0 || colors > in.remaining() / 4) {
      return invalid(absl::StrCat("binary OFF: face ", f, " has a bad colour count"));
    }
    for (int64_t k = 0; k < colors; ++k) {
      double ignored;
      in.readFloat(&ignored);
    }
    if (absl::Status s = soup.addPolygon(corners.data(), corners.size()); !s.ok()) return s;
  }
  return std::move(soup).finish();
}

// The counts "#V #F [#E]" from the rest of the keyword line and, if needed, the next lines.
absl::Status readOffCounts(std::string_view rest, LineReader& lines, int64_t* nv, int64_t* nf) {
  int64_t counts[2];
  int found = 0;
  while (found < 2) {
    for (std::string_view t = nextToken(rest); !t.empty() && found < 2; t = nextToken(rest)) {
      if (!parseInt(t, &counts[found])) return invalid(absl::StrCat("the counts line has ", quoteInput(t)));
      ++found;
    }
    if (found < 2 && !nextContentLine(lines, &rest)) return invalid("the counts of vertices and faces are missing");
  }
  *nv = counts[0];
  *nf = counts[1];
  return absl::OkStatus();
}

absl::Status parseOffFace(std::string_view rest, int64_t f, SoupBuilder& soup, std::vector<int64_t>& corners) {
  int64_t n = 0;
  if (!parseInt(nextToken(rest), &n)) return invalid(absl::StrCat("face ", f, " does not start with a corner count"));
  // The corners are on the face's line: a count larger than the line cannot be satisfied.
  if (n < 0 || n > static_cast<int64_t>(rest.size() + 1) / 2) {
    return invalid(absl::StrCat("face ", f, " declares ", n, " corners but its line is ", rest.size(), " bytes"));
  }
  corners.resize(static_cast<size_t>(n));
  for (int64_t k = 0; k < n; ++k) {
    if (!parseInt(nextToken(rest), &corners[k]))
      return invalid(absl::StrCat("face ", f, " has fewer than ", n, " corners"));
  }
  return soup.addPolygon(corners.data(), corners.size());
}

}  // namespace

absl::StatusOr<MeshSoup> parseOff(std::string_view bytes, const MeshLimits& limits, const CheckPoint& check) {
  LineReader lines(bytes);
  std::string_view first;
  if (!nextContentLine(lines, &first)) return invalid("has only comments");
  std::string_view rest = first;
  std::string_view keyword = nextToken(rest);
  if (isOffKeyword(keyword)) {
    if (keyword.find_first_of("4n") != std::string_view::npos) {
      return invalid(absl::StrCat("is ", quoteInput(keyword), ": only three-dimensional OFF is supported"));
    }
    std::string_view probe = rest;
    if (nextToken(probe) == "BINARY") {
      if (keyword != "OFF")
        return invalid(absl::StrCat("binary ", quoteInput(keyword), " is not supported (OFF only)"));
      return parseBinaryOff(lines.rest(), limits, check);
    }
  } else {
    int64_t ignored;
    if (!parseInt(keyword, &ignored)) {
      return invalid(absl::StrCat("not a valid OFF file: it starts with ", quoteInput(keyword)));
    }
    rest = first;  // headerless OFF: the first line holds the counts
  }
  int64_t nv = 0, nf = 0;
  if (absl::Status s = readOffCounts(rest, lines, &nv, &nf); !s.ok()) return s;
  if (absl::Status s = checkDeclared(nv, nf, limits, 3, 4, static_cast<int64_t>(bytes.size())); !s.ok()) return s;
  SoupBuilder soup(limits);
  soup.reserve(nv, nf);
  Ticker ticker(check);
  std::string_view line;
  for (int64_t i = 0; i < nv; ++i) {
    if (absl::Status s = ticker.tick(); !s.ok()) return s;
    if (!nextContentLine(lines, &line)) {
      return invalid(absl::StrCat("is truncated: the header declares ", nv, " vertices but the data has ", i));
    }
    double p[3];
    if (!readPoint(line, p)) {
      return invalid(absl::StrCat("vertex ", i, " (line ", lines.number(), ") has non-finite or missing coordinates"));
    }
    if (absl::Status s = soup.addVertex(p[0], p[1], p[2]); !s.ok()) return s;
  }
  std::vector<int64_t> corners;
  for (int64_t f = 0; f < nf; ++f) {
    if (absl::Status s = ticker.tick(); !s.ok()) return s;
    if (!nextContentLine(lines, &line)) {
      return invalid(absl::StrCat("is truncated: the header declares ", nf, " faces but the data has ", f));
    }
    if (absl::Status s = parseOffFace(line, f, soup, corners); !s.ok()) return s;
  }
  return std::move(soup).finish();
}

// ---------------------------------------------------------------------------------------------
// PLY: a header of elements and their properties, then the body in ASCII or binary. "vertex"
// gives x, y, z; "face" gives a list property (vertex_indices, vertex_index, or its only list);
// every other element and property is skipped with the same bounds checks.

namespace {

enum class PlyType { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };

bool parsePlyType(std::string_view name, PlyType* type) {
  static constexpr std::pair<std::string_view, PlyType> kNames[] = {
      {"char", PlyType::kInt8},      {"int8", PlyType::kInt8},       {"uchar", PlyType::kUint8},
      {"uint8", PlyType::kUint8},    {"short", PlyType::kInt16},     {"int16", PlyType::kInt16},
      {"ushort", PlyType::kUint16},  {"uint16", PlyType::kUint16},   {"int", PlyType::kInt32},
      {"int32", PlyType::kInt32},    {"uint", PlyType::kUint32},     {"uint32", PlyType::kUint32},
      {"float", PlyType::kFloat32},  {"float32", PlyType::kFloat32}, {"double", PlyType::kFloat64},
      {"float64", PlyType::kFloat64}};
  for (const auto& [n, t] : kNames) {
    if (n == name) {
      *type = t;
      return true;
    }
  }
  return false;
}

int64_t sizeOf(PlyType t) {
  static constexpr int64_t kSizes[] = {1, 1, 2, 2, 4, 4, 4, 8};  // in the enum's order
  return kSizes[static_cast<int>(t)];
}

bool isInteger(PlyType t) { return t != PlyType::kFloat32 && t != PlyType::kFloat64; }

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::kFloat32;  // the value type (of the items, for a list)
  bool is_list = false;
  PlyType count_type = PlyType::kUint8;
};

struct PlyElement {
  std::string name;
  int64_t count = 0;
  std::vector<PlyProperty> properties;
};

enum class PlyEncodingKind { kAscii, kLittleEndian, kBigEndian };

struct PlyHeader {
  PlyEncodingKind encoding = PlyEncodingKind::kAscii;
  std::vector<PlyElement> elements;
  size_t body_offset = 0;
};

absl::Status parsePlyHeaderLine(std::string_view line, PlyHeader& header, bool* format_seen) {
  std::string_view rest = line;
  const std::string_view keyword = nextToken(rest);
  if (keyword.empty() || keyword == "comment" || keyword == "obj_info") return absl::OkStatus();
  if (keyword == "format") {
    const std::string_view encoding = nextToken(rest);
    if (encoding == "ascii") {
      header.encoding = PlyEncodingKind::kAscii;
    } else if (encoding == "binary_little_endian") {
      header.encoding = PlyEncodingKind::kLittleEndian;
    } else if (encoding == "binary_big_endian") {
      header.encoding = PlyEncodingKind::kBigEndian;
    } else {
      return invalid(absl::StrCat("unknown PLY format ", quoteInput(encoding)));
    }
    *format_seen = true;
    return absl::OkStatus();
  }
  if (keyword == "element") {
    if (header.elements.size() >= kMaxPlyElements) return invalid("the PLY header declares too many elements");
    PlyElement element;
    element.name = std::string(nextToken(rest).substr(0, 64));
    if (!parseInt(nextToken(rest), &element.count) || element.count < 0) {
      return invalid(absl::StrCat("element ", quoteInput(element.name), " has no valid count"));
    }
    header.elements.push_back(std::move(element));
    return absl::OkStatus();
  }
  if (keyword == "property") {
    if (header.elements.empty()) return invalid("a PLY property comes before any element");
    PlyElement& element = header.elements.back();
    if (element.properties.size() >= kMaxPlyProperties) return invalid("a PLY element declares too many properties");
    PlyProperty p;
    std::string_view type = nextToken(rest);
    if (type == "list") {
      p.is_list = true;
      const std::string_view count_type = nextToken(rest);
      if (!parsePlyType(count_type, &p.count_type) || !isInteger(p.count_type)) {
        return invalid(absl::StrCat("PLY list count type ", quoteInput(count_type), " is not an integer type"));
      }
      type = nextToken(rest);
    }
    if (!parsePlyType(type, &p.type)) return invalid(absl::StrCat("unknown PLY property type ", quoteInput(type)));
    p.name = std::string(nextToken(rest).substr(0, 64));
    element.properties.push_back(std::move(p));
    return absl::OkStatus();
  }
  return absl::OkStatus();  // lines of no known keyword are skipped, as other readers do (Blender 2.47 wrote one)
}

absl::StatusOr<PlyHeader> parsePlyHeader(std::string_view bytes) {
  LineReader lines(bytes.substr(0, std::min(bytes.size(), kMaxPlyHeaderBytes)));
  std::string_view line;
  if (!lines.next(&line) || line != "ply") return invalid("not a valid PLY file: the first line is not \"ply\"");
  PlyHeader header;
  bool format_seen = false;
  while (lines.next(&line)) {
    if (line == "end_header" || line.rfind("end_header ", 0) == 0) {
      if (!format_seen) return invalid("the PLY header has no format line");
      header.body_offset = std::min(bytes.size(), kMaxPlyHeaderBytes) - lines.rest().size();
      return header;
    }
    if (absl::Status s = parsePlyHeaderLine(line, header, &format_seen); !s.ok()) return s;
  }
  return invalid(absl::StrCat("the PLY header has no end_header line within its first ", kMaxPlyHeaderBytes,
                              " bytes (a truncated upload?)"));
}

// A value of type T from its little-endian bytes.
template <typename T>
double decode(const unsigned char* bytes) {
  T v;
  std::memcpy(&v, bytes, sizeof v);
  return static_cast<double>(v);
}

// A value of each PlyType from its bytes, in the enum's order.
double decodeAs(PlyType type, const unsigned char* bytes) {
  using Decoder = double (*)(const unsigned char*);
  static constexpr Decoder kDecoders[] = {decode<int8_t>,  decode<uint8_t>,  decode<int16_t>, decode<uint16_t>,
                                          decode<int32_t>, decode<uint32_t>, decode<float>,   decode<double>};
  return kDecoders[static_cast<int>(type)](bytes);
}

// Reads property values of the body, ASCII or binary, with every read bounds-checked.
class PlyBodyReader {
 public:
  PlyBodyReader(std::string_view body, PlyEncodingKind encoding) : body_(body), encoding_(encoding) {}

  bool read(PlyType type, double* value) {
    if (encoding_ == PlyEncodingKind::kAscii) return parseDouble(nextToken(body_), value);
    return readBinary(type, value);
  }
  // An integer value (list counts, indices); refuses a non-integral ASCII value.
  bool readInt(PlyType type, int64_t* value) {
    if (encoding_ == PlyEncodingKind::kAscii) return parseInt(nextToken(body_), value);
    double d = 0.0;
    if (!readBinary(type, &d) || !(std::fabs(d) < 9e18)) return false;  // a float "index" may be NaN
    *value = static_cast<int64_t>(d);
    return true;
  }
  // The least number of bytes a value of `type` can take.
  int64_t minBytes(PlyType type) const { return encoding_ == PlyEncodingKind::kAscii ? 1 : sizeOf(type); }
  int64_t remaining() const { return static_cast<int64_t>(body_.size()); }

 private:
  bool readBinary(PlyType type, double* value) {
    const int64_t n = sizeOf(type);
    if (remaining() < n) return false;
    unsigned char b[8];
    std::memcpy(b, body_.data(), static_cast<size_t>(n));
    body_.remove_prefix(static_cast<size_t>(n));
    if (encoding_ == PlyEncodingKind::kBigEndian) std::reverse(b, b + n);
    *value = decodeAs(type, b);
    return true;
  }

  std::string_view body_;
  PlyEncodingKind encoding_;
};

// Which property of an element plays which role.
struct PlyRoles {
  int x = -1, y = -1, z = -1;  // vertex coordinates
  int indices = -1;            // the face's corner list
};

PlyRoles rolesOf(const PlyElement& e) {
  PlyRoles r;
  int lists = 0, any_list = -1;
  for (int i = 0; i < static_cast<int>(e.properties.size()); ++i) {
    const PlyProperty& p = e.properties[i];
    if (!p.is_list && p.name == "x") r.x = i;
    if (!p.is_list && p.name == "y") r.y = i;
    if (!p.is_list && p.name == "z") r.z = i;
    if (p.is_list) {
      ++lists;
      any_list = i;
      if (p.name == "vertex_indices" || p.name == "vertex_index") r.indices = i;
    }
  }
  if (r.indices < 0 && lists == 1) r.indices = any_list;
  return r;
}

absl::Status checkElementFits(const PlyElement& e, const PlyBodyReader& body) {
  int64_t min_bytes = 0;
  for (const PlyProperty& p : e.properties) min_bytes += body.minBytes(p.is_list ? p.count_type : p.type);
  if (min_bytes > 0 && e.count > body.remaining() / min_bytes + 1) {
    return invalid(absl::StrCat("the header declares ", e.count, " ", quoteInput(e.name), " elements but the body has ",
                                body.remaining(), " bytes"));
  }
  return absl::OkStatus();
}

// One element instance: every property read (lists bounded by the bytes left); the vertex's point
// or the face's corners kept.
absl::Status readPlyInstance(const PlyElement& e, const PlyRoles& roles, int64_t index, PlyBodyReader& body,
                             double point[3], std::vector<int64_t>& corners) {
  for (int i = 0; i < static_cast<int>(e.properties.size()); ++i) {
    const PlyProperty& p = e.properties[i];
    if (!p.is_list) {
      double v;
      if (!body.read(p.type, &v)) return invalid(absl::StrCat(e.name, " ", index, " is cut off or malformed"));
      if (i == roles.x) point[0] = v;
      if (i == roles.y) point[1] = v;
      if (i == roles.z) point[2] = v;
      continue;
    }
    int64_t n = 0;
    if (!body.readInt(p.count_type, &n)) return invalid(absl::StrCat(e.name, " ", index, " has no list count"));
    if (n < 0 || n > body.remaining() / body.minBytes(p.type)) {
      return invalid(absl::StrCat(e.name, " ", index, " declares a list of ", n, " values but only ", body.remaining(),
                                  " bytes remain"));
    }
    const bool keep = i == roles.indices;
    if (keep) corners.resize(static_cast<size_t>(n));
    for (int64_t k = 0; k < n; ++k) {
      int64_t v;
      if (!body.readInt(p.type, &v)) return invalid(absl::StrCat(e.name, " ", index, " has a malformed list value"));
      if (keep) corners[k] = v;
    }
  }
  return absl::OkStatus();
}

absl::Status readPlyElement(const PlyElement& e, PlyBodyReader& body, SoupBuilder& soup, Ticker& ticker) {
  if (absl::Status s = checkElementFits(e, body); !s.ok()) return s;
  if (e.properties.empty()) return absl::OkStatus();  // nothing to read, whatever the count
  const PlyRoles roles = rolesOf(e);
  const bool is_vertex = e.name == "vertex", is_face = e.name == "face";
  if (is_vertex && (roles.x < 0 || roles.y < 0 || roles.z < 0)) return invalid("the vertex element lacks x, y or z");
  if (is_face && roles.indices < 0) return invalid("the face element has no vertex_indices list");
  if (is_vertex && e.count > 0) soup.reserve(e.count, 0);
  std::vector<int64_t> corners;
  for (int64_t i = 0; i < e.count; ++i) {
    if (absl::Status s = ticker.tick(); !s.ok()) return s;
    double p[3] = {0, 0, 0};
    if (absl::Status s = readPlyInstance(e, roles, i, body, p, corners); !s.ok()) return s;
    if (is_vertex) {
      if (!allFinite(p[0], p[1], p[2])) return invalid(absl::StrCat("vertex ", i, " has a non-finite coordinate"));
      if (absl::Status s = soup.addVertex(p[0], p[1], p[2]); !s.ok()) return s;
    } else if (is_face) {
      if (absl::Status s = soup.addPolygon(corners.data(), corners.size()); !s.ok()) return s;
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<MeshSoup> parsePly(std::string_view bytes, const MeshLimits& limits, const CheckPoint& check) {
  absl::StatusOr<PlyHeader> header = parsePlyHeader(bytes);
  if (!header.ok()) return header.status();
  for (const PlyElement& e : header->elements) {
    if (e.name == "vertex" && e.count > limits.max_vertices) {
      return invalid(absl::StrCat("header declares ", e.count, " vertices, over the limit of ", limits.max_vertices));
    }
    if (e.name == "face" && e.count > limits.max_faces) {
      return invalid(absl::StrCat("header declares ", e.count, " faces, over the limit of ", limits.max_faces));
    }
  }
  PlyBodyReader body(bytes.substr(header->body_offset), header->encoding);
  SoupBuilder soup(limits);
  Ticker ticker(check);
  for (const PlyElement& e : header->elements) {
    if (absl::Status s = readPlyElement(e, body, soup, ticker); !s.ok()) return s;
  }
  return std::move(soup).finish();
}

// ---------------------------------------------------------------------------------------------
// STL: binary (80-byte header, uint32 count, 50 bytes per triangle) or ASCII ("solid", facets of
// "vertex x y z" lines between "outer loop" and "endloop"). A file that starts with "solid" but
// whose size is exactly that of a binary STL of its count is binary (several exporters do that).

namespace {

absl::StatusOr<MeshSoup> parseBinaryStl(std::string_view bytes, const MeshLimits& limits, const CheckPoint& check) {
  uint32_t count = 0;
  std::memcpy(&count, bytes.data() + 80, 4);
  const uint64_t need = 84 + 50 * uint64_t{count};
  if (need > bytes.size()) {
    return invalid(absl::StrCat("binary STL declares ", count, " triangles but has only ", bytes.size(), " bytes"));
  }
  if (3 * int64_t{count} > limits.max_vertices || int64_t{count} > limits.max_faces) {
    return invalid(absl::StrCat("binary STL declares ", count, " triangles, over the limits of ", limits.max_vertices,
                                " vertices and ", limits.max_faces, " faces"));
  }
  SoupBuilder soup(limits);
  soup.reserve(3 * int64_t{count}, count);
  Ticker ticker(check);
  for (uint32_t t = 0; t < count; ++t) {
    if (absl::Status s = ticker.tick(); !s.ok()) return s;
    float v[9];
    std::memcpy(v, bytes.data() + 84 + 50 * size_t{t} + 12, sizeof v);
    for (int c = 0; c < 3; ++c) {
      if (!allFinite(v[3 * c], v[3 * c + 1], v[3 * c + 2])) {
        return invalid(absl::StrCat("triangle ", t, " has a non-finite coordinate"));
      }
      if (absl::Status s = soup.addVertex(v[3 * c], v[3 * c + 1], v[3 * c + 2]); !s.ok()) return s;
    }
    const int64_t corners[3] = {3 * int64_t{t}, 3 * int64_t{t} + 1, 3 * int64_t{t} + 2};
    if (absl::Status s = soup.addPolygon(corners, 3); !s.ok()) return s;
  }
  return std::move(soup).finish();
}

absl::StatusOr<MeshSoup> parseAsciiStl(std::string_view bytes, const MeshLimits& limits, const CheckPoint& check) {
  SoupBuilder soup(limits);
  std::vector<int64_t> corners;
  const absl::Status s = forEachLine(bytes, check, [&](const LineReader& lines, std::string_view line) {
    std::string_view rest = line;
    const std::string_view keyword = nextToken(rest);
    if (keyword == "vertex") {
      double p[3];
      if (!readPoint(rest, p)) return objLineError(lines, line, "has non-finite or missing coordinates");
      corners.push_back(soup.vertexCount());
      return soup.addVertex(p[0], p[1], p[2]);
    }
    if ((keyword == "endloop" || keyword == "endfacet") && !corners.empty()) {  // "endfacet" after "endloop": none
      if (corners.size() < 3) return objLineError(lines, line, "ends a facet of fewer than 3 vertices");
      absl::Status added = soup.addPolygon(corners.data(), corners.size());
      corners.clear();
      return added;
    }
    return absl::OkStatus();
  });
  if (!s.ok()) return s;
  if (!corners.empty()) return invalid("is truncated inside a facet");
  return std::move(soup).finish();
}

}  // namespace

absl::StatusOr<MeshSoup> parseStl(std::string_view bytes, const MeshLimits& limits, const CheckPoint& check) {
  std::string_view probe = bytes.substr(0, 256);
  const bool starts_solid = nextToken(probe) == "solid";
  if (bytes.size() >= 84) {
    uint32_t count = 0;
    std::memcpy(&count, bytes.data() + 80, 4);
    if (!starts_solid || 84 + 50 * uint64_t{count} == bytes.size()) return parseBinaryStl(bytes, limits, check);
  }
  if (!starts_solid) return invalid("not a valid STL file: too short for binary STL and no \"solid\" keyword");
  return parseAsciiStl(bytes, limits, check);
}

std::string quoteInput(std::string_view text, size_t max_chars) {
  std::string out = "\"";
  for (size_t i = 0; i < text.size() && i < max_chars; ++i) {
    const unsigned char c = static_cast<unsigned char>(text[i]);
    out.push_back(c >= 0x20 && c < 0x7f && c != '"' && c != '\\' ? static_cast<char>(c) : '?');
  }
  if (text.size() > max_chars) out += "...";
  out.push_back('"');
  return out;
}

}  // namespace meshattn::geometry
