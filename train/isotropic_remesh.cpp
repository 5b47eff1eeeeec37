// isotropicRemesh (retriangulation.h): Botsch and Kobbelt, "A Remeshing Approach to
// Multiresolution Modeling" (SGP 2004), on an OpenMesh half-edge mesh with double positions.
#include <OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh>
#include <cmath>
#include <vector>

#include "absl/strings/str_cat.h"
#include "train/retriangulation.h"
#include "train/surface_projection.h"
#include "worker/geometry/edge_lengths.h"

namespace meshattn::train {

namespace {

struct DoubleTraits : public OpenMesh::DefaultTraits {
  typedef OpenMesh::Vec3d Point;
  typedef OpenMesh::Vec3d Normal;
};
using Mesh = OpenMesh::TriMesh_ArrayKernelT<DoubleTraits>;

Eigen::Vector3d toEigen(const Mesh::Point& p) { return {p[0], p[1], p[2]}; }
Mesh::Point toPoint(const Eigen::Vector3d& p) { return {p[0], p[1], p[2]}; }

class Remesher {
 public:
  // Edges are kept within [4/5, 4/3] of the target length, as Botsch and Kobbelt choose.
  Remesher(const geometry::SurfaceMesh& source, double target)
      : source_(source), projection_(source), high_(4.0 / 3.0 * target), low_(4.0 / 5.0 * target) {}

  absl::Status build() {
    std::vector<Mesh::VertexHandle> vh;
    for (int64_t i = 0; i < source_.numVertices(); ++i) vh.push_back(mesh_.add_vertex(toPoint(source_.V.row(i))));
    for (int64_t f = 0; f < source_.numFaces(); ++f) {
      if (!mesh_.add_face(vh[size_t(source_.F(f, 0))], vh[size_t(source_.F(f, 1))], vh[size_t(source_.F(f, 2))])
               .is_valid()) {
        return absl::InvalidArgumentError(absl::StrCat("isotropicRemesh: face ", f, " makes the mesh non-manifold"));
      }
    }
    // Each vertex's source face, so that it is projected near where it was (SurfaceProjection::
    // projectNear), never onto another part of the surface that passes closer.
    mesh_.add_property(source_face_);
    const Retriangulation start = identity(source_);
    for (const auto& v : mesh_.vertices()) mesh_.property(source_face_, v) = start.source[size_t(v.idx())].face;
    mesh_.request_vertex_status();
    mesh_.request_edge_status();
    mesh_.request_face_status();
    mesh_.request_face_normals();
    mesh_.request_vertex_normals();
    return absl::OkStatus();
  }

  void iterate() {
    splitLongEdges();
    collapseShortEdges();
    equalizeValences();
    smoothAndProject();
  }

  Retriangulation result() {
    mesh_.garbage_collection();
    Retriangulation out;
    out.mesh.V.resize(Eigen::Index(mesh_.n_vertices()), 3);
    out.source.resize(mesh_.n_vertices());
    for (const auto& v : mesh_.vertices()) {
      const SurfaceProjection::Hit hit = projectNear(v, toEigen(mesh_.point(v)));
      out.mesh.V.row(v.idx()) = hit.position.transpose();
      out.source[size_t(v.idx())] = hit.point;
    }
    out.mesh.F.resize(Eigen::Index(mesh_.n_faces()), 3);
    for (const auto& f : mesh_.faces()) {
      int c = 0;
      for (const auto& v : mesh_.fv_range(f)) out.mesh.F(f.idx(), c++) = v.idx();
    }
    return out;
  }

 private:
  double length(Mesh::EdgeHandle e) const { return mesh_.calc_edge_length(e); }

