#!/usr/bin/python3
"""DiffusionNet's operator precompute beside meshattn's operator set, in one run.

DiffusionNet (Sharp, Attaiki, Crane, Ovsjanikov: "DiffusionNet: Discretization Agnostic Learning on
Surfaces") precomputes, per mesh, in `compute_operators`: the cotangent Laplacian and the lumped
vertex areas (plus 1e-8 of their mean), the first k generalised eigenpairs of (L + 1e-8 I, M) by
SciPy's `eigsh` in shift-invert mode at sigma = 1e-8 (ARPACK's implicitly restarted Lanczos on a
SuperLU factorization), tangent frames from area-weighted normals, and the complex gradient
matrix as one regularised 2 x 2 least-squares fit per vertex over its outgoing edges, assembled
in a Python loop. This script re-states those steps with the same libraries (NumPy and SciPy;
the Laplacian vectorised in NumPy, which DiffusionNet takes from potpourri3d's C++), times each,
then times `meshattn-bench operators` on the same mesh file with the same k (best of three; the
reference best of --repeats), and prints one JSON object: per mesh both totals, DiffusionNet's stages, the ratio, and the largest relative
difference of the eigenvalues (both solve the same generalised problem).

    /usr/bin/python3 bench/diffusionnet_precompute.py [MESH...] [--k 128] [--bench build/bin/meshattn-bench]

MESH is an OBJ or OFF file or `icosphere:S` (S subdivisions of the icosahedron, 5 is 10,242
vertices; written to a temporary OBJ that both sides read). Run with Debian's interpreter
(python3-numpy, python3-scipy).
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

EPS = 1e-8  # DiffusionNet's shift, mass regulariser and eigsh sigma
EPS_GRADIENT = 1e-5  # its regulariser of each vertex's 2 x 2 normal equations


def icosphere(subdivisions):
    """Vertices on the unit sphere and faces, each face split in four per subdivision."""
    t = (1.0 + 5.0 ** 0.5) / 2.0
    v = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
         [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    verts = [np.array(p, dtype=np.float64) / np.linalg.norm(p) for p in v]
    faces = f
    for _ in range(subdivisions):
        midpoint = {}

        def middle(a, b):
            key = (min(a, b), max(a, b))
            if key not in midpoint:
                p = verts[a] + verts[b]
                verts.append(p / np.linalg.norm(p))
                midpoint[key] = len(verts) - 1
            return midpoint[key]

        split = []
        for a, b, c in faces:
            ab, bc, ca = middle(a, b), middle(b, c), middle(c, a)
            split += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        faces = split
    return np.array(verts), np.array(faces, dtype=np.int64)


def read_mesh(path):
    """Vertices and triangles of an OBJ or OFF file (polygons fanned)."""
    verts, faces = [], []
    with open(path) as f:
        lines = f.read().split("\n")
    if path.lower().endswith(".off"):
        tokens = " ".join(l.split("#")[0] for l in lines[1:] if l.strip()).split()
        nv, nf = int(tokens[0]), int(tokens[1])
        verts = np.array(tokens[3:3 + 3 * nv], dtype=np.float64).reshape(nv, 3)
        at = 3 + 3 * nv
        for _ in range(nf):
            n = int(tokens[at])
            poly = [int(x) for x in tokens[at + 1:at + 1 + n]]
            faces += [[poly[0], poly[i], poly[i + 1]] for i in range(1, n - 1)]
            at += 1 + n
        return verts, np.array(faces, dtype=np.int64)
    for line in lines:
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            verts.append([float(x) for x in parts[1:4]])
        elif parts[0] == "f":
            poly = [int(p.split("/")[0]) - 1 for p in parts[1:]]
            faces += [[poly[0], poly[i], poly[i + 1]] for i in range(1, len(poly) - 1)]
    return np.array(verts, dtype=np.float64), np.array(faces, dtype=np.int64)


def write_obj(path, verts, faces):
    with open(path, "w") as f:
        f.write("".join("v %.17g %.17g %.17g\n" % tuple(p) for p in verts))
        f.write("".join("f %d %d %d\n" % tuple(t + 1) for t in faces))


def cotan_laplacian(verts, faces):
    """The positive semi-definite cotangent Laplacian (half cotangents per face corner)."""
    n = len(verts)
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, o = faces[:, (k + 1) % 3], faces[:, (k + 2) % 3], faces[:, k]
        u, w = verts[i] - verts[o], verts[j] - verts[o]
        cross = np.linalg.norm(np.cross(u, w), axis=1)
        cot = np.einsum("ij,ij->i", u, w) / np.maximum(cross, 1e-10)
        rows += [i, j, i, j]
        cols += [j, i, i, j]
        vals += [-0.5 * cot, -0.5 * cot, 0.5 * cot, 0.5 * cot]
    return scipy.sparse.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                                   shape=(n, n)).tocsr()


def vertex_areas(verts, faces):
    """A third of the area of each incident face."""
    area = 0.5 * np.linalg.norm(np.cross(verts[faces[:, 1]] - verts[faces[:, 0]],
                                         verts[faces[:, 2]] - verts[faces[:, 0]]), axis=1)
    out = np.zeros(len(verts))
    for k in range(3):
        np.add.at(out, faces[:, k], area / 3.0)
    return out


def tangent_frames(verts, faces):
    """Area-weighted vertex normals and an orthonormal tangent basis at each vertex: [V, 3, 3]."""
    face_normals = np.cross(verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]])
    normals = np.zeros_like(verts)
    for k in range(3):
        np.add.at(normals, faces[:, k], face_normals)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    trial = np.tile([1.0, 0.0, 0.0], (len(verts), 1))
    trial[np.abs(normals[:, 0]) > 0.9] = [0.0, 1.0, 0.0]
    basis_x = trial - np.einsum("ij,ij->i", trial, normals)[:, None] * normals
    basis_x /= np.linalg.norm(basis_x, axis=1, keepdims=True)
    basis_y = np.cross(normals, basis_x)
    return np.stack((basis_x, basis_y, normals), axis=1)


def gradient_matrix(verts, frames, rows, cols):
    """The complex [V, V] gradient: per vertex, a regularised least-squares fit of the differences
    along its outgoing edges, in a Python loop over the vertices as DiffusionNet builds it."""
    n = len(verts)
    outgoing = [[] for _ in range(n)]
    for e in range(len(rows)):
        if rows[e] != cols[e]:
            outgoing[rows[e]].append(e)
    edge = verts[cols] - verts[rows]
    tangent = np.stack((np.einsum("ij,ij->i", edge, frames[rows, 0]),
                        np.einsum("ij,ij->i", edge, frames[rows, 1])), axis=1)
    out_rows, out_cols, values = [], [], []
    for v in range(n):
        edges = outgoing[v]
        m = len(edges)
        lhs = np.zeros((m, 2))
        rhs = np.zeros((m, m + 1))
        lookup = [v]
        for a, e in enumerate(edges):
            lookup.append(cols[e])
            lhs[a] = tangent[e]
            rhs[a, 0] = -1.0
            rhs[a, a + 1] = 1.0
        inverse = np.linalg.inv(lhs.T @ lhs + EPS_GRADIENT * np.identity(2)) @ lhs.T
        solution = inverse @ rhs
        coefficients = solution[0] + 1j * solution[1]
        for a in range(m + 1):
            out_rows.append(v)
            out_cols.append(lookup[a])
            values.append(coefficients[a])
    return scipy.sparse.coo_matrix((values, (out_rows, out_cols)), shape=(n, n)).tocsc()


def diffusionnet_operators(verts, faces, k):
    """DiffusionNet's precompute; returns the stage times in seconds and the eigenvalues."""
    seconds = {}
    start = time.perf_counter()
    laplacian = cotan_laplacian(verts, faces)
    mass = vertex_areas(verts, faces)
    mass += EPS * np.mean(mass)
    coo = laplacian.tocoo()
    seconds["laplacian_mass"] = time.perf_counter() - start
    start = time.perf_counter()
    shifted = (laplacian + scipy.sparse.identity(len(verts)) * EPS).tocsc()
    values, _ = scipy.sparse.linalg.eigsh(shifted, k=k, M=scipy.sparse.diags(mass), sigma=EPS)
    values = np.clip(values, 0.0, None)
    seconds["eigenpairs"] = time.perf_counter() - start
    start = time.perf_counter()
    frames = tangent_frames(verts, faces)
    gradient = gradient_matrix(verts, frames, coo.row, coo.col)
    _ = (np.real(gradient), np.imag(gradient))  # DiffusionNet's two real matrices: part of its cost
    seconds["frames_gradients"] = time.perf_counter() - start
    seconds["total"] = sum(seconds.values())
    return seconds, np.sort(values)


