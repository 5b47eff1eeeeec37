#include "worker/geometry/mesh_io.h"

#include <unistd.h>

#include <OpenMesh/Core/IO/IOManager.hh>
#include <OpenMesh/Core/IO/importer/BaseImporter.hh>
#include <OpenMesh/Core/System/omstream.hh>
#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <mutex>
#include <sstream>
#include <unordered_map>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace meshattn::geometry {
namespace {

// OpenMesh's readers are process-wide singletons with per-read member state (the PLY reader keeps
// its header in members), so reads are serialised. Parsing is a small part of an upload's cost.
std::mutex& openMeshMutex() {
  static std::mutex mutex;
  return mutex;
}

// Collects what OpenMesh's parsers emit as a plain soup: positions and polygons, nothing else.
class SoupImporter final : public OpenMesh::IO::BaseImporter {
 public:
  using VH = OpenMesh::VertexHandle;
  using FH = OpenMesh::FaceHandle;
  using HH = OpenMesh::HalfedgeHandle;
  using EH = OpenMesh::EdgeHandle;

  explicit SoupImporter(const MeshLimits& limits) : limits_(limits) {}

  VH add_vertex(const OpenMesh::Vec3f& p) override { return add_vertex(OpenMesh::Vec3d(p)); }
  VH add_vertex(const OpenMesh::Vec3d& p) override {
    if (static_cast<int64_t>(points_.size()) >= limits_.max_vertices) {
      exceeded_ = true;
      return VH(static_cast<int>(points_.size()));
    }
    points_.push_back({p[0], p[1], p[2]});
    return VH(static_cast<int>(points_.size()) - 1);
  }
  VH add_vertex() override { return add_vertex(OpenMesh::Vec3d(0, 0, 0)); }
  size_t vertexCount() const { return points_.size(); }
  HH add_edge(VH, VH) override { return HH(); }
  FH add_face(const VHandles& idx) override {
    if (idx.size() < 3) {
      ++short_faces_;
      return FH();
    }
    if (idx.size() > 3) ++polygons_;
    for (size_t k = 1; k + 1 < idx.size(); ++k) {
      if (static_cast<int64_t>(tris_.size()) >= limits_.max_faces) {
        exceeded_ = true;
        break;
      }
      tris_.push_back({idx[0].idx(), idx[k].idx(), idx[k + 1].idx()});
    }
    return FH(static_cast<int>(tris_.size()) - 1);
  }
  FH add_face(HH) override { return FH(); }
  void add_face_texcoords(FH, VH, const std::vector<OpenMesh::Vec2f>&) override {}
  void add_face_texcoords(FH, VH, const std::vector<OpenMesh::Vec3f>&) override {}
  void set_face_texindex(FH, int) override {}
  void set_point(VH v, const OpenMesh::Vec3f& p) override {
    if (v.idx() >= 0 && v.idx() < static_cast<int>(points_.size())) points_[v.idx()] = {p[0], p[1], p[2]};
  }
  void set_halfedge(VH, HH) override {}
  void set_normal(VH, const OpenMesh::Vec3f&) override {}
  void set_normal(VH, const OpenMesh::Vec3d&) override {}
  void set_color(VH, const OpenMesh::Vec3uc&) override {}
  void set_color(VH, const OpenMesh::Vec4uc&) override {}
  void set_color(VH, const OpenMesh::Vec3f&) override {}
  void set_color(VH, const OpenMesh::Vec4f&) override {}
  void set_texcoord(VH, const OpenMesh::Vec2f&) override {}
  void set_status(VH, const OpenMesh::Attributes::StatusInfo&) override {}
  void set_next(HH, HH) override {}
  void set_face(HH, FH) override {}
  void request_face_texcoords2D() override {}
  void set_texcoord(HH, const OpenMesh::Vec2f&) override {}
  void set_texcoord(VH, const OpenMesh::Vec3f&) override {}
  void set_texcoord(HH, const OpenMesh::Vec3f&) override {}
  void set_status(HH, const OpenMesh::Attributes::StatusInfo&) override {}
  void set_color(EH, const OpenMesh::Vec3uc&) override {}
  void set_color(EH, const OpenMesh::Vec4uc&) override {}
  void set_color(EH, const OpenMesh::Vec3f&) override {}
  void set_color(EH, const OpenMesh::Vec4f&) override {}
  void set_status(EH, const OpenMesh::Attributes::StatusInfo&) override {}
  void set_normal(FH, const OpenMesh::Vec3f&) override {}
  void set_normal(FH, const OpenMesh::Vec3d&) override {}
  void set_color(FH, const OpenMesh::Vec3uc&) override {}
  void set_color(FH, const OpenMesh::Vec4uc&) override {}
  void set_color(FH, const OpenMesh::Vec3f&) override {}
  void set_color(FH, const OpenMesh::Vec4f&) override {}
  void set_status(FH, const OpenMesh::Attributes::StatusInfo&) override {}
  void add_texture_information(int, std::string) override {}
  bool is_triangle_mesh() const override { return false; }
  size_t n_vertices() const override { return points_.size(); }
  size_t n_faces() const override { return tris_.size(); }
  size_t n_edges() const override { return 0; }