  // Edges longer than 4/3 of the target are split at their midpoints, boundary edges too (a
  // triangle with a long edge that is never split could be refined toward it forever). A sweep
  // visits the edges present when it starts; at most 10 sweeps, as in pmp-library's remesher, so
  // that one round refines a region at most 2^10-fold and the flips of the round can repair the
  // valences long splits leave before the next round splits again.
  void splitLongEdges() {
    bool split = true;
    for (int sweep = 0; split && sweep < 10; ++sweep) {
      split = false;
      const size_t edges = mesh_.n_edges();
      for (size_t i = 0; i < edges; ++i) {
        const Mesh::EdgeHandle e{int(i)};
        if (mesh_.status(e).deleted() || length(e) <= high_) continue;
        const Mesh::HalfedgeHandle h = mesh_.halfedge_handle(e, 0);
        const Mesh::Point mid =
            0.5 * (mesh_.point(mesh_.from_vertex_handle(h)) + mesh_.point(mesh_.to_vertex_handle(h)));
        const Mesh::VertexHandle added = mesh_.add_vertex(mid);
        mesh_.property(source_face_, added) = mesh_.property(source_face_, mesh_.from_vertex_handle(h));
        mesh_.split(e, added);
        split = true;
      }
    }
  }

  // Whether moving `from` onto `to` keeps every face around `from` (but the two on the edge)
  // facing as before and its edges shorter than 4/3 of the target.
  bool collapseKeepsShape(Mesh::HalfedgeHandle h) const {
    const Mesh::VertexHandle from = mesh_.from_vertex_handle(h), to = mesh_.to_vertex_handle(h);
    const Mesh::Point target = mesh_.point(to);
    for (const auto& n : mesh_.vv_range(from)) {
      if ((mesh_.point(n) - target).norm() > high_) return false;
    }
    for (const auto& f : mesh_.vf_range(from)) {
      Mesh::Point p[3];
      int c = 0;
      bool on_edge = false;
      for (const auto& v : mesh_.fv_range(f)) {
        on_edge |= v == to;
        p[c++] = v == from ? target : mesh_.point(v);
      }
      if (on_edge) continue;
      const Mesh::Normal before = mesh_.calc_face_normal(f);
      const Mesh::Normal after = OpenMesh::cross(p[1] - p[0], p[2] - p[0]);
      if (after.norm() <= 0 || OpenMesh::dot(before, after) < 0.5 * after.norm()) return false;
    }
    return true;
  }

  // Interior edges shorter than 4/5 of the target are collapsed into one of their ends.
  void collapseShortEdges() {
    for (size_t i = 0; i < mesh_.n_edges(); ++i) {
      const Mesh::EdgeHandle e{int(i)};
      if (mesh_.status(e).deleted() || length(e) >= low_) continue;
      for (int side = 0; side < 2; ++side) {
        const Mesh::HalfedgeHandle h = mesh_.halfedge_handle(e, side);
        const Mesh::VertexHandle from = mesh_.from_vertex_handle(h), to = mesh_.to_vertex_handle(h);
        if (mesh_.is_boundary(from) || mesh_.is_boundary(to)) break;
        if (mesh_.is_collapse_ok(h) && collapseKeepsShape(h)) {
          mesh_.collapse(h);
          break;
        }
      }
    }
    mesh_.garbage_collection();
  }

  int valenceDeviation(Mesh::VertexHandle v, int change) const {
    const int target = mesh_.is_boundary(v) ? 4 : 6;
    return std::abs(int(mesh_.valence(v)) + change - target);
  }

