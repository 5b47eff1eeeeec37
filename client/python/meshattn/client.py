"""The meshattn client: meshes in as numpy arrays, trimesh-like objects or files; results out as
numpy arrays, by default in the caller's vertex order.

    import meshattn, numpy as np
    with meshattn.Client("localhost:50051") as c:
        mesh = c.upload(vertices, faces)             # (V, 3) floats, (F, 3) ints; or c.upload("bunny.obj")
        hks = c.describe(mesh, hks_times=16)["hks"]  # (V, 16) float32, row v = the caller's vertex v
        pos = c.deform(mesh, pose)["positions"]      # (V, 3)

Every call retries RESOURCE_EXHAUSTED and UNAVAILABLE after the delay the server asks for (or a
short exponential backoff), within the call's deadline, and raises a typed error of
meshattn.errors otherwise. Long calls report progress to an optional callback
`progress(stage, fraction, queue_position)`.
"""
import os
import random
import time

import grpc
import numpy as np

from meshattn import errors
from meshattn.v1 import meshattn_pb2 as pb
from meshattn.v1 import meshattn_pb2_grpc as rpc

MESH_ID_HEADER = "x-mesh-id"  # a balancer hashes it, so one mesh's calls meet one front end
_CHUNK = 1 << 20  # bytes per upload message (the server's limit)
_FORMATS = {
    ".obj": pb.MESH_FORMAT_OBJ,
    ".ply": pb.MESH_FORMAT_PLY,
    ".off": pb.MESH_FORMAT_OFF,
    ".stl": pb.MESH_FORMAT_STL,
    ".gltf": pb.MESH_FORMAT_GLTF,
    ".glb": pb.MESH_FORMAT_GLB,
}
_RETRIED = (grpc.StatusCode.RESOURCE_EXHAUSTED, grpc.StatusCode.UNAVAILABLE)
_DESCRIPTORS = {
    "exact_hks": pb.DESCRIPTOR_KIND_EXACT_HKS,
    "predicted_hks": pb.DESCRIPTOR_KIND_PREDICTED_HKS,
    "signals": pb.DESCRIPTOR_KIND_CANONICAL_SIGNALS,
    "features": pb.DESCRIPTOR_KIND_FEATURES,
}
_MODES = {"strict": pb.OPERATOR_MODE_STRICT, "robust": pb.OPERATOR_MODE_ROBUST}


class Mesh:
    """A stored mesh as one upload made it.

    `id` is the content id (the same surface uploaded twice has one id); `upload_id` names this
    upload's maps onto it: `vertex_map[v]` is the stored row of the caller's vertex v (-1 if it was
    dropped), `face_map[f]` the first stored triangle of face f (-1 if dropped), `triangle_faces[t]`
    the caller's face of stored triangle t. `order` is where results go by default: "upload" (the
    caller's order; the default for arrays and mesh objects) or "stored" (the default for files,
    whose vertex order an STL or a welded upload does not keep).
    """

    def __init__(self, response, order):
        self.info = response.mesh
        self.id = response.mesh.mesh_id
        self.upload_id = response.upload_id
        self.created = response.created
        self.vertex_map = np.asarray(response.vertex_map, dtype=np.int64)
        self.face_map = np.asarray(response.face_map, dtype=np.int64)
        self.triangle_faces = np.asarray(response.triangle_faces, dtype=np.int64)
        self.order = order
        # glTF uploads with keep_skin: joint names, and (V, 4) joints and weights per uploaded vertex.
        self.skin = None
        if response.HasField("skin"):
            s = response.skin
            self.skin = {"joint_names": list(s.joint_names),
                         "joints": np.asarray(s.joints, dtype=np.int32).reshape(-1, 4),
                         "weights": np.asarray(s.weights, dtype=np.float32).reshape(-1, 4)}

    @property
    def num_vertices(self):
        """Stored vertices (result rows in the stored order)."""
        return self.info.num_vertices

    @property
    def num_faces(self):
        return self.info.num_faces

    def __repr__(self):
        return "Mesh(id=%s..., %d vertices, %d faces, order=%s)" % (self.id[:12], self.num_vertices, self.num_faces,
                                                                    self.order)