  std::vector<std::array<double, 3>> points_;
  std::vector<std::array<int64_t, 3>> tris_;
  int64_t polygons_ = 0;
  int64_t short_faces_ = 0;
  bool exceeded_ = false;

 private:
  MeshLimits limits_;
};

std::string extensionOf(MeshFormat format) {
  switch (format) {
    case MeshFormat::kObj:
      return "obj";
    case MeshFormat::kPly:
      return "ply";
    case MeshFormat::kOff:
      return "off";
    case MeshFormat::kStl:
      return "stl";
    case MeshFormat::kAuto:
      break;
  }
  return "";
}

// Runs one OpenMesh read under the lock, capturing what the parser prints on omerr.
template <typename ReadFn>
bool runOpenMeshRead(ReadFn&& read, std::string* diagnostics) {
  std::lock_guard<std::mutex> lock(openMeshMutex());
  std::ostringstream captured;
  omerr().disconnect(std::cerr);
  omerr().connect(captured);
  omlog().disable();
  bool ok = read();
  omerr().flush();
  omerr().disconnect(captured);
  omerr().connect(std::cerr);
  *diagnostics = captured.str();
  while (!diagnostics->empty() && std::isspace(static_cast<unsigned char>(diagnostics->back()))) {
    diagnostics->pop_back();
  }
  return ok;
}

absl::StatusOr<LoadedMesh> finishSoup(SoupImporter& soup, const std::string& what, const MeshReadOptions& options,
                                      MeshFormat format) {
  if (soup.exceeded_) {
    return absl::InvalidArgumentError(absl::StrCat(what, ": exceeds the limits of ", options.limits.max_vertices,
                                                   " vertices or ", options.limits.max_faces, " faces"));
  }
  if (soup.points_.empty()) return absl::InvalidArgumentError(absl::StrCat(what, ": has no vertices"));
  if (soup.tris_.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, ": has ", soup.points_.size(), " vertices but no faces with at least 3 corners"));
  }
  const int64_t nv = static_cast<int64_t>(soup.points_.size());
  SurfaceMesh mesh;
  mesh.V.resize(nv, 3);
  for (int64_t i = 0; i < nv; ++i) {
    for (int c = 0; c < 3; ++c) mesh.V(i, c) = soup.points_[i][c];
  }
  mesh.F.resize(static_cast<int64_t>(soup.tris_.size()), 3);
  for (size_t f = 0; f < soup.tris_.size(); ++f) {
    for (int c = 0; c < 3; ++c) {
      const int64_t idx = soup.tris_[f][c];
      if (idx < 0 || idx >= nv) {
        return absl::InvalidArgumentError(
            absl::StrCat(what, ": face ", f, " references vertex ", idx, " but the mesh has ", nv, " vertices"));
      }
      mesh.F(f, c) = static_cast<int32_t>(idx);
    }
  }
  MeshReadOptions clean = options;
  if (format == MeshFormat::kStl) clean.weld = true;  // STL stores every triangle's corners apart
  LoadedMesh loaded = cleanMesh(std::move(mesh), clean);
  loaded.polygons_triangulated = soup.polygons_;
  return loaded;
}