  // Flips interior edges whose flip brings the four vertices' valences closer to 6 (4 on the
  // boundary) without folding the two faces over.
  void equalizeValences() {
    for (const auto& e : mesh_.edges()) {
      if (mesh_.status(e).deleted() || mesh_.is_boundary(e) || !mesh_.is_flip_ok(e)) continue;
      const Mesh::HalfedgeHandle h0 = mesh_.halfedge_handle(e, 0), h1 = mesh_.halfedge_handle(e, 1);
      const Mesh::VertexHandle a = mesh_.to_vertex_handle(h1), b = mesh_.to_vertex_handle(h0);
      const Mesh::VertexHandle c = mesh_.to_vertex_handle(mesh_.next_halfedge_handle(h0));
      const Mesh::VertexHandle d = mesh_.to_vertex_handle(mesh_.next_halfedge_handle(h1));
      const int before =
          valenceDeviation(a, 0) + valenceDeviation(b, 0) + valenceDeviation(c, 0) + valenceDeviation(d, 0);
      const int after =
          valenceDeviation(a, -1) + valenceDeviation(b, -1) + valenceDeviation(c, 1) + valenceDeviation(d, 1);
      if (after >= before) continue;
      const Mesh::Point pa = mesh_.point(a), pb = mesh_.point(b), pc = mesh_.point(c), pd = mesh_.point(d);
      const Mesh::Normal old_normal = OpenMesh::cross(pb - pa, pc - pa) + OpenMesh::cross(pa - pb, pd - pb);
      const Mesh::Normal n1 = OpenMesh::cross(pa - pc, pd - pc), n2 = OpenMesh::cross(pb - pd, pc - pd);
      if (OpenMesh::dot(n1, old_normal) <= 0 || OpenMesh::dot(n2, old_normal) <= 0) continue;
      if (n1.norm() < 1e-12 * old_normal.norm() || n2.norm() < 1e-12 * old_normal.norm()) continue;
      mesh_.flip(e);
    }
  }

  // Each interior vertex moves in its tangent plane toward the centroid of its neighbours, then
  // onto the closest point of the source surface.
  void smoothAndProject() {
    mesh_.update_face_normals();
    mesh_.update_vertex_normals();
    std::vector<Mesh::Point> moved(mesh_.n_vertices());
    std::vector<int32_t> faces(mesh_.n_vertices());
    for (const auto& v : mesh_.vertices()) {
      moved[size_t(v.idx())] = mesh_.point(v);
      faces[size_t(v.idx())] = mesh_.property(source_face_, v);
      if (mesh_.is_boundary(v) || mesh_.valence(v) == 0) continue;
      Mesh::Point centroid(0, 0, 0);
      for (const auto& n : mesh_.vv_range(v)) centroid += mesh_.point(n);
      centroid /= double(mesh_.valence(v));
      const Mesh::Normal normal = mesh_.normal(v);
      Mesh::Point step = centroid - mesh_.point(v);
      step -= OpenMesh::dot(step, normal) * normal;
      const SurfaceProjection::Hit hit = projectNear(v, toEigen(mesh_.point(v) + step));
      moved[size_t(v.idx())] = toPoint(hit.position);
      faces[size_t(v.idx())] = hit.point.face;
    }
    for (const auto& v : mesh_.vertices()) {
      mesh_.set_point(v, moved[size_t(v.idx())]);
      mesh_.property(source_face_, v) = faces[size_t(v.idx())];
    }
  }

  // The closest point to `p` within three vertex rings of `v`'s source face: a step of smoothing
  // or a split moves a vertex by about an edge, and the source is meshed about as finely.
  SurfaceProjection::Hit projectNear(Mesh::VertexHandle v, const Eigen::Vector3d& p) const {
    return projection_.projectNear(p, mesh_.property(source_face_, v), 3);
  }

  const geometry::SurfaceMesh& source_;
  SurfaceProjection projection_;
  OpenMesh::VPropHandleT<int32_t> source_face_;
  Mesh mesh_;
  const double high_, low_;
};

}  // namespace

absl::StatusOr<Retriangulation> isotropicRemesh(const geometry::SurfaceMesh& source,
                                                const IsotropicRemeshOptions& options) {
  if (!(options.edge_length_factor > 0 && std::isfinite(options.edge_length_factor)) || options.iterations < 1) {
    return absl::InvalidArgumentError(absl::StrCat("isotropicRemesh: edge_length_factor ", options.edge_length_factor,
                                                   " must be positive and iterations ", options.iterations,
                                                   " at least 1"));
  }
  if (source.numFaces() == 0) return absl::InvalidArgumentError("isotropicRemesh: the mesh has no faces");
  Remesher remesher(source, options.edge_length_factor * geometry::faceEdgeLengths(source.V, source.F).mean());
  if (absl::Status s = remesher.build(); !s.ok()) return s;
  for (int i = 0; i < options.iterations; ++i) remesher.iterate();
  return remesher.result();
}

}  // namespace meshattn::train