class Result:
    """A task's arrays (numpy, by name) and its summary (a meshattn.v1.TaskSummary)."""

    def __init__(self, arrays, summary, job_id):
        self.arrays = arrays
        self.summary = summary
        self.job_id = job_id

    def __getitem__(self, name):
        return self.arrays[name]

    def __contains__(self, name):
        return name in self.arrays

    def keys(self):
        return self.arrays.keys()

    @property
    def eigenvalues(self):
        return np.asarray(self.summary.eigenvalues, dtype=np.float64)

    @property
    def scalars(self):
        return dict(self.summary.scalars)

    def __repr__(self):
        shapes = ", ".join("%s %s" % (k, v.shape) for k, v in self.arrays.items())
        return "Result(%s; job %s)" % (shapes, self.job_id)


def _collect(stream, progress, on_chunk=None):
    """Reads a task stream into a Result: progress to the callback, chunks into numpy arrays."""
    arrays, summary, job = {}, None, ""
    for event in stream:
        job = event.job_id or job
        kind = event.WhichOneof("event")
        if kind == "progress":
            if progress:
                p = event.progress
                progress(p.stage, p.fraction, p.queue_position)
        elif kind == "chunk":
            if on_chunk:
                on_chunk()
            c = event.chunk
            integer = c.element == pb.ARRAY_ELEMENT_INT64 or len(c.indices) > 0
            a = arrays.get(c.name)
            if a is None:
                a = arrays[c.name] = np.empty((c.rows, c.columns), dtype=np.int64 if integer else np.float32)
            if c.packed:
                values = np.frombuffer(c.packed, dtype="<i8" if integer else "<f4")
            elif integer:
                values = np.fromiter(c.indices, dtype=np.int64, count=len(c.indices))
            else:
                values = np.fromiter(c.values, dtype=np.float32, count=len(c.values))
            start = c.row_offset * c.columns
            a.reshape(-1)[start:start + values.size] = values
        else:
            summary = event.summary
    if summary is None:
        raise errors.MeshAttnError(grpc.StatusCode.INTERNAL, "the task stream ended without a summary")
    return Result(arrays, summary, job)


def _mesh_arrays(mesh, faces):
    """(vertices, faces) from arrays or any object with .vertices and .faces (trimesh, Open3D wrappers)."""
    if faces is None:
        if not (hasattr(mesh, "vertices") and hasattr(mesh, "faces")):
            raise TypeError("upload takes a path, (vertices, faces), or an object with .vertices and .faces")
        mesh, faces = mesh.vertices, mesh.faces
    v = np.ascontiguousarray(np.asarray(mesh, dtype="<f8"))
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError("vertices must be (V, 3), not %s" % (v.shape,))
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError("faces must be (F, 3) triangles, not %s" % (f.shape,))
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError("faces reference vertices outside [0, %d)" % len(v))
    return v, np.ascontiguousarray(f, dtype="<i4")