def meshattn_operators(bench, path, k):
    """`meshattn-bench operators PATH --k K --json`: its JSON line, parsed."""
    run = subprocess.run([bench, "operators", path, "--k", str(k), "--json"], check=True, capture_output=True,
                         text=True)
    return json.loads(run.stdout.strip().splitlines()[-1])


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("meshes", nargs="*", default=["icosphere:5", "icosphere:6"])
    p.add_argument("--k", type=int, default=128)
    p.add_argument("--repeats", type=int, default=2, help="DiffusionNet's best of this many (meshattn: of three)")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    p.add_argument("--bench", default=os.path.join(root, "build/bin/meshattn-bench"))
    args = p.parse_args()
    results = []
    with tempfile.TemporaryDirectory(prefix="meshattn-diffusionnet-") as folder:
        for spec in args.meshes:
            if spec.startswith("icosphere:"):
                verts, faces = icosphere(int(spec.split(":")[1]))
                path = os.path.join(folder, spec.replace(":", "-") + ".obj")
                write_obj(path, verts, faces)
            else:
                path = spec
                verts, faces = read_mesh(path)
            print("%s: %d vertices, DiffusionNet's precompute..." % (spec, len(verts)), file=sys.stderr)
            runs = [diffusionnet_operators(verts, faces, args.k) for _ in range(args.repeats)]
            reference, values = min(runs, key=lambda run: run[0]["total"])
            print("%s: meshattn's operator set..." % spec, file=sys.stderr)
            ours = meshattn_operators(args.bench, path, args.k)
            theirs = np.array(ours["eigenvalues"][:args.k])
            # Relative to the largest eigenvalue: the first is zero on both sides (up to DiffusionNet's shift).
            difference = float(np.max(np.abs(theirs - values[:len(theirs)])) / np.max(np.abs(values)))
            results.append({
                "mesh": spec, "vertices": len(verts), "faces": len(faces), "k": args.k,
                "diffusionnet_seconds": reference, "meshattn_seconds": ours["total_seconds"],
                "meshattn_first_seconds": ours["first_total_seconds"], "meshattn_threads": ours["threads"],
                "speedup": reference["total"] / ours["total_seconds"],
                "eigenvalues_max_difference_over_largest": difference,
            })
    print(json.dumps({"benchmark": "diffusionnet_precompute", "results": results}))


if __name__ == "__main__":
    main()