absl::Status checkFormatKnown(MeshFormat format) {
  if (format == MeshFormat::kAuto) {
    return absl::InvalidArgumentError("mesh format must be given (obj, ply, off or stl)");
  }
  return absl::OkStatus();
}

struct PositionKey {
  std::array<int64_t, 3> cell;
  bool operator==(const PositionKey& o) const { return cell == o.cell; }
};
struct PositionKeyHash {
  size_t operator()(const PositionKey& k) const {
    uint64_t h = 1469598103934665603ull;
    for (int64_t c : k.cell) {
      h ^= static_cast<uint64_t>(c) + 0x9e3779b97f4a7c15ull + (h << 6) + (h >> 2);
    }
    return h;
  }
};

int64_t bitsOf(double x) {
  if (x == 0.0) x = 0.0;  // -0 and +0 weld
  int64_t bits;
  std::memcpy(&bits, &x, sizeof bits);
  return bits;
}

// ASCII OFF allows '#' comments anywhere (CGAL writes them before the keyword and between
// elements); OpenMesh's reader does not, so they are removed with blank lines first.
std::string stripOffComments(std::string_view bytes) {
  std::string out;
  out.reserve(bytes.size());
  size_t pos = 0;
  while (pos < bytes.size()) {
    size_t end = bytes.find('\n', pos);
    if (end == std::string_view::npos) end = bytes.size();
    std::string_view line = bytes.substr(pos, end - pos);
    const size_t hash = line.find('#');
    if (hash != std::string_view::npos) line = line.substr(0, hash);
    if (line.find_first_not_of(" \t\r") != std::string_view::npos) {
      out.append(line.data(), line.size());
      out.push_back('\n');
    }
    pos = end + 1;
  }
  return out;
}

// Every "v x y z" line must have given a vertex: compares the count of vertex lines with what the
// parser kept and names the first line whose coordinates are not finite numbers.
absl::Status checkObjVertexLines(std::string_view bytes, size_t parsed, const std::string& what) {
  size_t lines = 0, pos = 0, line_number = 0, first_bad = 0;
  std::string first_bad_text;
  while (pos < bytes.size()) {
    size_t end = bytes.find('\n', pos);
    if (end == std::string_view::npos) end = bytes.size();
    ++line_number;
    std::string_view line = bytes.substr(pos, end - pos);
    const size_t start = line.find_first_not_of(" \t");
    if (start != std::string_view::npos && line.size() > start + 1 && line[start] == 'v' &&
        (line[start + 1] == ' ' || line[start + 1] == '\t')) {
      ++lines;
      if (first_bad == 0) {
        std::istringstream in{std::string(line.substr(start + 2))};
        double x, y, z;
        if (!(in >> x >> y >> z) || !std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z)) {
          first_bad = line_number;
          first_bad_text = std::string(line.substr(0, 60));
        }
      }
    }
    pos = end + 1;
  }
  if (first_bad > 0) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, ": line ", first_bad, " \"", first_bad_text, "\" has non-finite or missing coordinates"));
  }
  if (lines != parsed) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, ": ", lines, " vertex lines but ", parsed, " vertices parsed"));
  }
  return absl::OkStatus();
}

bool isBinaryOff(std::string_view bytes) {
  const size_t nl = bytes.find('\n');
  return bytes.substr(0, std::min<size_t>(nl, 64)).find("BINARY") != std::string_view::npos;
}