class Client:
    """A connection to a meshattn server.

    address: "host:port". token: a bearer token, sent on every call. tls: True for TLS with the
    system's roots, or the PEM bytes (or path) of the root certificates. timeout: the default
    deadline of a call in seconds (None: none). retries: attempts after the first for refusals
    that carry a retry delay (queue full, draining) and for an unreachable server.
    """

    def __init__(self, address="localhost:50051", token=None, tls=False, timeout=None, retries=4,
                 max_retry_delay=30.0, options=None):
        opts = [("grpc.max_receive_message_length", -1)] + list(options or [])
        if tls:
            roots = None
            if isinstance(tls, (bytes, str)) and not isinstance(tls, bool):
                roots = tls if isinstance(tls, bytes) else open(tls, "rb").read()
            self._channel = grpc.secure_channel(address, grpc.ssl_channel_credentials(root_certificates=roots), opts)
        else:
            self._channel = grpc.insecure_channel(address, opts)
        self._stub = rpc.MeshAttnStub(self._channel)
        self._auth = [("authorization", "Bearer " + token)] if token else []
        self.timeout = timeout
        self.retries = retries
        self.max_retry_delay = max_retry_delay

    def close(self):
        self._channel.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- plumbing ---------------------------------------------------------------------------

    def _metadata(self, mesh_id=None):
        return self._auth + ([(MESH_ID_HEADER, mesh_id)] if mesh_id else [])

    def _retrying(self, attempt, timeout, retry_allowed=lambda: True):
        """Runs attempt(remaining_seconds) with retries and the deadline; raises typed errors."""
        timeout = self.timeout if timeout is None else timeout
        deadline = None if timeout is None else time.monotonic() + timeout
        for n in range(self.retries + 1):
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                return attempt(remaining)
            except grpc.RpcError as e:
                error = errors.from_rpc_error(e)
            if error.code not in _RETRIED or n == self.retries or not retry_allowed():
                raise error
            delay = error.retry_delay if error.retry_delay is not None else min(2.0, 0.1 * 2 ** n)
            delay = min(delay, self.max_retry_delay) * (1 + 0.1 * random.random())
            if deadline is not None and time.monotonic() + delay >= deadline:
                raise error
            time.sleep(delay)
        raise AssertionError("unreachable")

    def _unary(self, method, request, mesh_id=None, timeout=None):
        return self._retrying(lambda t: method(request, metadata=self._metadata(mesh_id), timeout=t), timeout)

    def _task(self, method, request, mesh_id, progress, timeout):
        """A streaming task; retried only while no array chunk has arrived (then it fails as it is)."""
        chunks = []

        def attempt(t):
            stream = method(request, metadata=self._metadata(mesh_id), timeout=t)
            return _collect(stream, progress, on_chunk=lambda: chunks.append(1))

        return self._retrying(attempt, timeout, retry_allowed=lambda: not chunks)

    @staticmethod
    def _id(mesh):
        """The mesh id of a Mesh or of a bare id."""
        return mesh.id if isinstance(mesh, Mesh) else str(mesh)

    @staticmethod
    def _upload_id(mesh, order):
        """The upload id to send: results in the caller's order unless asked for the stored one."""
        if not isinstance(mesh, Mesh):
            if order == "upload":
                raise ValueError("order='upload' needs the Mesh an upload returned, not a bare id")
            return ""
        order = mesh.order if order is None else order
        if order not in ("upload", "stored"):
            raise ValueError("order must be 'upload' or 'stored', not %r" % (order,))
        return mesh.upload_id if order == "upload" else ""

    @staticmethod
    def _operators(eigenpairs, mode):
        if mode not in _MODES:
            raise ValueError("mode must be 'strict' or 'robust', not %r" % (mode,))
        return pb.OperatorOptions(mode=_MODES[mode], eigenpairs=eigenpairs)

    # --- meshes -----------------------------------------------------------------------------

    def health(self, timeout=5.0):
        """True when the server reports SERVING (grpc.health.v1, without generated stubs)."""
        check = self._channel.unary_unary("/grpc.health.v1.Health/Check", request_serializer=lambda _: b"",
                                          response_deserializer=lambda b: b)
        reply = self._retrying(lambda t: check(None, metadata=self._auth, timeout=t), timeout)
        return reply == b"\x08\x01"  # HealthCheckResponse{status: SERVING}

    def upload(self, mesh, faces=None, name=None, weld=False, weld_tolerance=0.0, format=None, keep_skin=False,
               timeout=None):
        """Uploads a file (a path), (vertices, faces) arrays, or an object with .vertices and .faces.

        Returns a Mesh. Arrays travel as RAW float64 / int32; a file goes as it is, its format
        from `format` ("obj", "glb", ...) or its extension. `keep_skin` (glTF / GLB) keeps the
        skins' joints and weights with the upload (Mesh.skin).
        """
        if isinstance(mesh, (str, os.PathLike)) and faces is None:
            path = os.fspath(mesh)
            ext = "." + format.lower().lstrip(".") if format else os.path.splitext(path)[1].lower()
            if ext not in _FORMATS:
                raise ValueError("cannot tell the format of %r (obj, ply, off, stl, gltf, glb)" % path)
            size = os.path.getsize(path)
            meta = pb.UploadMetadata(format=_FORMATS[ext], name=name if name is not None else os.path.basename(path),
                                     weld=weld, weld_tolerance=weld_tolerance, total_bytes=size, keep_skin=keep_skin)

            def messages():
                yield pb.UploadMeshRequest(metadata=meta)
                with open(path, "rb") as f:
                    while True:
                        block = f.read(_CHUNK)
                        if not block:
                            return
                        yield pb.UploadMeshRequest(chunk=block)

            order = "stored"
        else:
            v, f = _mesh_arrays(mesh, faces)
            payload = memoryview(v.tobytes() + f.tobytes())
            meta = pb.UploadMetadata(format=pb.MESH_FORMAT_RAW, name=name or "", weld=weld,
                                     weld_tolerance=weld_tolerance, total_bytes=len(payload),
                                     raw_vertex_count=len(v), raw_face_count=len(f))

            def messages():
                yield pb.UploadMeshRequest(metadata=meta)
                for off in range(0, len(payload), _CHUNK):
                    yield pb.UploadMeshRequest(chunk=bytes(payload[off:off + _CHUNK]))

            order = "upload"
        response = self._retrying(lambda t: self._stub.UploadMesh(messages(), metadata=self._auth, timeout=t), timeout)
        return Mesh(response, order)

    def get_mesh(self, mesh, timeout=None):
        """The stored record (a meshattn.v1.MeshInfo)."""
        mesh_id = self._id(mesh)
        return self._unary(self._stub.GetMesh, pb.GetMeshRequest(mesh_id=mesh_id), mesh_id, timeout)

    def stored_arrays(self, mesh, timeout=None):
        """The stored (cleaned) mesh: vertices (V, 3) float64 and faces (F, 3) int32."""
        mesh_id = self._id(mesh)
        info = self._unary(self._stub.GetMesh, pb.GetMeshRequest(mesh_id=mesh_id, include_arrays=True), mesh_id,
                           timeout)
        return (np.asarray(info.positions, dtype=np.float64).reshape(-1, 3),
                np.asarray(info.triangles, dtype=np.int32).reshape(-1, 3))

    def list_meshes(self, timeout=None):
        """Every stored mesh (MeshInfo), newest first, across pages."""
        out, token = [], ""
        while True:
            page = self._unary(self._stub.ListMeshes, pb.ListMeshesRequest(page_token=token), None, timeout)
            out.extend(page.meshes)
            token = page.next_page_token
            if not token:
                return out

    def delete_mesh(self, mesh, timeout=None):
        """Deletes a stored mesh; False if it was not stored."""
        mesh_id = self._id(mesh)
        return self._unary(self._stub.DeleteMesh, pb.DeleteMeshRequest(mesh_id=mesh_id), mesh_id, timeout).deleted

    # --- models -----------------------------------------------------------------------------

    def models(self, timeout=None):
        return list(self._unary(self._stub.ListModels, pb.ListModelsRequest(), None, timeout).models)

    def model(self, name, timeout=None):
        return self._unary(self._stub.GetModel, pb.GetModelRequest(name=name), None, timeout)

    # --- tasks ------------------------------------------------------------------------------

    def _requests(self, task, mesh, order=None, target=None, **kw):
        """The request message of a task (shared by the streaming calls and submit)."""
        encoding = pb.ARRAY_ENCODING_PACKED
        ops = self._operators(kw.pop("eigenpairs", 0), kw.pop("mode", "strict"))
        if task == "operators":
            mesh_id = self._id(mesh)
            return mesh_id, pb.ComputeOperatorsRequest(mesh_id=mesh_id, operators=ops, return_eigenvalues=True,
                                                       array_encoding=encoding)
        if task == "describe":
            mesh_id = self._id(mesh)
            kind = kw.pop("kind", "exact_hks")
            if kind not in _DESCRIPTORS:
                raise ValueError("kind must be one of %s, not %r" % (sorted(_DESCRIPTORS), kind))
            return mesh_id, pb.DescribeRequest(mesh_id=mesh_id, kind=_DESCRIPTORS[kind], model=kw.pop("model", ""),
                                               hks_times=kw.pop("hks_times", 16), hks_scaled=kw.pop("hks_scaled", False),
                                               operators=ops, array_encoding=encoding,
                                               upload_id=self._upload_id(mesh, order))
        if task == "deform":
            mesh_id = self._id(mesh)
            pose = np.asarray(kw.pop("pose"), dtype=np.float32).reshape(-1)
            return mesh_id, pb.DeformRequest(mesh_id=mesh_id, pose=pose.tolist(), model=kw.pop("model", ""),
                                             operators=ops, array_encoding=encoding,
                                             upload_id=self._upload_id(mesh, order))
        if task == "correspond":
            source_id = self._id(mesh)
            target_id = self._id(target)
            return target_id, pb.CorrespondRequest(
                source_mesh_id=source_id, target_mesh_id=target_id, model=kw.pop("model", ""),
                use_hks=kw.pop("use_hks", False), operators=ops, array_encoding=encoding,
                source_upload_id=self._upload_id(mesh, order), target_upload_id=self._upload_id(target, order))
        raise ValueError("unknown task %r" % (task,))

    def operators(self, mesh, eigenpairs=0, mode="strict", progress=None, timeout=None):
        """Computes (or fetches) the operators; the Result's `eigenvalues` holds the spectrum."""
        mesh_id, request = self._requests("operators", mesh, eigenpairs=eigenpairs, mode=mode)
        return self._task(self._stub.ComputeOperators, request, mesh_id, progress, timeout)

    def describe(self, mesh, kind="exact_hks", model="", hks_times=16, hks_scaled=False, eigenpairs=0, mode="strict",
                 order=None, progress=None, timeout=None):
        """Per-vertex descriptors: "exact_hks" (array "hks"), "predicted_hks", "signals", "features"."""
        mesh_id, request = self._requests("describe", mesh, order, kind=kind, model=model, hks_times=hks_times,
                                          hks_scaled=hks_scaled, eigenpairs=eigenpairs, mode=mode)
        return self._task(self._stub.Describe, request, mesh_id, progress, timeout)

    def deform(self, mesh, pose, model="", eigenpairs=0, mode="strict", order=None, progress=None, timeout=None):
        """New vertex positions for a pose (joints x 3 axis-angle values): array "positions"."""
        mesh_id, request = self._requests("deform", mesh, order, pose=pose, model=model, eigenpairs=eigenpairs,
                                          mode=mode)
        return self._task(self._stub.Deform, request, mesh_id, progress, timeout)

    def correspond(self, source, target, model="", use_hks=False, eigenpairs=0, mode="strict", order=None,
                   progress=None, timeout=None):
        """For each target vertex its source match: arrays "source_vertex" and "distance"."""
        mesh_id, request = self._requests("correspond", source, order, target=target, model=model, use_hks=use_hks,
                                          eigenpairs=eigenpairs, mode=mode)
        return self._task(self._stub.Correspond, request, mesh_id, progress, timeout)

    # --- jobs -------------------------------------------------------------------------------

    def submit(self, task, mesh, *, priority=0, job_timeout=0.0, target=None, order=None, timeout=None, **kw):
        """Queues a task ("operators", "describe", "deform", "correspond"; the keywords of its
        method) and returns the job id at once; watch() streams its result."""
        mesh_id, request = self._requests(task, mesh, order, target=target, **kw)
        field = {"operators": "compute_operators"}.get(task, task)
        sub = pb.SubmitJobRequest(priority=priority, timeout_seconds=job_timeout, **{field: request})
        return self._unary(self._stub.SubmitJob, sub, mesh_id, timeout).job_id

    def watch(self, job_id, progress=None, timeout=None):
        """The job's Result once it succeeds (its error, typed, otherwise)."""
        request = pb.WatchJobRequest(job_id=job_id, array_encoding=pb.ARRAY_ENCODING_PACKED)
        return self._task(self._stub.WatchJob, request, None, progress, timeout)

    def get_job(self, job_id, timeout=None):
        return self._unary(self._stub.GetJob, pb.GetJobRequest(job_id=job_id), None, timeout)

    def cancel(self, job_id, timeout=None):
        return self._unary(self._stub.CancelJob, pb.CancelJobRequest(job_id=job_id), None, timeout)

    def jobs(self, limit=100, timeout=None):
        return list(self._unary(self._stub.ListJobs, pb.ListJobsRequest(limit=limit), None, timeout).jobs)
