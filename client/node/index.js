// meshattn: a Node client of meshattn-server. Meshes in as typed arrays (or files), results out
// as typed arrays, by default in the caller's vertex order; promises for every call and async
// iterators for progress.
//
//   const { Client } = require('meshattn');
//   const c = new Client('localhost:50051');
//   const mesh = await c.upload({ vertices: Float64Array, faces: Int32Array });  // or c.upload('bunny.glb')
//   const { arrays } = await c.describe(mesh, { hksTimes: 16 });                  // arrays.hks: { rows, columns, data: Float32Array }
//   for await (const e of c.stream('deform', mesh, { pose })) { ... }              // progress events, then { result }
//
// Calls refused with RESOURCE_EXHAUSTED or UNAVAILABLE are retried after the delay the server
// asks for (google.rpc.RetryInfo) or a short backoff, within the call's deadline; other failures
// reject with a MeshAttnError carrying the code and the standard details (field, retryDelay,
// reason).
'use strict';
const fs = require('fs');
const path = require('path');
const grpc = require('@grpc/grpc-js');
const protoLoader = require('@grpc/proto-loader');
const protobuf = require('protobufjs');

// The .proto files: bundled into the package by `npm pack` (scripts.prepack), or the repository's.
const PROTO = [path.join(__dirname, 'proto'), path.resolve(__dirname, '../../proto')].find((d) =>
  fs.existsSync(path.join(d, 'meshattn/v1/meshattn.proto')));
if (!PROTO) throw new Error('meshattn: cannot find meshattn/v1/meshattn.proto');
const api = grpc.loadPackageDefinition(protoLoader.loadSync('meshattn/v1/meshattn.proto', {
  keepCase: true, longs: Number, enums: String, defaults: true, oneofs: true, includeDirs: [PROTO],
})).meshattn.v1;
const details = new protobuf.Root();
details.resolvePath = (origin, target) => {
  const local = path.join(PROTO, target);
  return fs.existsSync(local) ? local : protobuf.util.path.resolve(origin, target);
};
details.loadSync('google/rpc/status.proto', { keepCase: true });
details.resolveAll();
const Status = details.lookupType('google.rpc.Status');
const BadRequest = details.lookupType('google.rpc.BadRequest');
const RetryInfo = details.lookupType('google.rpc.RetryInfo');
const ErrorInfo = details.lookupType('google.rpc.ErrorInfo');

const MESH_ID_HEADER = 'x-mesh-id';
const CHUNK = 1 << 20;
const FORMATS = {
  '.obj': 'MESH_FORMAT_OBJ', '.ply': 'MESH_FORMAT_PLY', '.off': 'MESH_FORMAT_OFF', '.stl': 'MESH_FORMAT_STL',
  '.gltf': 'MESH_FORMAT_GLTF', '.glb': 'MESH_FORMAT_GLB',
};
const KINDS = {
  exact_hks: 'DESCRIPTOR_KIND_EXACT_HKS', predicted_hks: 'DESCRIPTOR_KIND_PREDICTED_HKS',
  signals: 'DESCRIPTOR_KIND_CANONICAL_SIGNALS', features: 'DESCRIPTOR_KIND_FEATURES',
};
const RETRIED = new Set([grpc.status.RESOURCE_EXHAUSTED, grpc.status.UNAVAILABLE]);

// A failed call: `code` (grpc.status), `codeName`, `details` (the message), and the standard
// details the server attached: `field`, `description`, `retryDelay` (seconds), `reason`.
class MeshAttnError extends Error {
  constructor(code, message, extra = {}) {
    super(`${grpc.status[code] || code}: ${message}`);
    this.name = 'MeshAttnError';
    this.code = code;
    this.codeName = grpc.status[code];
    this.details = message;
    Object.assign(this, { field: null, description: null, retryDelay: null, reason: null, metadata: {} }, extra);
  }
}

function toError(e) {
  if (e instanceof MeshAttnError) return e;
  if (e.code === undefined) return e;
  const extra = {};
  const raw = e.metadata && e.metadata.get('grpc-status-details-bin')[0];
  if (raw) {
    for (const any of Status.decode(raw).details) {
      const kind = any.type_url.replace('type.googleapis.com/google.rpc.', '');
      if (kind === 'BadRequest') {
        const v = BadRequest.decode(any.value).field_violations[0];
        if (v) Object.assign(extra, { field: v.field, description: v.description });
      } else if (kind === 'RetryInfo') {
        const d = RetryInfo.decode(any.value).retry_delay || {};
        extra.retryDelay = Number(d.seconds || 0) + (d.nanos || 0) * 1e-9;
      } else if (kind === 'ErrorInfo') {
        const info = ErrorInfo.decode(any.value);
        Object.assign(extra, { reason: info.reason, metadata: info.metadata || {} });
      }
    }
  }
  return new MeshAttnError(e.code, e.details, extra);
}