// Header counts checked before OpenMesh sees the data: a file that declares billions of elements
// (assimp's OutOfMemory.off) would otherwise make the parser allocate or loop for them. Each
// element takes at least a few bytes, so a count the byte size cannot hold is refused too.
absl::Status checkDeclaredCounts(std::string_view bytes, MeshFormat format, const MeshLimits& limits,
                                 const std::string& what) {
  auto check = [&](int64_t vertices, int64_t faces) -> absl::Status {
    if (vertices < 0 || faces < 0) {
      return absl::InvalidArgumentError(absl::StrCat(what, ": header declares a negative element count"));
    }
    if (vertices > limits.max_vertices || faces > limits.max_faces) {
      return absl::InvalidArgumentError(absl::StrCat(what, ": header declares ", vertices, " vertices and ", faces,
                                                     " faces, over the limits of ", limits.max_vertices, " and ",
                                                     limits.max_faces));
    }
    const int64_t minimum = 3 * vertices + 4 * faces;  // 3 one-byte coordinates, 4-byte face
    if (minimum > static_cast<int64_t>(bytes.size())) {
      return absl::InvalidArgumentError(absl::StrCat(what, ": header declares ", vertices, " vertices and ", faces,
                                                     " faces but the data has only ", bytes.size(), " bytes"));
    }
    return absl::OkStatus();
  };
  if (format == MeshFormat::kOff) {
    std::istringstream in{std::string(bytes.substr(0, 4096))};
    std::string token;
    in >> token;                                                          // OFF, COFF, NOFF, ...
    if (token.find("OFF") == std::string::npos) return absl::OkStatus();  // let the parser report it
    std::string line;
    int64_t counts[3] = {0, 0, 0};
    int found = 0;
    std::getline(in, line);
    // Counts may follow the keyword on its line; comment lines start with '#'.
    std::istringstream rest(line);
    while (found < 3 && rest >> counts[found]) ++found;
    while (found < 2 && std::getline(in, line)) {
      if (line.empty() || line[0] == '#') continue;
      std::istringstream ls(line);
      while (found < 3 && ls >> counts[found]) ++found;
      if (found == 0) break;
    }
    if (found >= 2) return check(counts[0], counts[1]);
    return absl::OkStatus();
  }
  if (format == MeshFormat::kPly) {
    const size_t end = bytes.find("end_header");
    std::istringstream in{std::string(bytes.substr(0, std::min<size_t>(end, 65536)))};
    std::string line;
    int64_t vertices = 0, faces = 0;
    while (std::getline(in, line)) {
      std::istringstream ls(line);
      std::string keyword, element;
      int64_t count = 0;
      if (ls >> keyword >> element >> count && keyword == "element") {
        if (element == "vertex") vertices = count;
        if (element == "face") faces = count;
      }
    }
    return check(vertices, faces);
  }
  if (format == MeshFormat::kStl && bytes.size() >= 84 && bytes.substr(0, 5) != "solid") {
    uint32_t count = 0;
    std::memcpy(&count, bytes.data() + 80, 4);
    if (84 + 50 * static_cast<uint64_t>(count) > bytes.size()) {
      return absl::InvalidArgumentError(
          absl::StrCat(what, ": binary STL declares ", count, " triangles but has only ", bytes.size(), " bytes"));
    }
    return check(0, count);
  }
  return absl::OkStatus();
}

}  // namespace

const char* toString(MeshFormat format) {
  switch (format) {
    case MeshFormat::kAuto:
      return "auto";
    case MeshFormat::kObj:
      return "OBJ";
    case MeshFormat::kPly:
      return "PLY";
    case MeshFormat::kOff:
      return "OFF";
    case MeshFormat::kStl:
      return "STL";
  }
  return "?";
}

absl::StatusOr<MeshFormat> parseMeshFormat(std::string_view name) {
  std::string s(name);
  if (!s.empty() && s[0] == '.') s.erase(0, 1);
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  if (s == "obj") return MeshFormat::kObj;
  if (s == "ply") return MeshFormat::kPly;
  if (s == "off" || s == "coff") return MeshFormat::kOff;
  if (s == "stl" || s == "stla" || s == "stlb") return MeshFormat::kStl;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown mesh format '", std::string(name), "' (expected obj, ply, off or stl)"));
}

