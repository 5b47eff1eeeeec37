"""The meshattn Python client package.

Installs offline for Debian's Python (python3-grpcio, python3-protobuf, python3-numpy):

    /usr/bin/python3 -m pip install --no-build-isolation --no-deps --target DIR client/python

The protobuf messages and gRPC stubs are generated while the package builds, from the repository's
proto/ folder, with protoc and grpc_python_plugin (Debian: protobuf-compiler,
protobuf-compiler-grpc): meshattn.v1 (the API), and the error details of google/rpc/status.proto
as the private package meshattn._rpc (same wire format; another library that defines google.rpc
can be imported beside it).
"""
import os
import shutil
import subprocess
import tempfile

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = os.path.dirname(os.path.abspath(__file__))
PROTO = os.path.normpath(os.path.join(HERE, "..", "..", "proto"))


def _protoc(proto_path, out, files):
    plugin = shutil.which("grpc_python_plugin")
    if not shutil.which("protoc") or not plugin:
        raise SystemExit("meshattn: building the package needs protoc and grpc_python_plugin "
                         "(apt-get install protobuf-compiler protobuf-compiler-grpc)")
    subprocess.check_call(["protoc", "--proto_path=" + proto_path, "--python_out=" + out, "--grpc_out=" + out,
                           "--plugin=protoc-gen-grpc=" + plugin] + files)


class BuildWithStubs(build_py):
    """build_py that also generates the messages and stubs into the build folder."""

    def run(self):
        super().run()
        out = self.build_lib
        if not os.path.isfile(os.path.join(PROTO, "meshattn", "v1", "meshattn.proto")):
            raise SystemExit("meshattn: cannot find proto/meshattn/v1/meshattn.proto beside client/python")
        _protoc(PROTO, out, [os.path.join(PROTO, "meshattn", "v1", "meshattn.proto")])
        # google.rpc's details under a package of our own: protobuf refuses two files defining one
        # symbol, and googleapis-common-protos may define google.rpc in the same process.
        with tempfile.TemporaryDirectory() as tmp:
            os.makedirs(os.path.join(tmp, "meshattn", "_rpc"))
            with open(os.path.join(PROTO, "google", "rpc", "status.proto")) as f:
                text = f.read().replace("package google.rpc;", "package meshattn._rpc;")
            with open(os.path.join(tmp, "meshattn", "_rpc", "status.proto"), "w") as f:
                f.write(text)
            _protoc(tmp, out, [os.path.join(tmp, "meshattn", "_rpc", "status.proto")])
        for pkg in ("v1", "_rpc"):
            open(os.path.join(out, "meshattn", pkg, "__init__.py"), "a").close()


setup(
    name="meshattn",
    version="0.2.0",
    description="Client of meshattn-server: learning on triangle meshes with intrinsic attention",
    license="MIT",
    packages=["meshattn"],
    python_requires=">=3.9",
    install_requires=["grpcio", "protobuf", "numpy"],
    cmdclass={"build_py": BuildWithStubs},
)
