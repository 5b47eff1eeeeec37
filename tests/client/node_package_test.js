#!/usr/bin/env node
// The meshattn Node package against a real server (tests/client/run_client_test node-package):
//   node node_package_test.js --server HOST:PORT --package DIR --work DIR
// Results in the caller's vertex order, GLB uploads against RAW arrays, typed errors with their
// details, progress as an async iterator, jobs.
'use strict';
const assert = require('assert');
const fs = require('fs');
const path = require('path');

const args = {};
for (let i = 2; i < process.argv.length; i += 2) args[process.argv[i].replace(/^--/, '')] = process.argv[i + 1];
const { Client, MeshAttnError } = require(args.package);

// A closed torus grid: positions as a flat Float64Array, faces as a flat Int32Array.
function torus(nu, nv) {
  const v = [], f = [];
  for (let i = 0; i < nu; ++i) {
    for (let j = 0; j < nv; ++j) {
      const u = (2 * Math.PI * i) / nu, w = (2 * Math.PI * j) / nv;
      v.push((1 + 0.35 * Math.cos(w)) * Math.cos(u), (1 + 0.35 * Math.cos(w)) * Math.sin(u), 0.35 * Math.sin(w));
      const a = i * nv + j, b = ((i + 1) % nu) * nv + j, c = ((i + 1) % nu) * nv + ((j + 1) % nv), d = i * nv + ((j + 1) % nv);
      f.push(a, b, c, a, c, d);
    }
  }
  return { vertices: Float64Array.from(v), faces: Int32Array.from(f) };
}

// A one-node GLB of float32 positions and uint32 indices.
function glb(positions32, faces) {
  const pos = Buffer.from(positions32.buffer), idx = Buffer.from(Uint32Array.from(faces).buffer);
  const doc = {
    asset: { version: '2.0' }, scene: 0, scenes: [{ nodes: [0] }], nodes: [{ mesh: 0 }],
    meshes: [{ primitives: [{ attributes: { POSITION: 0 }, indices: 1 }] }],
    accessors: [{ bufferView: 0, componentType: 5126, count: positions32.length / 3, type: 'VEC3' },
                { bufferView: 1, componentType: 5125, count: faces.length, type: 'SCALAR' }],
    bufferViews: [{ buffer: 0, byteOffset: 0, byteLength: pos.length }, { buffer: 0, byteOffset: pos.length, byteLength: idx.length }],
    buffers: [{ byteLength: pos.length + idx.length }],
  };
  let json = Buffer.from(JSON.stringify(doc));
  json = Buffer.concat([json, Buffer.alloc((4 - (json.length % 4)) % 4, 0x20)]);
  const bin = Buffer.concat([pos, idx]);
  const header = (n, type) => { const b = Buffer.alloc(8); b.writeUInt32LE(n, 0); b.write(type, 4, 'latin1'); return b; };
  const body = Buffer.concat([header(json.length, 'JSON'), json, header(bin.length, 'BIN\0'), bin]);
  const h = Buffer.alloc(12);
  h.write('glTF', 0, 'latin1'); h.writeUInt32LE(2, 4); h.writeUInt32LE(12 + body.length, 8);
  return Buffer.concat([h, body]);
}

async function main() {
  const c = new Client(args.server, { timeout: 120 });
  assert.strictEqual(await c.health(), true);

  // Caller order: an unused vertex first (dropped), the rest shifted by one.
  const t = torus(16, 8);
  const nv = t.vertices.length / 3;
  const vertices = Float64Array.from([9, 9, 9, ...t.vertices]);
  const faces = t.faces.map((i) => i + 1);
  const mesh = await c.upload({ vertices, faces });
  assert.strictEqual(mesh.numVertices, nv);
  assert.strictEqual(mesh.vertexMap[0], -1);
  const stages = [];
  let result = null;
  for await (const e of c.stream('describe', mesh, { hksTimes: 4 })) {
    if (e.progress) stages.push(e.progress.stage);
    if (e.result) result = e.result;
  }
  assert.ok(stages.length > 0, 'progress events');
  const hks = result.arrays.hks;
  assert.strictEqual(hks.rows, nv + 1);
  assert.ok(hks.data instanceof Float32Array);
  assert.ok(Number.isNaN(hks.data[0]));
  const stored = (await c.describe(mesh, { hksTimes: 4, order: 'stored' })).arrays.hks;
  assert.strictEqual(stored.rows, nv);
  for (let v = 1; v <= nv; ++v)
    for (let k = 0; k < 4; ++k) assert.strictEqual(hks.data[4 * v + k], stored.data[4 * mesh.vertexMap[v] + k]);

  // Correspond: int64 arrays as BigInt64Array, in the caller's order on both sides.
  const match = (await c.correspond(mesh, mesh, { useHks: true })).arrays.source_vertex;
  const inStored = (await c.correspond(mesh, mesh, { useHks: true, order: 'stored' })).arrays.source_vertex;
  assert.ok(match.data instanceof BigInt64Array);
  assert.strictEqual(match.data[0], -1n);
  for (let v = 1; v <= nv; ++v) {
    assert.strictEqual(mesh.vertexMap[Number(match.data[v])], Number(inStored.data[mesh.vertexMap[v]]));
  }

  // GLB of float32 positions = RAW of the same values.
  const v32 = Float32Array.from(t.vertices);
  const raw = await c.upload({ vertices: Float64Array.from(v32), faces: t.faces });
  const file = path.join(args.work, 'torus.glb');
  fs.writeFileSync(file, glb(v32, t.faces));
  assert.strictEqual((await c.upload(file)).id, raw.id);

  // Typed errors with the standard details.
  await assert.rejects(c.getMesh('0'.repeat(64)), (e) => e instanceof MeshAttnError && e.codeName === 'NOT_FOUND' && e.field === 'mesh_id');
  const deformer = (await c.models()).find((m) => m.task === 'deform');
  await assert.rejects(c.deform(mesh, [1, 2], { model: deformer.name }), (e) => e.codeName === 'INVALID_ARGUMENT' && e.field === 'pose');
  const pos = (await c.deform(mesh, new Array(deformer.pose_length).fill(0), { model: deformer.name })).arrays.positions;
  assert.strictEqual(pos.rows, nv + 1);

  // Jobs keep the order.
  const job = await c.submit('describe', mesh, { hksTimes: 4 });
  const watched = await c.watch(job);
  assert.strictEqual(watched.arrays.hks.rows, nv + 1);
  assert.strictEqual((await c.getJob(job)).state, 'JOB_STATE_SUCCEEDED');
  c.close();
  console.log('node package: all checks passed');
}

main().catch((e) => {
  console.error('node package test:', e);
  process.exit(1);
});
