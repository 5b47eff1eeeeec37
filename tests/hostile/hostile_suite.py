#!/usr/bin/python3
"""Hostile clients against a real meshattn-server (started by tests/hostile/run_hostile_suite).

Every case sends what a hostile or broken client would, checks the server's answer (a clear
status, never a crash, a hang or a silent wrong answer) and then that the server is still whole:
health SERVING, the reference mesh still returned, a small upload still completing. Traffic goes
to loopback only; every loop is bounded in count and time. Prints one line per case, a JSON
summary and "N passed, N failed"; exits 1 if any case failed.

    hostile_suite.py --server 127.0.0.1:PORT --metrics-port PORT --stubs DIR --data tests/data
        --phase main|after-restart --state FILE
"""
import argparse
import json
import os
import socket
import struct
import sys
import threading
import time


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--server", required=True)
    p.add_argument("--metrics-port", type=int, required=True)
    p.add_argument("--stubs", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--phase", choices=["main", "after-restart"], default="main")
    p.add_argument("--state", required=True, help="JSON file of acknowledged mesh ids, kept across the restart")
    args = p.parse_args()
    sys.path.insert(0, args.stubs)
    import grpc
    from meshattn.v1 import meshattn_pb2 as pb
    from meshattn.v1 import meshattn_pb2_grpc as rpc
    from meshattn_health import health_pb2, health_pb2_grpc

    channel = grpc.insecure_channel(args.server, options=[("grpc.max_receive_message_length", -1)])
    stub = rpc.MeshAttnStub(channel)
    health = health_pb2_grpc.HealthStub(channel)
    formats = {"obj": pb.MESH_FORMAT_OBJ, "ply": pb.MESH_FORMAT_PLY, "off": pb.MESH_FORMAT_OFF,
               "stl": pb.MESH_FORMAT_STL, "raw": pb.MESH_FORMAT_RAW, "gltf": pb.MESH_FORMAT_GLTF,
               "glb": pb.MESH_FORMAT_GLB}
    results = []
    acknowledged = json.load(open(args.state)) if os.path.exists(args.state) else []

    def upload(data, fmt, name="hostile", timeout=20, chunk=1 << 20, **meta):
        def messages():
            yield pb.UploadMeshRequest(metadata=pb.UploadMetadata(format=formats[fmt], name=name, **meta))
            for off in range(0, len(data), chunk):
                yield pb.UploadMeshRequest(chunk=data[off:off + chunk])
        response = stub.UploadMesh(messages(), timeout=timeout)
        acknowledged.append(response.mesh.mesh_id)
        return response

    def expect_refused(data, fmt, codes=("INVALID_ARGUMENT", "RESOURCE_EXHAUSTED"), words=None, **meta):
        """The upload must end at once with one of `codes`, a bounded printable message naming it."""
        start = time.monotonic()
        try:
            upload(data, fmt, **meta)
        except grpc.RpcError as e:
            took = time.monotonic() - start
            message = e.details() or ""
            if e.code().name not in codes:
                return f"{e.code().name}: {message[:200]}"
            if not message or len(message) > 600 or any(ord(c) < 0x20 or ord(c) > 0x7e for c in message):
                return f"unclear message: {message[:200]!r}"
            if words and words not in message:
                return f"message does not say '{words}': {message[:200]}"
            if took > 10:
                return f"took {took:.1f} s"
            return None
        return "accepted"

    reference = open(os.path.join(args.data, "torus.obj"), "rb").read()
    small = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 3 1 4\n"

    def whole():
        """The server after a case: SERVING, the reference mesh there, a small upload completing."""
        status = health.Check(health_pb2.HealthCheckRequest(service=""), timeout=5).status
        if status != health_pb2.HealthCheckResponse.SERVING:
            return "health is not SERVING"
        if stub.GetMesh(pb.GetMeshRequest(mesh_id=reference_id), timeout=5).mesh_id != reference_id:
            return "the reference mesh is gone"
        if upload(small, "obj", name="small", timeout=10).mesh.num_vertices != 4:
            return "a small upload failed"
        return None

    def case(name, body):
        start = time.monotonic()
        try:
            problem = body()
        except Exception as e:  # an unexpected RPC error or a broken connection is a failure
            problem = f"{type(e).__name__}: {str(e)[:300]}"
        if problem is None:
            try:
                problem = whole()
                problem = None if problem is None else "after the case: " + problem
            except Exception as e:
                problem = f"after the case: {type(e).__name__}: {str(e)[:300]}"
        results.append({"case": name, "ok": problem is None, "seconds": round(time.monotonic() - start, 3),
                        "problem": problem})
        print(("ok   " if problem is None else "FAIL ") + name + ("" if problem is None else ": " + problem), flush=True)

    if args.phase == "after-restart":
        reference_id = acknowledged[0]
        def all_there():
            missing = []
            for mesh_id in sorted(set(acknowledged)):
                try:
                    stub.GetMesh(pb.GetMeshRequest(mesh_id=mesh_id), timeout=5)
                except grpc.RpcError as e:
                    missing.append(f"{mesh_id[:12]} ({e.code().name})")
            return None if not missing else f"{len(missing)} acknowledged meshes lost: {', '.join(missing[:5])}"
        case(f"restart: all {len(set(acknowledged))} acknowledged meshes are still there", all_there)
        return finish(results, args.state, acknowledged)

    reference_id = upload(reference, "obj", name="reference").mesh.mesh_id

    # --- the inputs that crashed or wedged the first round, and the classes around them ---------
    off45 = b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n4294967295 0 1 2\n"
    case("OFF face claiming 4294967295 corners (45 bytes)", lambda: expect_refused(off45, "off", words="4294967295"))
    case("headerless OFF with the same face", lambda: expect_refused(off45[4:], "off"))
    case("OFF counts that overflow int64", lambda: expect_refused(b"OFF\n99999999999999999999999 1 0\n", "off"))
    case("OFF declaring 5e6 vertices in 20 bytes", lambda: expect_refused(b"OFF\n5000000 1 0\n0 0 0\n", "off"))
    case("PLY without end_header", lambda: expect_refused(
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n", "ply", words="end_header"))
    ply_head = (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                b"property float z\nelement face 1\nproperty list int int vertex_indices\nend_header\n")
    ply_body = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0)
    case("binary PLY face list of -1 corners", lambda: expect_refused(
        ply_head + ply_body + struct.pack("<i3i", -1, 0, 1, 2), "ply", words="-1"))
    case("binary PLY face list of 2^31-1 corners", lambda: expect_refused(
        ply_head + ply_body + struct.pack("<i3i", 2**31 - 1, 0, 1, 2), "ply"))
    ascii_ply = (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                 b"element face 1\nproperty list uint int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n"
                 b"4294967295 0 1 2\n")
    case("ASCII PLY face list of 4294967295 corners", lambda: expect_refused(ascii_ply, "ply"))

    def every_header_cut():
        whole_ply = ascii_ply.replace(b"4294967295 0 1 2", b"3 0 1 2")
        upload(whole_ply, "ply")  # the uncut file is fine
        end = whole_ply.index(b"end_header") + len(b"end_header\n")
        for n in range(1, end + 12):
            problem = expect_refused(whole_ply[:n], "ply")
            if problem:
                return f"cut at byte {n}: {problem}"
        return None
    case("PLY cut at every header position", every_header_cut)

    def every_cut(name, fmt):
        data = open(os.path.join(args.data, name), "rb").read()
        step = max(1, len(data) // 40)
        for n in range(1, len(data), step):
            try:
                upload(data[:n], fmt, timeout=10)
            except grpc.RpcError as e:
                if e.code().name not in ("INVALID_ARGUMENT",):
                    return f"cut at byte {n}: {e.code().name}: {(e.details() or '')[:200]}"
        return None
    for name, fmt in [("torus.obj", "obj"), ("disk.off", "off"), ("two_octahedra.ply", "ply"), ("tetrahedron.stl", "stl")]:
        case(f"{name} cut at 40 positions", lambda name=name, fmt=fmt: every_cut(name, fmt))

    for device in ("/dev/zero", "/dev/urandom", "/etc/passwd"):
        def mtllib(device=device):
            data = f"mtllib {device}\nusemtl m\n".encode() + small
            start = time.monotonic()
            r = upload(data, "obj")
            took = time.monotonic() - start
            return None if r.mesh.num_vertices == 4 and took < 5 else f"took {took:.1f} s"
        case(f"OBJ mtllib {device} is ignored, not opened", mtllib)

    case("UTF-16 OBJ", lambda: expect_refused("\ufeffv 0 0 0\nf 1 1 1\n".encode("utf-16-be"), "obj"))
    case("random bytes as every format", lambda: next(
        (f"{fmt}: {p}" for fmt in ("obj", "ply", "off", "stl") for p in [expect_refused(os.urandom(4096), fmt)] if p),
        None))
    case("binary STL declaring 10^9 triangles", lambda: expect_refused(
        b" " * 80 + struct.pack("<I", 10**9) + b"\0" * 50, "stl"))

    # glTF: external files are never read, lying accessors and node graphs are refused, every cut of
    # the committed GLB ends cleanly.
    def gltf_doc(**changes):
        positions = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0) + struct.pack("<3I", 0, 1, 2)
        import base64
        doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
               "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
               "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"},
                             {"bufferView": 1, "componentType": 5125, "count": 3, "type": "SCALAR"}],
               "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 36},
                               {"buffer": 0, "byteOffset": 36, "byteLength": 12}],
               "buffers": [{"byteLength": 48, "uri": "data:application/octet-stream;base64,"
                            + base64.b64encode(positions).decode()}]}
        for path, value in changes.items():
            node = doc
            keys = path.split(".")
            for k in keys[:-1]:
                node = node[int(k)] if k.isdigit() else node[k]
            node[int(keys[-1]) if keys[-1].isdigit() else keys[-1]] = value
        return json.dumps(doc).encode()

    for uri in ("/etc/passwd", "file:///etc/shadow", "../../../../etc/hostname", "/dev/zero"):
        case(f"glTF buffer at {uri} is refused, not read", lambda uri=uri: expect_refused(
            gltf_doc(**{"buffers.0.uri": uri}), "gltf"))
    case("glTF accessor of 10^9 elements", lambda: expect_refused(gltf_doc(**{"accessors.0.count": 10**9}), "gltf"))
    case("glTF node cycle", lambda: expect_refused(
        gltf_doc(nodes=[{"mesh": 0, "children": [1]}, {"children": [0]}]), "gltf", words="tree"))
    case("glTF mesh instanced 10^5 times", lambda: expect_refused(
        gltf_doc(nodes=[{"mesh": 0}] * 100000, scenes=[{"nodes": list(range(100000))}]), "gltf"))
    case("two_tetrahedra.glb cut at 40 positions", lambda: every_cut("two_tetrahedra.glb", "glb"))

    def raw(vertices, faces):
        return struct.pack(f"<{len(vertices)}d", *vertices) + struct.pack(f"<{len(faces)}i", *faces)
    case("RAW coordinates near 1e308 (area overflows)", lambda: expect_refused(
        raw([0, 0, 0, 1e308, 0, 0, 0, 1e308, 0], [0, 1, 2]), "raw", words="not finite", raw_vertex_count=3,
        raw_face_count=1))
    case("RAW NaN coordinate", lambda: expect_refused(
        raw([0, 0, 0, float("nan"), 0, 0, 0, 1, 0], [0, 1, 2]), "raw", raw_vertex_count=3, raw_face_count=1))
    case("RAW index out of range", lambda: expect_refused(
        raw([0, 0, 0, 1, 0, 0, 0, 1, 0], [0, 1, 7]), "raw", raw_vertex_count=3, raw_face_count=1))
    case("RAW counts that do not match the bytes", lambda: expect_refused(
        raw([0, 0, 0], [0]), "raw", raw_vertex_count=1000, raw_face_count=1000))
    case("a 1 MiB name", lambda: expect_refused(small, "obj", name="n" * (1 << 20), words="metadata.name"))

    def crafted_weld():
        # 30,000 vertices whose bit patterns collide in a naive hash: welding must stay fast.
        coords = []
        for i in range(30000):
            coords += [float(i) * 2.0**20, 0.0, 0.0]
        faces = [i for t in range(29998) for i in (t, t + 1, t + 2)]
        start = time.monotonic()
        try:
            upload(raw(coords, faces), "raw", weld=True, raw_vertex_count=30000, raw_face_count=29998)
        except grpc.RpcError as e:
            if e.code().name != "INVALID_ARGUMENT":
                return f"{e.code().name}: {e.details()}"
        took = time.monotonic() - start
        return None if took < 10 else f"welding took {took:.1f} s"
    case("welding crafted coordinates", crafted_weld)

    def many_components():
        data = open(os.path.join(args.data, "many_components.obj"), "rb").read()
        mesh_id = upload(data, "obj").mesh.mesh_id
        events = list(stub.ComputeOperators(pb.ComputeOperatorsRequest(
            mesh_id=mesh_id, operators=pb.OperatorOptions(mode=pb.OPERATOR_MODE_ROBUST, eigenpairs=128),
            return_eigenvalues=True), timeout=120))
        summary = events[-1].summary
        values = list(summary.eigenvalues)
        return None if len(values) == 128 and max(values) == 0.0 else f"eigenvalues {values[:4]}..."
    case("320 components: operators with k = 128 are their zero modes", many_components)

    def operators_end_cleanly(data, fmt, mode):
        """Upload (refusal is fine) and ask for operators: a result or a clear status, never a crash."""
        try:
            mesh_id = upload(data, fmt).mesh.mesh_id
        except grpc.RpcError as e:
            return None if e.code().name == "INVALID_ARGUMENT" else f"upload: {e.code().name}"
        try:
            list(stub.ComputeOperators(pb.ComputeOperatorsRequest(
                mesh_id=mesh_id, operators=pb.OperatorOptions(mode=mode, eigenpairs=16)), timeout=60))
        except grpc.RpcError as e:
            if e.code().name not in ("INVALID_ARGUMENT", "FAILED_PRECONDITION") or not e.details():
                return f"operators: {e.code().name}: {(e.details() or '')[:200]}"
        return None
    fan = "v 0 0 0\nv 1 0 0\n" + "".join(f"v 0.5 {0.1 * i} {1 + 0.01 * i}\n" for i in range(1000)) + \
          "".join(f"f 1 2 {i + 3}\n" for i in range(1000))
    point = "".join("v 1 1 1\n" for _ in range(50)) + "".join(f"f {i + 1} {i + 2} {i + 3}\n" for i in range(48))
    duplicates = small + small[small.index(b"f"):] * 20
    for label, data in [("1000 triangles on one edge (non-manifold)", fan.encode()),
                        ("every vertex at one point", point.encode()),
                        ("each face repeated 21 times", duplicates)]:
        for mode, mode_name in [(pb.OPERATOR_MODE_STRICT, "strict"), (pb.OPERATOR_MODE_ROBUST, "robust")]:
            case(f"{label}: {mode_name} operators end cleanly",
                 lambda data=data, mode=mode: operators_end_cleanly(data, "obj", mode))

    # --- slow, idle and concurrent clients ---------------------------------------------------
    def idle_upload():
        gate = threading.Event()
        def messages():
            yield pb.UploadMeshRequest(metadata=pb.UploadMetadata(format=pb.MESH_FORMAT_OBJ, name="idle"))
            gate.wait(15)  # sends nothing more
        start = time.monotonic()
        try:
            stub.UploadMesh(messages(), timeout=15)
            return "an idle upload was accepted"
        except grpc.RpcError as e:
            took = time.monotonic() - start
            gate.set()
            if e.code().name != "CANCELLED" or took > 8:
                return f"{e.code().name} after {took:.1f} s"
        return None
    case("an idle upload is cancelled after the idle timeout", idle_upload)

    def too_many_open():
        gates = [threading.Event() for _ in range(10)]
        outcomes = [None] * 10
        def hold(i):
            def messages():
                yield pb.UploadMeshRequest(metadata=pb.UploadMetadata(format=pb.MESH_FORMAT_OBJ, name=f"held{i}"))
                yield pb.UploadMeshRequest(chunk=small[:10])
                gates[i].wait(10)
                yield pb.UploadMeshRequest(chunk=small[10:])
            try:
                outcomes[i] = stub.UploadMesh(messages(), timeout=15).mesh.num_vertices
            except grpc.RpcError as e:
                outcomes[i] = e.code().name
        threads = [threading.Thread(target=hold, args=(i,)) for i in range(10)]
        for t in threads:
            t.start()
            time.sleep(0.05)
        time.sleep(0.5)
        for g in gates:
            g.set()
        for t in threads:
            t.join(20)
        refused = sum(1 for o in outcomes if o == "RESOURCE_EXHAUSTED")
        done = sum(1 for o in outcomes if o == 4)
        return None if refused == 4 and done == 6 else f"outcomes {outcomes}"
    case("10 uploads held open with a budget of 6: 4 refused, 6 complete", too_many_open)

    def identical_uploads():
        data = open(os.path.join(args.data, "disk.off"), "rb").read()
        out = [None] * 6  # the suite's server allows 6 open uploads
        def one(i):
            try:
                r = upload(data, "off", name=f"same{i}")
                out[i] = (r.mesh.mesh_id, r.created)
            except grpc.RpcError as e:
                out[i] = e.code().name
        threads = [threading.Thread(target=one, args=(i,)) for i in range(6)]
        [t.start() for t in threads]
        [t.join(30) for t in threads]
        if not all(isinstance(o, tuple) for o in out):
            return f"outcomes {out}"
        ids = {o[0] for o in out}
        created = sum(1 for o in out if o[1])
        return None if len(ids) == 1 and created == 1 else f"{len(ids)} ids, {created} created: {out}"
    case("6 identical uploads at once store one mesh, created once", identical_uploads)

    def delete_during_job():
        mesh_id = upload(open(os.path.join(args.data, "hand_posed.obj"), "rb").read(), "obj").mesh.mesh_id
        acknowledged.remove(mesh_id)
        job = stub.SubmitJob(pb.SubmitJobRequest(describe=pb.DescribeRequest(
            mesh_id=mesh_id, kind=pb.DESCRIPTOR_KIND_EXACT_HKS)), timeout=10)
        stub.DeleteMesh(pb.DeleteMeshRequest(mesh_id=mesh_id), timeout=10)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            state = stub.GetJob(pb.GetJobRequest(job_id=job.job_id), timeout=5).state
            if state in (pb.JOB_STATE_SUCCEEDED, pb.JOB_STATE_FAILED, pb.JOB_STATE_CANCELLED):
                return None
            time.sleep(0.1)
        return "the job never ended"
    case("delete a mesh while its job runs", delete_during_job)

    def stalled_scrape():
        stalled = socket.create_connection(("127.0.0.1", args.metrics_port))
        stalled.send(b"GET /metr")  # and nothing more
        worst = 0.0
        for _ in range(10):
            start = time.monotonic()
            s = socket.create_connection(("127.0.0.1", args.metrics_port), timeout=5)
            s.sendall(b"GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n")
            answer = b""
            while chunk := s.recv(65536):
                answer += chunk
            s.close()
            worst = max(worst, time.monotonic() - start)
            if not answer.startswith(b"HTTP/1.1 200"):
                return f"scrape answered {answer[:40]!r}"
        stalled.close()
        results.append({"measure": "scrape_latency_with_stalled_client_ms", "value": round(worst * 1000, 2)})
        return None if worst < 0.1 else f"a scrape took {worst * 1000:.0f} ms"
    case("a stalled /metrics client delays no scrape by 100 ms", stalled_scrape)

    return finish(results, args.state, acknowledged)


def finish(results, state, acknowledged):
    json.dump(sorted(set(acknowledged), key=acknowledged.index), open(state, "w"))
    cases = [r for r in results if "case" in r]
    passed = sum(r["ok"] for r in cases)
    print(json.dumps({"hostile_cases": len(cases), "passed": passed,
                      "measures": {r["measure"]: r["value"] for r in results if "measure" in r}}))
    print(f"{passed} passed, {len(cases) - passed} failed")
    return 0 if passed == len(cases) else 1


if __name__ == "__main__":
    sys.exit(main())
