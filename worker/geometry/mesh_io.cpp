#include "worker/geometry/mesh_io.h"

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "absl/container/flat_hash_map.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "worker/storage/atomic_file.h"

namespace meshattn::geometry {
namespace {

absl::Status checkFormatKnown(MeshFormat format) {
  if (format == MeshFormat::kAuto) {
    return absl::InvalidArgumentError("mesh format must be given (obj, ply, off, stl, gltf or glb)");
  }
  return absl::OkStatus();
}

// The bit pattern of a coordinate, with -0 and +0 the same (they weld).
int64_t bitsOf(double x) {
  if (x == 0.0) x = 0.0;
  int64_t bits;
  std::memcpy(&bits, &x, sizeof bits);
  return bits;
}

// Exact welding: representative[i] becomes the first vertex at exactly i's position. Sorting the
// bit patterns takes O(n log n) whatever the coordinates, where a hash table could be made
// quadratic by crafted ones.
void weldExact(const Vertices& V, std::vector<int64_t>& representative) {
  const int64_t nv = V.rows();
  std::vector<std::array<int64_t, 4>> keys;
  keys.reserve(static_cast<size_t>(nv));
  for (int64_t i = 0; i < nv; ++i) {
    if (!V.row(i).allFinite()) continue;  // non-finite positions are never merged
    keys.push_back({bitsOf(V(i, 0)), bitsOf(V(i, 1)), bitsOf(V(i, 2)), i});
  }
  std::sort(keys.begin(), keys.end());
  for (size_t k = 1; k < keys.size(); ++k) {
    const auto& a = keys[k - 1];
    const auto& b = keys[k];
    if (a[0] == b[0] && a[1] == b[1] && a[2] == b[2]) representative[b[3]] = representative[a[3]];
  }
}

// Welding within `tol`: a grid of cell size tol, where a match lies in one of the 27 cells around
// a point. The cells are kept in absl's hash table, whose hash is salted per process.
void weldWithin(const Vertices& V, double tol, std::vector<int64_t>& representative) {
  const int64_t nv = V.rows();
  absl::flat_hash_map<std::array<int64_t, 3>, int64_t> seen;
  seen.reserve(static_cast<size_t>(nv));
  for (int64_t i = 0; i < nv; ++i) {
    const Eigen::RowVector3d p = V.row(i);
    std::array<int64_t, 3> cell;
    bool representable = p.allFinite();
    for (int c = 0; c < 3 && representable; ++c) {
      const double q = std::floor(p[c] / tol);
      representable = std::fabs(q) < 1e15;  // the cell index must fit an integer, with room for +-1
      cell[c] = representable ? static_cast<int64_t>(q) : 0;
    }
    if (!representable) continue;
    int64_t match = -1;
    for (int dx = -1; dx <= 1 && match < 0; ++dx)
      for (int dy = -1; dy <= 1 && match < 0; ++dy)
        for (int dz = -1; dz <= 1 && match < 0; ++dz) {
          auto it = seen.find(std::array<int64_t, 3>{cell[0] + dx, cell[1] + dy, cell[2] + dz});
          if (it != seen.end() && (V.row(it->second) - p).norm() <= tol) match = it->second;
        }
    if (match >= 0) {
      representative[i] = match;
    } else {
      seen.emplace(cell, i);
    }
  }
}

absl::StatusOr<MeshSoup> parse(std::string_view bytes, const MeshReadOptions& options) {
  switch (options.format) {
    case MeshFormat::kObj:
      return parseObj(bytes, options.limits, options.check_point);
    case MeshFormat::kPly:
      return parsePly(bytes, options.limits, options.check_point);
    case MeshFormat::kOff:
      return parseOff(bytes, options.limits, options.check_point);
    case MeshFormat::kStl:
      return parseStl(bytes, options.limits, options.check_point);
    case MeshFormat::kGltf:
    case MeshFormat::kGlb:
      return parseGltf(bytes, options.format == MeshFormat::kGlb, options.limits, options.check_point,
                       options.keep_skin);
    case MeshFormat::kAuto:
      break;
  }
  return checkFormatKnown(options.format);
}

// A soup whose indices are in range, as a SurfaceMesh, then cleaned.
LoadedMesh fromCheckedArrays(const std::vector<double>& positions, const std::vector<int64_t>& triangles,
                             const MeshReadOptions& options) {
  const int64_t nv = static_cast<int64_t>(positions.size() / 3);
  const int64_t nf = static_cast<int64_t>(triangles.size() / 3);
  SurfaceMesh mesh;
  mesh.V = Eigen::Map<const Vertices>(positions.data(), nv, 3);
  mesh.F.resize(nf, 3);
  for (int64_t k = 0; k < 3 * nf; ++k) mesh.F.data()[k] = static_cast<int32_t>(triangles[k]);
  return cleanMesh(std::move(mesh), options);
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
    case MeshFormat::kGltf:
      return "glTF";
    case MeshFormat::kGlb:
      return "GLB";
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
  if (s == "gltf") return MeshFormat::kGltf;
  if (s == "glb") return MeshFormat::kGlb;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown mesh format '", std::string(name), "' (expected obj, ply, off, stl, gltf or glb)"));
}

absl::StatusOr<MeshFormat> formatFromPath(std::string_view path) {
  const std::string ext = std::filesystem::path(std::string(path)).extension().string();
  if (ext.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("cannot tell the mesh format of '", std::string(path),
                                                   "': it has no extension (obj, ply, off, stl, gltf, glb)"));
  }
  return parseMeshFormat(ext);
}

namespace {

// face_map from triangle_face: each face of the file -> its first kept triangle.
void setFaceMap(LoadedMesh& loaded, int64_t file_faces) {
  loaded.face_map.assign(static_cast<size_t>(file_faces), -1);
  for (size_t t = loaded.triangle_face.size(); t-- > 0;) loaded.face_map[loaded.triangle_face[t]] = int64_t(t);
}

}  // namespace

LoadedMesh cleanMesh(SurfaceMesh soup, const MeshReadOptions& options) {
  LoadedMesh out;
  const int64_t nv = soup.numVertices();
  out.file_vertices = nv;

  // 1. Welding: representative[i] is the first vertex at i's position (or grid cell neighbourhood).
  std::vector<int64_t> representative(nv);
  for (int64_t i = 0; i < nv; ++i) representative[i] = i;
  if (options.weld) {
    const double tol = options.weld_tolerance * boundingBox(soup.V).diagonal();
    if (tol > 0.0 && std::isfinite(tol)) {
      weldWithin(soup.V, tol, representative);
    } else {
      weldExact(soup.V, representative);
    }
  }

  // 2. Faces on representatives; a face that lost a corner to welding collapses and is dropped.
  std::vector<std::array<int32_t, 3>> faces;
  faces.reserve(static_cast<size_t>(soup.numFaces()));
  out.triangle_face.reserve(static_cast<size_t>(soup.numFaces()));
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
    out.triangle_face.push_back(f);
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
  setFaceMap(out, soup.numFaces());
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
  absl::StatusOr<MeshSoup> soup = parse(bytes, options);
  if (!soup.ok()) {
    if (soup.status().code() != absl::StatusCode::kInvalidArgument) return soup.status();  // a check point's
    return absl::InvalidArgumentError(absl::StrCat(what, ": ", soup.status().message()));
  }
  MeshReadOptions clean = options;
  if (options.format == MeshFormat::kStl) clean.weld = true;  // STL stores every triangle's corners apart
  LoadedMesh loaded = fromCheckedArrays(soup->positions, soup->triangles, clean);
  loaded.polygons_triangulated = soup->polygons_triangulated;
  // Triangles of the soup -> faces of the file (polygons were fanned into several).
  for (int64_t& f : loaded.triangle_face) f = soup->triangle_face[f];
  setFaceMap(loaded, soup->file_faces);
  loaded.skin = std::move(soup->skin);
  return loaded;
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
  for (int64_t f = 0; f < nf; ++f) {
    for (int c = 0; c < 3; ++c) {
      const int64_t idx = triangles[3 * f + c];
      if (idx < 0 || idx >= nv) {
        return absl::InvalidArgumentError(
            absl::StrCat("face ", f, " references vertex ", idx, " but the mesh has ", nv, " vertices"));
      }
    }
  }
  return fromCheckedArrays(positions, triangles, options);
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
  return storage::writeFileAtomically(path, *bytes);
}

}  // namespace meshattn::geometry