// One array from its chunks: { rows, columns, data } with data a Float32Array or a BigInt64Array.
function assemble(arrays, c) {
  const integer = c.element === 'ARRAY_ELEMENT_INT64' || c.indices.length > 0;
  let a = arrays[c.name];
  if (!a) {
    const n = c.rows * c.columns;
    a = arrays[c.name] = { rows: c.rows, columns: c.columns, data: integer ? new BigInt64Array(n) : new Float32Array(n) };
  }
  const start = c.row_offset * c.columns;
  if (c.packed && c.packed.length) {
    // The bytes may sit at an unaligned offset of their buffer: a typed view needs alignment, so
    // copy the bytes into the array's own buffer.
    new Uint8Array(a.data.buffer, a.data.byteOffset + start * a.data.BYTES_PER_ELEMENT, c.packed.length).set(c.packed);
  } else if (integer) {
    for (let k = 0; k < c.indices.length; ++k) a.data[start + k] = BigInt(c.indices[k]);
  } else {
    a.data.set(c.values, start);
  }
}

// A stored mesh as one upload made it: `id` (content id), `uploadId` and the maps of this upload
// (vertexMap[v]: stored row of the caller's vertex v, -1 dropped; faceMap; triangleFaces), and
// `order`: where results go by default ('upload' for arrays, 'stored' for files).
class Mesh {
  constructor(response, order) {
    this.info = response.mesh;
    this.id = response.mesh.mesh_id;
    this.uploadId = response.upload_id;
    this.created = response.created;
    this.vertexMap = Float64Array.from(response.vertex_map);
    this.faceMap = Float64Array.from(response.face_map);
    this.triangleFaces = Float64Array.from(response.triangle_faces);
    this.order = order;
    // glTF uploads with keepSkin: { jointNames, joints: Int32Array (V x 4), weights: Float32Array (V x 4) }.
    this.skin = response.skin && response.skin.joint_names.length
      ? { jointNames: response.skin.joint_names, joints: Int32Array.from(response.skin.joints), weights: Float32Array.from(response.skin.weights) }
      : null;
  }
  get numVertices() { return this.info.num_vertices; }
  get numFaces() { return this.info.num_faces; }
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

class Client {
  // address "host:port"; options: token (bearer), tls (true, or PEM root certificates as a
  // Buffer), timeout (default deadline in seconds), retries (after the first attempt).
  constructor(address = 'localhost:50051', { token = '', tls = false, timeout = null, retries = 4, maxRetryDelay = 30 } = {}) {
    const creds = tls ? grpc.credentials.createSsl(Buffer.isBuffer(tls) ? tls : null) : grpc.credentials.createInsecure();
    this._stub = new api.MeshAttn(address, creds, { 'grpc.max_receive_message_length': -1 });
    this._token = token;
    this.timeout = timeout;
    this.retries = retries;
    this.maxRetryDelay = maxRetryDelay;
  }

  close() { this._stub.close(); }

  _metadata(meshId) {
    const m = new grpc.Metadata();
    if (this._token) m.set('authorization', 'Bearer ' + this._token);
    if (meshId) m.set(MESH_ID_HEADER, meshId);
    return m;
  }

  _deadline(timeout) {
    const t = timeout === undefined || timeout === null ? this.timeout : timeout;
    return t === null || t === undefined ? null : Date.now() + t * 1000;
  }

  // attempt(options) -> Promise, retried on refusals while retryAllowed() and time remains.
  async _retrying(attempt, timeout, retryAllowed = () => true) {
    const deadline = this._deadline(timeout);
    for (let n = 0; ; ++n) {
      try {
        return await attempt(deadline === null ? {} : { deadline: new Date(deadline) });
      } catch (raw) {
        const e = toError(raw);
        if (!(e instanceof MeshAttnError) || !RETRIED.has(e.code) || n >= this.retries || !retryAllowed()) throw e;
        let delay = e.retryDelay !== null ? e.retryDelay : Math.min(2, 0.1 * 2 ** n);
        delay = Math.min(delay, this.maxRetryDelay) * (1 + 0.1 * Math.random());
        if (deadline !== null && Date.now() + delay * 1000 >= deadline) throw e;
        await sleep(delay * 1000);
      }
    }
  }

  _unary(method, request, meshId, timeout) {
    return this._retrying((opts) => new Promise((resolve, reject) =>
      this._stub[method](request, this._metadata(meshId), opts, (err, res) => (err ? reject(err) : resolve(res)))), timeout);
  }

