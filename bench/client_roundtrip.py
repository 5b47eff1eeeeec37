#!/usr/bin/python3
"""What callers wait for, each against its reference in the same run, on one embedded server:

  python_vs_cli  a mesh of --vertices vertices (a torus grid) sent as arrays by the Python package
                 (client/python, installed into a temporary folder), its exact HKS back as numpy in
                 the caller's order; against the C++ CLI (`meshattn describe FILE.ply --json`) on the
                 same mesh as a binary PLY. Operators are computed once first (both requests then
                 hit the cache, as the mesh is the same); median of --repeats, interleaved.
  oip_vs_v1      ModelInfer of the Open Inference Protocol (a stub generated from
                 proto/inference/grpc_predict_v2.proto, vertices and faces sent each call) against
                 meshattn.v1 Describe of the same model on the uploaded mesh (the package), p50 and
                 p99 of --calls calls each, interleaved; a torus grid of some 300 vertices and the
                 bundled `hks` model.

    /usr/bin/python3 bench/client_roundtrip.py [--bin build/bin] [--vertices 100000] [--repeats 5] [--calls 300]

Prints one JSON object.
"""
import argparse
import json
import os
import shutil
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import time

import numpy as np


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def torus_grid(vertices):
    n = int(round(np.sqrt(vertices * 1.6)))
    m = max(3, vertices // n)
    u, v = np.meshgrid(np.arange(n) * 2 * np.pi / n, np.arange(m) * 2 * np.pi / m, indexing="ij")
    verts = np.stack([(1 + 0.35 * np.cos(v)) * np.cos(u), (1 + 0.35 * np.cos(v)) * np.sin(u), 0.35 * np.sin(v)],
                     -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    a, b = i * m + j, ((i + 1) % n) * m + j
    c, d = ((i + 1) % n) * m + (j + 1) % m, i * m + (j + 1) % m
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return verts, faces.astype(np.int32)


def write_ply(path, verts, faces):
    with open(path, "wb") as f:
        f.write(("ply\nformat binary_little_endian 1.0\nelement vertex %d\nproperty double x\nproperty double y\n"
                 "property double z\nelement face %d\nproperty list uchar int vertex_indices\nend_header\n"
                 % (len(verts), len(faces))).encode())
        f.write(verts.astype("<f8").tobytes())
        rows = np.empty(len(faces), dtype=[("n", "u1"), ("i", "<i4", 3)])
        rows["n"], rows["i"] = 3, faces
        f.write(rows.tobytes())


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    p.add_argument("--bin", default=os.path.join(root, "build", "bin"))
    p.add_argument("--models", default=os.path.join(root, "models"))
    p.add_argument("--vertices", type=int, default=100_000)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--calls", type=int, default=300)
    args = p.parse_args()

    work = tempfile.mkdtemp(prefix="meshattn-roundtrip-")
    server = None
    try:
        # The package, installed as its README says, from a copy of the sources.
        src = os.path.join(work, "src")
        shutil.copytree(os.path.join(root, "proto"), os.path.join(src, "proto"))
        shutil.copytree(os.path.join(root, "client", "python"), os.path.join(src, "client", "python"),
                        ignore=shutil.ignore_patterns("build", "gen", "*.egg-info"))
        subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-build-isolation", "--no-deps",
                        "--target", os.path.join(work, "site"), os.path.join(src, "client", "python")], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        sys.path.insert(0, os.path.join(work, "site"))
        stubs = os.path.join(work, "oip")
        os.makedirs(stubs)
        subprocess.run(["protoc", "--proto_path=" + os.path.join(root, "proto", "inference"), "--python_out=" + stubs,
                        "--grpc_out=" + stubs, "--plugin=protoc-gen-grpc=" + shutil.which("grpc_python_plugin"),
                        os.path.join(root, "proto", "inference", "grpc_predict_v2.proto")], check=True)
        sys.path.insert(0, stubs)
        import grpc
        import grpc_predict_v2_pb2 as oip
        import grpc_predict_v2_pb2_grpc as oip_rpc
        import meshattn

        port = free_port()
        log = open(os.path.join(work, "server.log"), "wb")
        server = subprocess.Popen([os.path.join(args.bin, "meshattn-server"), "--listen", "127.0.0.1:%d" % port,
                                   "--metrics_listen", "127.0.0.1:%d" % free_port(), "--models", args.models,
                                   "--data_directory", os.path.join(work, "data"), "--threads", "1"],
                                  stdout=log, stderr=subprocess.STDOUT)
        address = "127.0.0.1:%d" % port
        client = meshattn.Client(address, timeout=600)
        deadline = time.monotonic() + 120
        while True:
            try:
                if client.health():
                    break
            except meshattn.MeshAttnError:
                pass
            if time.monotonic() > deadline or server.poll() is not None:
                raise SystemExit("the server did not start: " + open(log.name).read()[-2000:])
            time.sleep(0.1)

        # --- Python package against the CLI, one large mesh ------------------------------------
        verts, faces = torus_grid(args.vertices)
        ply = os.path.join(work, "mesh.ply")
        write_ply(ply, verts, faces)
        cli = [os.path.join(args.bin, "meshattn"), "--server", address, "--json", "describe", ply, "--kind",
               "exact-hks", "--times", "16"]
        first = client.upload(verts, faces)
        client.operators(first, eigenpairs=128)  # the one operator computation both then reuse
        py_times, cli_times = [], []
        for _ in range(args.repeats):
            t = time.perf_counter()
            mesh = client.upload(verts, faces)
            hks = client.describe(mesh, hks_times=16)["hks"]
            py_times.append(time.perf_counter() - t)
            assert hks.shape == (len(verts), 16) and mesh.id == first.id
            t = time.perf_counter()
            subprocess.run(cli, check=True, stdout=subprocess.DEVNULL)
            cli_times.append(time.perf_counter() - t)

        # --- OIP ModelInfer against meshattn.v1 Describe, the small torus --------------------
        tv, tf = torus_grid(288)
        tv32 = tv.astype(np.float32)
        stub = oip_rpc.GRPCInferenceServiceStub(grpc.insecure_channel(address))
        mesh = client.upload(tv32.astype(np.float64), tf)
        request = oip.ModelInferRequest(model_name="hks")
        for name, arr, dtype in (("vertices", tv32, "FP32"), ("faces", tf, "INT32")):
            request.inputs.add(name=name, datatype=dtype, shape=list(arr.shape))
            request.raw_input_contents.append(arr.tobytes())
        reference = client.describe(mesh, kind="predicted_hks", model="hks")["hks"]
        answer = np.frombuffer(stub.ModelInfer(request).raw_output_contents[0], "<f4").reshape(reference.shape)
        assert np.array_equal(answer, reference), "OIP and meshattn.v1 disagree"
        oip_ms, v1_ms = [], []
        for _ in range(args.calls):
            t = time.perf_counter()
            stub.ModelInfer(request)
            oip_ms.append(1e3 * (time.perf_counter() - t))
            t = time.perf_counter()
            client.describe(mesh, kind="predicted_hks", model="hks")
            v1_ms.append(1e3 * (time.perf_counter() - t))

        def pct(v, q):
            return float(np.percentile(v, q))

        py, cl = statistics.median(py_times), statistics.median(cli_times)
        print(json.dumps({
            "python_vs_cli": {
                "vertices": len(verts), "faces": len(faces), "hks_times": 16, "repeats": args.repeats,
                "python_seconds_median": round(py, 4), "cli_seconds_median": round(cl, 4),
                "python_over_cli": round(py / cl, 3), "target_at_most": 1.5,
            },
            "oip_vs_v1": {
                "vertices": len(tv), "model": "hks", "calls": args.calls,
                "oip_p50_ms": round(pct(oip_ms, 50), 3), "v1_p50_ms": round(pct(v1_ms, 50), 3),
                "oip_p99_ms": round(pct(oip_ms, 99), 3), "v1_p99_ms": round(pct(v1_ms, 99), 3),
                "p50_overhead_ms": round(pct(oip_ms, 50) - pct(v1_ms, 50), 3), "target_overhead_at_most_ms": 1.0,
            },
        }, indent=2))
    finally:
        if server is not None:
            server.terminate()
            server.wait(timeout=30)
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