absl::StatusOr<MeshFormat> formatFromPath(std::string_view path) {
  const std::string ext = std::filesystem::path(std::string(path)).extension().string();
  if (ext.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("cannot tell the mesh format of '", std::string(path),
                                                   "': it has no extension (obj, ply, off, stl)"));
  }
  return parseMeshFormat(ext);
}

LoadedMesh cleanMesh(SurfaceMesh soup, const MeshReadOptions& options) {
  LoadedMesh out;
  const int64_t nv = soup.numVertices();
  out.file_vertices = nv;

  // 1. Welding: representative[i] is the first vertex at i's position (or grid cell neighbourhood).
  std::vector<int64_t> representative(nv);
  for (int64_t i = 0; i < nv; ++i) representative[i] = i;
  if (options.weld) {
    const double tol = options.weld_tolerance * boundingBox(soup.V).diagonal();
    std::unordered_map<PositionKey, int64_t, PositionKeyHash> seen;
    seen.reserve(static_cast<size_t>(nv));
    for (int64_t i = 0; i < nv; ++i) {
      const Eigen::RowVector3d p = soup.V.row(i);
      if (!p.allFinite()) continue;  // non-finite positions are never merged; validation names them
      if (tol <= 0.0) {
        PositionKey key{{bitsOf(p[0]), bitsOf(p[1]), bitsOf(p[2])}};
        auto [it, inserted] = seen.emplace(key, i);
        if (!inserted) representative[i] = it->second;
        continue;
      }
      // Grid of cell size tol: a match within tol lies in one of the 27 neighbouring cells.
      std::array<int64_t, 3> cell;
      for (int c = 0; c < 3; ++c) cell[c] = static_cast<int64_t>(std::floor(p[c] / tol));
      int64_t match = -1;
      for (int dx = -1; dx <= 1 && match < 0; ++dx)
        for (int dy = -1; dy <= 1 && match < 0; ++dy)
          for (int dz = -1; dz <= 1 && match < 0; ++dz) {
            auto it = seen.find(PositionKey{{cell[0] + dx, cell[1] + dy, cell[2] + dz}});
            if (it != seen.end() && (soup.V.row(it->second) - p).norm() <= tol) match = it->second;
          }
      if (match >= 0) {
        representative[i] = match;
      } else {
        seen.emplace(PositionKey{cell}, i);
      }
    }
  }

  // 2. Faces on representatives; a face that lost a corner to welding collapses and is dropped.
  std::vector<std::array<int32_t, 3>> faces;
  faces.reserve(static_cast<size_t>(soup.numFaces()));
  for (int64_t f = 0; f < soup.numFaces(); ++f) {
    std::array<int32_t, 3> t;
    for (int c = 0; c < 3; ++c) t[c] = static_cast<int32_t>(representative[soup.F(f, c)]);
    const bool collapsed = t[0] == t[1] || t[1] == t[2] || t[0] == t[2];
    const bool was_repeated =
        soup.F(f, 0) == soup.F(f, 1) || soup.F(f, 1) == soup.F(f, 2) || soup.F(f, 0) == soup.F(f, 2);
    if (collapsed && !was_repeated) {
      ++out.faces_collapsed_by_weld;
      continue;
    }
    faces.push_back(t);  // faces repeated in the file are kept for validation to report
  }

  // 3. Keep representatives that are referenced (or all representatives when not dropping).
  std::vector<char> referenced(nv, 0);
  for (const auto& t : faces)
    for (int32_t v : t) referenced[v] = 1;
  out.vertex_map.assign(nv, -1);
  for (int64_t i = 0; i < nv; ++i) {
    if (representative[i] != i) {
      ++out.vertices_welded;
      continue;
    }
    if (!referenced[i]) ++out.vertices_unreferenced;
    if (referenced[i] || !options.drop_unreferenced) {
      out.vertex_map[i] = static_cast<int64_t>(out.source_vertex.size());
      out.source_vertex.push_back(i);
    }
  }
  for (int64_t i = 0; i < nv; ++i) {
    if (representative[i] != i) out.vertex_map[i] = out.vertex_map[representative[i]];
  }

  out.mesh.V.resize(static_cast<int64_t>(out.source_vertex.size()), 3);
  for (size_t k = 0; k < out.source_vertex.size(); ++k) out.mesh.V.row(k) = soup.V.row(out.source_vertex[k]);
  out.mesh.F.resize(static_cast<int64_t>(faces.size()), 3);
  for (size_t f = 0; f < faces.size(); ++f)
    for (int c = 0; c < 3; ++c) out.mesh.F(f, c) = static_cast<int32_t>(out.vertex_map[faces[f][c]]);
  return out;
}