  // Events of one task stream as an async iterator: { progress: {stage, fraction, queue_position} }
  // while it runs, then one { result: { arrays, summary, jobId } }. Retried only until its first
  // array chunk.
  async *_events(method, request, meshId, timeout) {
    const deadline = this._deadline(timeout);
    for (let n = 0; ; ++n) {
      const arrays = {};
      let summary = null, jobId = '', chunks = false;
      const call = this._stub[method](request, this._metadata(meshId), deadline === null ? {} : { deadline: new Date(deadline) });
      try {
        for await (const e of call) {
          jobId = e.job_id || jobId;
          if (e.event === 'progress') yield { progress: e.progress };
          else if (e.event === 'chunk') { chunks = true; assemble(arrays, e.chunk); }
          else if (e.event === 'summary') summary = e.summary;
        }
        if (!summary) throw new MeshAttnError(grpc.status.INTERNAL, 'the task stream ended without a summary');
        yield { result: { arrays, summary, jobId } };
        return;
      } catch (raw) {
        const e = toError(raw);
        if (!(e instanceof MeshAttnError) || !RETRIED.has(e.code) || n >= this.retries || chunks) throw e;
        const delay = Math.min(e.retryDelay !== null ? e.retryDelay : Math.min(2, 0.1 * 2 ** n), this.maxRetryDelay);
        if (deadline !== null && Date.now() + delay * 1000 >= deadline) throw e;
        await sleep(delay * 1000);
      }
    }
  }

  // The result of an event stream, progress events passed to the callback.
  static async _consume(events, progress) {
    for await (const e of events) {
      if (e.progress && progress) progress(e.progress);
      if (e.result) return e.result;
    }
    throw new MeshAttnError(grpc.status.INTERNAL, 'the task stream ended without a result');
  }

  health(timeout = 5) {
    // grpc.health.v1 by hand: an empty request; SERVING is the bytes 08 01.
    return this._retrying((opts) => new Promise((resolve, reject) =>
      this._stub.makeUnaryRequest('/grpc.health.v1.Health/Check', () => Buffer.alloc(0), (b) => b, null,
        this._metadata(), opts, (err, res) => (err ? reject(err) : resolve(res.equals(Buffer.from([8, 1])))))), timeout);
  }

  // A path, or { vertices, faces } (flat or nested arrays, typed arrays; anything with .vertices
  // and .faces). Options: name, weld, weldTolerance, format ('obj', 'glb', ...), keepSkin (glTF:
  // keep the skins' joints and weights, Mesh.skin), timeout.
  async upload(mesh, { name, weld = false, weldTolerance = 0, format, keepSkin = false, timeout } = {}) {
    let meta, bytes, order;
    if (typeof mesh === 'string') {
      const ext = format ? '.' + format.toLowerCase().replace(/^\./, '') : path.extname(mesh).toLowerCase();
      if (!FORMATS[ext]) throw new TypeError(`cannot tell the format of ${mesh} (obj, ply, off, stl, gltf, glb)`);
      bytes = fs.readFileSync(mesh);
      meta = { format: FORMATS[ext], name: name === undefined ? path.basename(mesh) : name, weld, weld_tolerance: weldTolerance,
               total_bytes: bytes.length, keep_skin: keepSkin };
      order = 'stored';
    } else {
      const v = Float64Array.from(mesh.vertices.flat ? mesh.vertices.flat(2) : mesh.vertices);
      const f = Int32Array.from(mesh.faces.flat ? mesh.faces.flat(2) : mesh.faces);
      if (v.length % 3 || f.length % 3) throw new TypeError('vertices and faces must hold 3 values per row');
      for (const i of f) if (i < 0 || i >= v.length / 3) throw new RangeError(`a face references vertex ${i} of ${v.length / 3}`);
      bytes = Buffer.concat([Buffer.from(v.buffer, v.byteOffset, v.byteLength), Buffer.from(f.buffer, f.byteOffset, f.byteLength)]);
      meta = { format: 'MESH_FORMAT_RAW', name: name || '', weld, weld_tolerance: weldTolerance, total_bytes: bytes.length,
               raw_vertex_count: v.length / 3, raw_face_count: f.length / 3 };
      order = 'upload';
    }
    const response = await this._retrying((opts) => new Promise((resolve, reject) => {
      const call = this._stub.UploadMesh(this._metadata(), opts, (err, res) => (err ? reject(err) : resolve(res)));
      call.write({ metadata: meta });
      for (let off = 0; off < bytes.length; off += CHUNK) call.write({ chunk: bytes.subarray(off, off + CHUNK) });
      call.end();
    }), timeout);
    return new Mesh(response, order);
  }

