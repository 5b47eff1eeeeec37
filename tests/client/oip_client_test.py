#!/usr/bin/python3
"""An Open Inference Protocol client against a real meshattn-server (run_client_test oip).

The stubs are generated here from proto/inference/grpc_predict_v2.proto alone (the standard
KServe v2 service), never from meshattn's own proto: what any OIP client sees.

    oip_client_test.py --server HOST:PORT --proto proto/ --work DIR
"""
import argparse
import os
import subprocess
import shutil
import sys

import numpy as np


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--server", required=True)
    p.add_argument("--proto", required=True)
    p.add_argument("--work", required=True)
    a = p.parse_args()
    out = os.path.join(a.work, "oip_stubs")
    os.makedirs(out, exist_ok=True)
    subprocess.check_call(["protoc", "--proto_path=" + os.path.join(a.proto, "inference"), "--python_out=" + out,
                           "--grpc_out=" + out, "--plugin=protoc-gen-grpc=" + shutil.which("grpc_python_plugin"),
                           os.path.join(a.proto, "inference", "grpc_predict_v2.proto")])
    sys.path.insert(0, out)
    import grpc
    import grpc_predict_v2_pb2 as pb
    import grpc_predict_v2_pb2_grpc as rpc

    stub = rpc.GRPCInferenceServiceStub(grpc.insecure_channel(a.server))

    def check(cond, what):
        if not cond:
            raise SystemExit("oip client: check failed: " + what)

    check(stub.ServerLive(pb.ServerLiveRequest()).live, "ServerLive")
    check(stub.ServerReady(pb.ServerReadyRequest()).ready, "ServerReady")
    meta = stub.ServerMetadata(pb.ServerMetadataRequest())
    check(meta.name == "meshattn", "ServerMetadata names the server")
    model = stub.ModelMetadata(pb.ModelMetadataRequest(name="test-hks"))
    check([t.name for t in model.inputs] == ["vertices", "faces"], "test-hks takes vertices and faces")
    check(model.outputs[0].name == "hks" and list(model.outputs[0].shape) == [-1, 16], "test-hks gives hks [-1, 16]")
    check(stub.ModelReady(pb.ModelReadyRequest(name="test-hks")).ready, "ModelReady")

    # A torus grid as float32 / int32 tensors.
    n, m = 24, 12
    u, v = np.meshgrid(np.arange(n) * 2 * np.pi / n, np.arange(m) * 2 * np.pi / m, indexing="ij")
    verts = np.stack([(1 + 0.35 * np.cos(v)) * np.cos(u), (1 + 0.35 * np.cos(v)) * np.sin(u), 0.35 * np.sin(v)],
                     -1).reshape(-1, 3).astype(np.float32)
    faces = []
    for i in range(n):
        for j in range(m):
            q = [i * m + j, ((i + 1) % n) * m + j, ((i + 1) % n) * m + (j + 1) % m, i * m + (j + 1) % m]
            faces += [(q[0], q[1], q[2]), (q[0], q[2], q[3])]
    faces = np.asarray(faces, dtype=np.int32)

    def request(raw=True):
        r = pb.ModelInferRequest(model_name="test-hks", id="py-1")
        for name, arr, dtype in (("vertices", verts, "FP32"), ("faces", faces, "INT32")):
            t = r.inputs.add(name=name, datatype=dtype, shape=list(arr.shape))
            if raw:
                r.raw_input_contents.append(arr.tobytes())
            elif dtype == "FP32":
                t.contents.fp32_contents.extend(arr.reshape(-1).tolist())
            else:
                t.contents.int_contents.extend(arr.reshape(-1).tolist())
        return r

    out = stub.ModelInfer(request(raw=True))
    check(out.id == "py-1" and out.model_name == "test-hks", "the response echoes id and model")
    check(out.outputs[0].name == "hks" and list(out.outputs[0].shape) == [len(verts), 16], "hks is [V, 16]")
    hks = np.frombuffer(out.raw_output_contents[0], dtype="<f4").reshape(len(verts), 16)
    check(np.all(np.isfinite(hks)), "finite values")
    typed = stub.ModelInfer(request(raw=False))
    check(np.array_equal(np.frombuffer(typed.raw_output_contents[0], dtype="<f4").reshape(hks.shape), hks),
          "typed contents give the same tensor")
    check(len(out.parameters["mesh_id"].string_param) == 64, "the stored mesh is named")

    bad = request()
    bad.inputs[0].shape[1] = 2
    try:
        stub.ModelInfer(bad)
        check(False, "a bad shape fails")
    except grpc.RpcError as e:
        check(e.code() == grpc.StatusCode.INVALID_ARGUMENT and "shape" in e.details(), "bad shape: INVALID_ARGUMENT")
    try:
        stub.ModelInfer(pb.ModelInferRequest(model_name="no-such-model"))
        check(False, "an unknown model fails")
    except grpc.RpcError as e:
        check(e.code() == grpc.StatusCode.NOT_FOUND, "unknown model: NOT_FOUND")
    print("oip client: all calls OK (%d vertices)" % len(verts))


if __name__ == "__main__":
    main()