absl::StatusOr<LoadedMesh> readMesh(const std::string& path, const MeshReadOptions& options) {
  MeshFormat format = options.format;
  if (format == MeshFormat::kAuto) {
    absl::StatusOr<MeshFormat> f = formatFromPath(path);
    if (!f.ok()) return f.status();
    format = *f;
  }
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) return absl::NotFoundError(absl::StrCat("cannot read mesh file '", path, "': ", ec.message()));
  if (static_cast<int64_t>(size) > options.limits.max_bytes) {
    return absl::ResourceExhaustedError(
        absl::StrCat("mesh file '", path, "' has ", size, " bytes, over the limit of ", options.limits.max_bytes));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open mesh file '", path, "'"));
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  MeshReadOptions with_format = options;
  with_format.format = format;
  absl::StatusOr<LoadedMesh> loaded = readMeshFromBytes(bytes, with_format);
  if (!loaded.ok()) {
    return absl::Status(loaded.status().code(), absl::StrCat("'", path, "': ", loaded.status().message()));
  }
  return loaded;
}

absl::StatusOr<LoadedMesh> readMeshFromBytes(std::string_view bytes, const MeshReadOptions& options) {
  if (absl::Status s = checkFormatKnown(options.format); !s.ok()) return s;
  const std::string what = absl::StrCat(toString(options.format), " data");
  if (static_cast<int64_t>(bytes.size()) > options.limits.max_bytes) {
    return absl::ResourceExhaustedError(
        absl::StrCat(what, " has ", bytes.size(), " bytes, over the limit of ", options.limits.max_bytes));
  }
  if (bytes.empty()) return absl::InvalidArgumentError(absl::StrCat(what, " is empty"));
  std::string stripped;
  if (options.format == MeshFormat::kOff && !isBinaryOff(bytes)) {
    stripped = stripOffComments(bytes);
    bytes = stripped;
    if (bytes.empty()) return absl::InvalidArgumentError(absl::StrCat(what, " has only comments"));
  }
  if (absl::Status s = checkDeclaredCounts(bytes, options.format, options.limits, what); !s.ok()) return s;
  SoupImporter soup(options.limits);
  std::string diagnostics;
  const std::string ext = extensionOf(options.format);
  const bool ok = runOpenMeshRead(
      [&] {
        std::istringstream stream{std::string(bytes), std::ios::in | std::ios::binary};
        OpenMesh::IO::Options opt;
        if (options.format == MeshFormat::kStl || options.format == MeshFormat::kPly) {
          // OpenMesh's stream readers need to be told about binary content; they check the header.
          const bool ascii_stl = bytes.substr(0, 5) == "solid" && bytes.find("facet", 0) != std::string_view::npos;
          const bool ascii_ply = bytes.find("format ascii") != std::string_view::npos &&
                                 bytes.find("format ascii") < bytes.find("end_header");
          if ((options.format == MeshFormat::kStl && !ascii_stl) ||
              (options.format == MeshFormat::kPly && !ascii_ply)) {
            opt += OpenMesh::IO::Options::Binary;
          }
        }
        return OpenMesh::IO::IOManager().read(stream, ext, soup, opt);
      },
      &diagnostics);
  if (!ok) {
    return absl::InvalidArgumentError(absl::StrCat(what, ": not a valid ", toString(options.format), " file",
                                                   diagnostics.empty() ? "" : absl::StrCat(" (", diagnostics, ")")));
  }
  if (options.format == MeshFormat::kObj && !soup.exceeded_) {
    // OpenMesh skips a "v" line whose coordinates do not parse ("v nan 0 0"); every later index
    // would then point one vertex off. Refuse instead, naming the line.
    if (absl::Status s = checkObjVertexLines(bytes, soup.vertexCount(), what); !s.ok()) return s;
  }
  return finishSoup(soup, what, options, options.format);
}