  getMesh(mesh, { timeout } = {}) {
    const id = mesh instanceof Mesh ? mesh.id : mesh;
    return this._unary('GetMesh', { mesh_id: id }, id, timeout);
  }

  deleteMesh(mesh, { timeout } = {}) {
    const id = mesh instanceof Mesh ? mesh.id : mesh;
    return this._unary('DeleteMesh', { mesh_id: id }, id, timeout).then((r) => r.deleted);
  }

  async models({ timeout } = {}) { return (await this._unary('ListModels', {}, null, timeout)).models; }

  static _uploadId(mesh, order) {
    if (!(mesh instanceof Mesh)) {
      if (order === 'upload') throw new TypeError("order 'upload' needs the Mesh an upload returned, not a bare id");
      return '';
    }
    const o = order || mesh.order;
    if (o !== 'upload' && o !== 'stored') throw new TypeError(`order must be 'upload' or 'stored', not ${o}`);
    return o === 'upload' ? mesh.uploadId : '';
  }

  // The request of a task ('operators', 'describe', 'deform', 'correspond') and the mesh it routes by.
  _request(task, mesh, o = {}) {
    const id = (m) => (m instanceof Mesh ? m.id : m);
    const operators = { mode: o.mode === 'robust' ? 'OPERATOR_MODE_ROBUST' : 'OPERATOR_MODE_STRICT', eigenpairs: o.eigenpairs || 0 };
    const encoding = 'ARRAY_ENCODING_PACKED';
    switch (task) {
      case 'operators':
        return [id(mesh), { mesh_id: id(mesh), operators, return_eigenvalues: true, array_encoding: encoding }];
      case 'describe': {
        const kind = KINDS[o.kind || 'exact_hks'];
        if (!kind) throw new TypeError(`kind must be one of ${Object.keys(KINDS)}`);
        return [id(mesh), { mesh_id: id(mesh), kind, model: o.model || '', hks_times: o.hksTimes || 16, hks_scaled: !!o.hksScaled,
                            operators, array_encoding: encoding, upload_id: Client._uploadId(mesh, o.order) }];
      }
      case 'deform':
        return [id(mesh), { mesh_id: id(mesh), pose: Array.from(o.pose || []), model: o.model || '', operators, array_encoding: encoding,
                            upload_id: Client._uploadId(mesh, o.order) }];
      case 'correspond':
        return [id(o.target), { source_mesh_id: id(mesh), target_mesh_id: id(o.target), model: o.model || '', use_hks: !!o.useHks,
                                operators, array_encoding: encoding, source_upload_id: Client._uploadId(mesh, o.order),
                                target_upload_id: Client._uploadId(o.target, o.order) }];
      default:
        throw new TypeError(`unknown task ${task}`);
    }
  }

  // Progress and the result of a task as an async iterator (see _events).
  stream(task, mesh, options = {}) {
    const [meshId, request] = this._request(task, mesh, options);
    const method = { operators: 'ComputeOperators', describe: 'Describe', deform: 'Deform', correspond: 'Correspond' }[task];
    return this._events(method, request, meshId, options.timeout);
  }

  operators(mesh, options = {}) { return this._run('operators', mesh, options); }
  describe(mesh, options = {}) { return this._run('describe', mesh, options); }
  deform(mesh, pose, options = {}) { return this._run('deform', mesh, { ...options, pose }); }
  correspond(source, target, options = {}) { return this._run('correspond', source, { ...options, target }); }

  _run(task, mesh, options) { return Client._consume(this.stream(task, mesh, options), options.progress); }

  // Queues a task; resolves to the job id. watch() streams its result.
  async submit(task, mesh, options = {}) {
    const [meshId, request] = this._request(task, mesh, options);
    const field = task === 'operators' ? 'compute_operators' : task;
    const job = await this._unary('SubmitJob', { [field]: request, priority: options.priority || 0, timeout_seconds: options.jobTimeout || 0 },
                                  meshId, options.timeout);
    return job.job_id;
  }

  watch(jobId, options = {}) {
    const events = this._events('WatchJob', { job_id: jobId, array_encoding: 'ARRAY_ENCODING_PACKED' }, null, options.timeout);
    return Client._consume(events, options.progress);
  }

  getJob(jobId, { timeout } = {}) { return this._unary('GetJob', { job_id: jobId }, null, timeout); }
  cancel(jobId, { timeout } = {}) { return this._unary('CancelJob', { job_id: jobId }, null, timeout); }
}

module.exports = { Client, Mesh, MeshAttnError, MESH_ID_HEADER, toError };
