#!/usr/bin/python3
"""The meshattn Python package against a real server (tests/client/run_client_test python-package).

    python_package_test.py --server HOST:PORT --package DIR --data tests/data

Checks results in the caller's vertex order (welded, dropped and polygon uploads), glTF/GLB
uploads against RAW uploads of the same arrays, trimesh-like objects, typed errors with their
details, retries after the server's delay, deadlines and progress callbacks.
"""
import argparse
import json
import os
import struct
import sys
import unittest

import numpy as np

ARGS = None


def torus(n_major=24, n_minor=12, R=1.0, r=0.35):
    """A closed torus grid: (V, 3) float64, (F, 3) int."""
    u, v = np.meshgrid(np.arange(n_major) * 2 * np.pi / n_major, np.arange(n_minor) * 2 * np.pi / n_minor, indexing="ij")
    verts = np.stack([(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)], -1).reshape(-1, 3)
    faces = []
    for i in range(n_major):
        for j in range(n_minor):
            a, b = i * n_minor + j, ((i + 1) % n_major) * n_minor + j
            c, d = ((i + 1) % n_major) * n_minor + (j + 1) % n_minor, i * n_minor + (j + 1) % n_minor
            faces += [(a, b, c), (a, c, d)]
    return verts, np.asarray(faces, dtype=np.int64)


def glb(vertices32, faces, translation=None, binary=True, weights=None):
    """A one-node glTF 2.0 asset of the arrays (positions float32, indices uint32); with
    `weights` ((V, 2) floats) a skin of two joints, "base" and "tip"."""
    pos, idx = vertices32.astype("<f4").tobytes(), faces.astype("<u4").tobytes()
    blob = pos + idx
    node = {"mesh": 0}
    if translation is not None:
        node["translation"] = list(map(float, translation))
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [node],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": 4}]}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": len(vertices32), "type": "VEC3",
             "min": vertices32.min(0).tolist(), "max": vertices32.max(0).tolist()},
            {"bufferView": 1, "componentType": 5125, "count": faces.size, "type": "SCALAR"},
        ],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(pos)},
                        {"buffer": 0, "byteOffset": len(pos), "byteLength": len(idx)}],
        "buffers": [{"byteLength": len(blob)}],
    }
    if weights is not None:
        n = len(vertices32)
        joints = np.tile(np.array([0, 1, 0, 0], dtype=np.uint8), (n, 1)).tobytes()
        w4 = np.zeros((n, 4), dtype="<f4")
        w4[:, :2] = weights
        views = doc["bufferViews"]
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(joints)})
        blob += joints
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": w4.nbytes})
        blob += w4.tobytes()
        doc["buffers"][0]["byteLength"] = len(blob)
        doc["accessors"] += [{"bufferView": 2, "componentType": 5121, "count": n, "type": "VEC4"},
                             {"bufferView": 3, "componentType": 5126, "count": n, "type": "VEC4"}]
        doc["meshes"][0]["primitives"][0]["attributes"].update({"JOINTS_0": 2, "WEIGHTS_0": 3})
        doc["nodes"] = [{"mesh": 0, "skin": 0}, {"name": "base", "children": [2]}, {"name": "tip"}]
        doc["scenes"][0]["nodes"] = [0, 1]
        doc["skins"] = [{"joints": [1, 2]}]
    if not binary:
        import base64
        doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
        return json.dumps(doc).encode()
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    blob += b"\0" * (-len(blob) % 4)
    body = struct.pack("<I4s", len(text), b"JSON") + text + struct.pack("<I4s", len(blob), b"BIN\0") + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


class Shape:
    """A trimesh-like object: anything with .vertices and .faces uploads."""

    def __init__(self, vertices, faces):
        self.vertices, self.faces = vertices, faces


class PackageTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        import meshattn
        cls.meshattn = meshattn
        cls.c = meshattn.Client(ARGS.server, timeout=120)
        cls.work = ARGS.work

    def test_health(self):
        self.assertTrue(self.c.health())

    def test_caller_order_with_a_dropped_and_a_welded_vertex(self):
        v, f = torus()
        # The caller's arrays: an unused vertex first (dropped), and a duplicate of vertex 5 used by
        # the first face (welded into 5's row): 290 rows in, 288 stored.
        dup = len(v) + 1
        verts = np.vstack([[9.0, 9.0, 9.0], v, v[5]])
        faces = f + 1
        k = next(i for i, face in enumerate(faces) if 6 in face)
        faces[k][faces[k] == 6] = dup
        mesh = self.c.upload(verts, faces, weld=True)
        self.assertEqual(mesh.num_vertices, len(v))
        self.assertEqual(mesh.vertex_map[0], -1)
        self.assertEqual(mesh.vertex_map[dup], mesh.vertex_map[6])
        self.assertEqual(len(mesh.face_map), len(faces))
        np.testing.assert_array_equal(mesh.face_map, np.arange(len(faces)))
        ours = self.c.describe(mesh, hks_times=8)["hks"]  # the caller's order (arrays default to it)
        stored = self.c.describe(mesh, hks_times=8, order="stored")["hks"]
        self.assertEqual(ours.shape, (len(verts), 8))
        self.assertEqual(stored.shape, (len(v), 8))
        self.assertTrue(np.all(np.isnan(ours[0])))
        np.testing.assert_array_equal(ours[1:], stored[mesh.vertex_map[1:]])
        np.testing.assert_array_equal(ours[dup], ours[6])
        # The stored arrays come back on request, and match the map.
        sv, sf = self.c.stored_arrays(mesh)
        np.testing.assert_array_equal(sv[mesh.vertex_map[1:]], verts[1:])
        # Correspond in both uploads' order is the stored-order answer mapped through the maps:
        # rows by the target's upload, source_vertex values as the source upload's vertices.
        ours = self.c.correspond(mesh, mesh, use_hks=True)["source_vertex"].reshape(-1)
        theirs = self.c.correspond(mesh, mesh, use_hks=True, order="stored")["source_vertex"].reshape(-1)
        self.assertEqual(len(ours), len(verts))
        self.assertEqual(ours[0], -1)
        for u in range(1, len(verts)):
            self.assertEqual(mesh.vertex_map[ours[u]], theirs[mesh.vertex_map[u]])

    def test_file_upload_defaults_to_the_stored_order(self):
        path = os.path.join(ARGS.data, "torus.obj")
        mesh = self.c.upload(path)
        self.assertEqual(mesh.order, "stored")
        hks = self.c.describe(mesh, hks_times=4)["hks"]
        self.assertEqual(hks.shape, (mesh.num_vertices, 4))
        mine = self.c.describe(mesh, hks_times=4, order="upload")["hks"]
        self.assertEqual(len(mine), len(mesh.vertex_map))

    def test_polygon_faces_map_to_their_fans(self):
        path = os.path.join(self.work, "quads.obj")
        with open(path, "w") as f:
            f.write("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 0\nf 1 2 3 4\nf 2 5 6 3\nf 1 3 4\n")
        mesh = self.c.upload(path)
        np.testing.assert_array_equal(mesh.face_map, [0, 2, 4])
        np.testing.assert_array_equal(mesh.triangle_faces, [0, 0, 1, 1, 2])

    def test_trimesh_like_objects(self):
        v, f = torus(10, 8)
        a = self.c.upload(Shape(v, f))
        b = self.c.upload(v, f)
        self.assertEqual(a.id, b.id)
        self.assertFalse(b.created)

    def test_gltf_and_glb_match_raw_arrays(self):
        v, f = torus(16, 10)
        v32 = v.astype(np.float32)
        raw = self.c.upload(v32.astype(np.float64), f)
        t = np.array([1.0, -2.0, 0.5])
        moved = self.c.upload(v32.astype(np.float64) + t, f)
        for binary, ext in ((True, ".glb"), (False, ".gltf")):
            path = os.path.join(self.work, "torus" + ext)
            with open(path, "wb") as out:
                out.write(glb(v32, f, binary=binary))
            self.assertEqual(self.c.upload(path).id, raw.id, ext)
            with open(path, "wb") as out:
                out.write(glb(v32, f, translation=t, binary=binary))
            self.assertEqual(self.c.upload(path).id, moved.id, ext + " with a node translation")

    def test_a_glb_keeps_its_skin_when_asked(self):
        v, f = torus(12, 8)
        share = (v[:, 0] + 1.5) / 3.0  # the tip's weight grows along x
        path = os.path.join(self.work, "skinned.glb")
        with open(path, "wb") as out:
            out.write(glb(v.astype(np.float32), f, weights=np.stack([1 - share, share], -1)))
        self.assertIsNone(self.c.upload(path).skin)
        mesh = self.c.upload(path, keep_skin=True)
        self.assertEqual(mesh.skin["joint_names"], ["base", "tip"])
        self.assertEqual(mesh.skin["joints"].shape, (len(v), 4))
        np.testing.assert_allclose(mesh.skin["weights"].sum(1), 1, atol=1e-6)
        np.testing.assert_allclose(mesh.skin["weights"][:, 1], share, atol=1e-6)
        # Kept with the mesh: GetMesh with the upload id returns it.
        pb = self.meshattn.client.pb
        info = self.c._unary(self.c._stub.GetMesh, pb.GetMeshRequest(mesh_id=mesh.id, include_arrays=True,
                                                                     upload_id=mesh.upload_id), mesh.id)
        self.assertEqual(list(info.skin.joint_names), ["base", "tip"])
        np.testing.assert_allclose(np.asarray(info.skin.weights).reshape(-1, 4), mesh.skin["weights"])

    def test_gltf_external_uri_is_refused(self):
        v, f = torus(6, 4)
        doc = json.loads(glb(v.astype(np.float32), f, binary=False))
        doc["buffers"][0]["uri"] = "/etc/passwd"
        path = os.path.join(self.work, "external.gltf")
        with open(path, "w") as out:
            json.dump(doc, out)
        with self.assertRaises(self.meshattn.errors.InvalidArgument) as e:
            self.c.upload(path)
        self.assertIn("glTF", e.exception.message)
        self.assertNotIn("root:", e.exception.message)

    def test_typed_errors_carry_details(self):
        with self.assertRaises(self.meshattn.errors.NotFound) as e:
            self.c.get_mesh("0" * 64)
        self.assertEqual(e.exception.field, "mesh_id")
        v, f = torus(8, 6)
        mesh = self.c.upload(v, f)
        deformers = [m for m in self.c.models() if m.task == "deform"]
        self.assertTrue(deformers)
        with self.assertRaises(self.meshattn.errors.InvalidArgument) as e:
            self.c.deform(mesh, [1.0, 2.0], model=deformers[0].name)
        self.assertEqual(e.exception.field, "pose")
        with self.assertRaises(self.meshattn.errors.InvalidArgument) as e:
            self.c.describe(mesh, kind="exact_hks", hks_times=-3)
        self.assertEqual(e.exception.field, "hks_times")
        with self.assertRaises(ValueError):
            self.c.describe(mesh.id, order="upload")  # a bare id has no upload order

    def test_deform_in_caller_order_and_progress(self):
        v, f = torus(12, 8)
        verts = np.vstack([v, [[5.0, 5.0, 5.0]]])  # one unused vertex at the end
        mesh = self.c.upload(verts, f)
        model = [m for m in self.c.models() if m.task == "deform"][0]
        stages = []
        out = self.c.deform(mesh, np.zeros(model.pose_length), model=model.name,
                            progress=lambda stage, fraction, position: stages.append(stage))
        pos = out["positions"]
        self.assertEqual(pos.shape, (len(verts), 3))
        self.assertTrue(np.all(np.isnan(pos[-1])))
        self.assertTrue(np.all(np.isfinite(pos[:-1])))
        self.assertTrue(stages, "progress callbacks")

    def test_jobs_keep_the_order(self):
        v, f = torus(10, 6)
        verts = np.vstack([[7.0, 7.0, 7.0], v])
        mesh = self.c.upload(verts, f + 1)
        job = self.c.submit("describe", mesh, hks_times=4)
        hks = self.c.watch(job)["hks"]
        self.assertEqual(hks.shape, (len(verts), 4))
        self.assertTrue(np.all(np.isnan(hks[0])))
        self.assertEqual(self.c.get_job(job).state, self.meshattn.client.pb.JOB_STATE_SUCCEEDED)

    def test_deadline(self):
        v, f = torus(40, 30)
        mesh = self.c.upload(v, f)
        with self.assertRaises(self.meshattn.errors.DeadlineExceeded):
            self.c.operators(mesh, eigenpairs=120, timeout=1e-3)

    def test_retries_wait_for_the_servers_delay(self):
        import grpc
        from meshattn._rpc import status_pb2
        from google.protobuf import any_pb2

        class Refused(grpc.RpcError):
            def __init__(self, delay):
                info = status_pb2.RetryInfo()
                info.retry_delay.FromNanoseconds(int(delay * 1e9))
                detail = any_pb2.Any(type_url="type.googleapis.com/google.rpc.RetryInfo", value=info.SerializeToString())
                status = status_pb2.Status(code=8, message="queue full", details=[detail])
                self._trailers = (("grpc-status-details-bin", status.SerializeToString()),)

            def code(self):
                return grpc.StatusCode.RESOURCE_EXHAUSTED

            def details(self):
                return "queue full"

            def trailing_metadata(self):
                return self._trailers

        calls, slept = [], []
        import meshattn.client as mc
        real_sleep = mc.time.sleep
        mc.time.sleep = lambda s: slept.append(s)
        try:
            def attempt(t):
                calls.append(t)
                if len(calls) < 3:
                    raise Refused(0.25)
                return "ok"

            self.assertEqual(self.c._retrying(attempt, None), "ok")
            self.assertEqual(len(calls), 3)
            self.assertEqual(len(slept), 2)
            for s in slept:
                self.assertGreaterEqual(s, 0.25)
                self.assertLess(s, 0.25 * 1.11)
            # Out of retries: the typed error, with the delay the server asked for.
            client = self.meshattn.Client(ARGS.server, retries=1)
            with self.assertRaises(self.meshattn.errors.ResourceExhausted) as e:
                client._retrying(lambda t: (_ for _ in ()).throw(Refused(0.5)), None)
            self.assertAlmostEqual(e.exception.retry_delay, 0.5)
            client.close()
        finally:
            mc.time.sleep = real_sleep


def main():
    global ARGS
    p = argparse.ArgumentParser()
    p.add_argument("--server", required=True)
    p.add_argument("--package", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--work", required=True)
    ARGS, rest = p.parse_known_args()
    sys.path.insert(0, ARGS.package)
    unittest.main(argv=[sys.argv[0]] + rest, verbosity=2)


if __name__ == "__main__":
    main()