absl::StatusOr<LoadedMesh> meshFromArrays(const std::vector<double>& positions, const std::vector<int64_t>& triangles,
                                          const MeshReadOptions& options) {
  if (positions.size() % 3 != 0) {
    return absl::InvalidArgumentError(absl::StrCat("positions has ", positions.size(), " values, not a multiple of 3"));
  }
  if (triangles.size() % 3 != 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("triangles has ", triangles.size(), " indices, not a multiple of 3"));
  }
  const int64_t nv = static_cast<int64_t>(positions.size() / 3);
  const int64_t nf = static_cast<int64_t>(triangles.size() / 3);
  if (nv == 0) return absl::InvalidArgumentError("the mesh has no vertices");
  if (nf == 0) return absl::InvalidArgumentError("the mesh has no faces");
  if (nv > options.limits.max_vertices) {
    return absl::InvalidArgumentError(
        absl::StrCat("the mesh has ", nv, " vertices, over the limit of ", options.limits.max_vertices));
  }
  if (nf > options.limits.max_faces) {
    return absl::InvalidArgumentError(
        absl::StrCat("the mesh has ", nf, " faces, over the limit of ", options.limits.max_faces));
  }
  SurfaceMesh mesh;
  mesh.V = Eigen::Map<const Vertices>(positions.data(), nv, 3);
  mesh.F.resize(nf, 3);
  for (int64_t f = 0; f < nf; ++f) {
    for (int c = 0; c < 3; ++c) {
      const int64_t idx = triangles[3 * f + c];
      if (idx < 0 || idx >= nv) {
        return absl::InvalidArgumentError(
            absl::StrCat("face ", f, " references vertex ", idx, " but the mesh has ", nv, " vertices"));
      }
      mesh.F(f, c) = static_cast<int32_t>(idx);
    }
  }
  return cleanMesh(std::move(mesh), options);
}

// --- writing ---------------------------------------------------------------------------------

absl::StatusOr<std::string> writeMeshToString(const SurfaceMesh& mesh, const MeshWriteOptions& options) {
  const int64_t nv = mesh.numVertices();
  if (options.scalar_names.size() != options.scalars.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat(options.scalar_names.size(), " scalar names for ", options.scalars.size(), " scalar channels"));
  }
  for (size_t s = 0; s < options.scalars.size(); ++s) {
    if (options.scalars[s].size() != nv) {
      return absl::InvalidArgumentError(absl::StrCat("scalar '", options.scalar_names[s], "' has ",
                                                     options.scalars[s].size(), " values for ", nv, " vertices"));
    }
  }
  const bool has_colors = options.colors.rows() > 0;
  if (has_colors && options.colors.rows() != nv) {
    return absl::InvalidArgumentError(
        absl::StrCat("colors has ", options.colors.rows(), " rows for ", nv, " vertices"));
  }
  std::ostringstream out(std::ios::out | std::ios::binary);
  if (options.format == MeshFormat::kObj) {
    if (has_colors || !options.scalars.empty()) {
      return absl::InvalidArgumentError("per-vertex scalars and colours need PLY, not OBJ");
    }
    out << "# meshattn\n" << std::setprecision(17);
    for (int64_t i = 0; i < nv; ++i) out << "v " << mesh.V(i, 0) << ' ' << mesh.V(i, 1) << ' ' << mesh.V(i, 2) << '\n';
    for (int64_t f = 0; f < mesh.numFaces(); ++f)
      out << "f " << mesh.F(f, 0) + 1 << ' ' << mesh.F(f, 1) + 1 << ' ' << mesh.F(f, 2) + 1 << '\n';
    return out.str();
  }
  if (options.format != MeshFormat::kPly) {
    return absl::InvalidArgumentError(
        absl::StrCat("writing ", toString(options.format), " is not supported (OBJ or PLY)"));
  }
  const bool binary = options.ply_encoding == PlyEncoding::kBinaryLittleEndian;
  out << "ply\nformat " << (binary ? "binary_little_endian" : "ascii") << " 1.0\ncomment meshattn\n"
      << "element vertex " << nv << "\nproperty double x\nproperty double y\nproperty double z\n";
  if (has_colors) out << "property uchar red\nproperty uchar green\nproperty uchar blue\n";
  for (const std::string& name : options.scalar_names) out << "property float " << name << '\n';
  out << "element face " << mesh.numFaces() << "\nproperty list uchar int vertex_indices\nend_header\n";
  auto color_byte = [&](int64_t i, int c) {
    const double x = std::clamp(options.colors(i, c), 0.0, 1.0);
    return static_cast<uint8_t>(std::lround(x * 255.0));
  };
  if (binary) {
    auto put = [&](const auto& value) { out.write(reinterpret_cast<const char*>(&value), sizeof value); };
    for (int64_t i = 0; i < nv; ++i) {
      for (int c = 0; c < 3; ++c) put(mesh.V(i, c));
      if (has_colors)
        for (int c = 0; c < 3; ++c) put(color_byte(i, c));
      for (const auto& s : options.scalars) put(static_cast<float>(s[i]));
    }
    for (int64_t f = 0; f < mesh.numFaces(); ++f) {
      put(uint8_t{3});
      for (int c = 0; c < 3; ++c) put(static_cast<int32_t>(mesh.F(f, c)));
    }
  } else {
    out << std::setprecision(17);
    for (int64_t i = 0; i < nv; ++i) {
      out << mesh.V(i, 0) << ' ' << mesh.V(i, 1) << ' ' << mesh.V(i, 2);
      if (has_colors)
        for (int c = 0; c < 3; ++c) out << ' ' << int{color_byte(i, c)};
      for (const auto& s : options.scalars)
        out << ' ' << std::setprecision(9) << static_cast<float>(s[i]) << std::setprecision(17);
      out << '\n';
    }
    for (int64_t f = 0; f < mesh.numFaces(); ++f)
      out << "3 " << mesh.F(f, 0) << ' ' << mesh.F(f, 1) << ' ' << mesh.F(f, 2) << '\n';
  }
  return out.str();
}

absl::Status writeMesh(const std::string& path, const SurfaceMesh& mesh, const MeshWriteOptions& options) {
  MeshWriteOptions resolved = options;
  if (resolved.format == MeshFormat::kAuto) {
    absl::StatusOr<MeshFormat> f = formatFromPath(path);
    if (!f.ok()) return f.status();
    resolved.format = *f;
  }
  absl::StatusOr<std::string> bytes = writeMeshToString(mesh, resolved);
  if (!bytes.ok()) return bytes.status();
  // Write to a sibling temporary and rename, so a reader never sees half a file.
  const std::string tmp = path + ".tmp" + std::to_string(::getpid());
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) return absl::PermissionDeniedError(absl::StrCat("cannot write '", tmp, "'"));
    out.write(bytes->data(), static_cast<std::streamsize>(bytes->size()));
    if (!out) return absl::DataLossError(absl::StrCat("short write to '", tmp, "'"));
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) return absl::PermissionDeniedError(absl::StrCat("cannot rename to '", path, "': ", ec.message()));
  return absl::OkStatus();
}

}  // namespace meshattn::geometry
