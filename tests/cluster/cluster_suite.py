#!/usr/bin/python3
"""The cluster integration and fault suite (ctest label "cluster"; tests/cluster/run_cluster_suite).

Starts a real deployment on loopback (tests/cluster/local_cluster.py: PostgreSQL, front ends,
worker processes, HAProxy) and checks, phase by phase:
  cross    every RPC answered by a front end other than the one that took the upload or the job
  order    priority order and deadlines across machines; cancellation from another front end
  kills    SIGKILL of workers at random points of held jobs: each job re-runs and its result is
           identical to an undisturbed run
  poison   a job that kills every worker that takes it ends FAILED after the attempt cap; the
           others succeed
  frontend SIGKILL of the front end a client watches: the client reconnects through HAProxy and
           the watch ends with the result
  database PostgreSQL restarted mid-run: processes reconnect; no acknowledged job or upload lost
  corrupt  a damaged mesh blob is DATA_LOSS; damaged operators are recomputed
  once     the same operators requested on three front ends at once are computed once
Jobs are exact-HKS descriptions (deterministic, no model); held jobs wait at check points asleep
(--test_hold_seconds), so faults cost no CPU. Every loop is bounded in count and time. The last
line is one JSON object; exits 1 on any failed check.

    cluster_suite.py --bin BUILD/bin --models DIR --stubs DIR --data tests/data --repo ROOT [--kills 50]
"""
import argparse
import json
import os
import random
import re
import signal
import struct
import subprocess
import sys
import threading
import time
import urllib.request

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from local_cluster import LocalCluster  # noqa: E402

FAILURES = []
COUNTS = {"jobs_submitted": 0, "jobs_succeeded": 0, "jobs_lost": 0, "wrong_results": 0, "workers_killed": 0,
          "front_ends_killed": 0, "uploads_acknowledged": 0, "uploads_lost": 0}


def check(condition, what):
    print(("ok   " if condition else "FAIL ") + what, flush=True)
    if not condition:
        FAILURES.append(what)
    return condition


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--models", required=True)
    ap.add_argument("--stubs", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--repo", required=True)
    ap.add_argument("--kills", type=int, default=50)
    ap.add_argument("--work")
    args = ap.parse_args()
    sys.path.insert(0, args.stubs)
    global grpc, pb, rpc
    import grpc
    from meshattn.v1 import meshattn_pb2 as pb
    from meshattn.v1 import meshattn_pb2_grpc as rpc

    started = time.monotonic()
    with LocalCluster(args.bin, args.models, work=args.work, lease_seconds=1.0, max_attempts=8,
                      repo=args.repo) as cluster:
        cluster.start_postgres()
        suite = Suite(cluster, args)
        for phase in (suite.cross, suite.order, suite.kills, suite.poison, suite.frontend, suite.database,
                      suite.corrupt, suite.once):
            t = time.monotonic()
            try:
                phase()
            except Exception as e:  # a phase that breaks is a failure, and the others still run
                check(False, f"{phase.__name__}: {type(e).__name__}: {e}")
            print(f"--   {phase.__name__}: {time.monotonic() - t:.1f} s", flush=True)
        suite.final_checks()
    COUNTS["seconds"] = round(time.monotonic() - started, 1)
    COUNTS["failures"] = len(FAILURES)
    print(json.dumps(COUNTS))
    return 1 if FAILURES else 0


class Suite:
    def __init__(self, cluster, args):
        self.c, self.args = cluster, args
        self.meshes = {}  # name -> mesh id, every acknowledged upload
        self.reference = {}  # mesh id -> the undisturbed exact-HKS result bytes

    # --- clients ------------------------------------------------------------------------------
    def stub(self, address):
        channel = grpc.insecure_channel(address, options=[("grpc.max_receive_message_length", -1)])
        return rpc.MeshAttnStub(channel)

    def fe(self, name):
        return self.stub(self.c.front_ends[name].address)

    def upload(self, stub, name, path=None, data=None):
        data = data if data is not None else open(path, "rb").read()

        def messages():
            yield pb.UploadMeshRequest(metadata=pb.UploadMetadata(format=pb.MESH_FORMAT_OBJ, name=name))
            for off in range(0, len(data), 1 << 20):
                yield pb.UploadMeshRequest(chunk=data[off:off + (1 << 20)])
        mesh_id = stub.UploadMesh(messages(), timeout=30).mesh.mesh_id
        self.meshes[name] = mesh_id
        COUNTS["uploads_acknowledged"] += 1
        return mesh_id

    def describe_request(self, mesh_id, eigenpairs=32):
        return pb.DescribeRequest(mesh_id=mesh_id, kind=pb.DESCRIPTOR_KIND_EXACT_HKS, hks_times=8,
                                  operators=pb.OperatorOptions(eigenpairs=eigenpairs),
                                  array_encoding=pb.ARRAY_ENCODING_PACKED)

    @staticmethod
    def collect(events):
        """Arrays (name -> bytes) and the summary of a task stream."""
        arrays, summary, job_id = {}, None, ""
        for e in events:
            job_id = e.job_id or job_id
            if e.HasField("chunk"):
                arrays[e.chunk.name] = arrays.get(e.chunk.name, b"") + e.chunk.packed
            elif e.HasField("summary"):
                summary = e.summary
        return arrays, summary, job_id

    def describe(self, stub, mesh_id, eigenpairs=32, timeout=60):
        return self.collect(stub.Describe(self.describe_request(mesh_id, eigenpairs), timeout=timeout,
                                          metadata=(("x-mesh-id", mesh_id),)))

    def submit(self, stub, mesh_id, priority=0, timeout_seconds=0.0, eigenpairs=32):
        COUNTS["jobs_submitted"] += 1
        return stub.SubmitJob(pb.SubmitJobRequest(describe=self.describe_request(mesh_id, eigenpairs),
                                                  priority=priority, timeout_seconds=timeout_seconds),
                              timeout=30, metadata=(("x-mesh-id", mesh_id),))

    def wait_job(self, stub, job_id, timeout=90):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            job = stub.GetJob(pb.GetJobRequest(job_id=job_id), timeout=10)
            if job.state not in (pb.JOB_STATE_QUEUED, pb.JOB_STATE_RUNNING):
                return job
            time.sleep(0.05)
        return stub.GetJob(pb.GetJobRequest(job_id=job_id), timeout=10)

    def watch(self, stub, job_id, timeout=90):
        return self.collect(stub.WatchJob(pb.WatchJobRequest(job_id=job_id, array_encoding=pb.ARRAY_ENCODING_PACKED),
                                          timeout=timeout))

    def verify(self, stub, job_id, mesh_id):
        """A finished job: succeeded with the reference arrays (counted)."""
        job = self.wait_job(stub, job_id)
        if job.state != pb.JOB_STATE_SUCCEEDED:
            COUNTS["jobs_lost"] += 1
            return check(False, f"job {job_id} succeeded (state {pb.JobState.Name(job.state)}: {job.error_message})")
        COUNTS["jobs_succeeded"] += 1
        arrays, _, _ = self.watch(stub, job_id)
        if arrays != self.reference[mesh_id]:
            COUNTS["wrong_results"] += 1
            return check(False, f"job {job_id}: result identical to the undisturbed run")
        return True

    def workers(self, count, hold=0.0, extra=()):
        """Exactly `count` workers named w0.. running with these options (others stopped)."""
        for name in list(self.c.workers):
            self.c.kill(name, signal.SIGTERM)
            del self.c.workers[name]
        flags = (["--test_hold_seconds", str(hold)] if hold else []) + list(extra)
        for i in range(count):
            self.c.start_worker(f"w{i}", extra=flags)

    # --- phases --------------------------------------------------------------------------------
    def cross(self):
        c = self.c
        c.start_front_end("fe1")
        c.start_front_end("fe2")
        self.workers(2)
        fe1, fe2 = self.fe("fe1"), self.fe("fe2")
        torus = self.upload(fe1, "torus", os.path.join(self.args.data, "torus.obj"))
        info = fe2.GetMesh(pb.GetMeshRequest(mesh_id=torus), timeout=10, metadata=(("x-mesh-id", torus),))
        check(info.mesh_id == torus and info.num_vertices == 288, "GetMesh on another front end")
        listed = [m.mesh_id for m in fe2.ListMeshes(pb.ListMeshesRequest(), timeout=10).meshes]
        check(torus in listed, "ListMeshes on another front end")
        arrays, summary, _ = self.describe(fe1, torus)
        check("hks" in arrays and summary.num_vertices == 288, "Describe through a worker process")
        self.reference[torus] = arrays
        again, _, _ = self.describe(fe2, torus)
        check(again == arrays, "Describe on the other front end gives the same bytes")
        job = self.submit(fe1, torus)
        watched, _, _ = self.watch(fe2, job.job_id)
        check(watched == arrays, "a job submitted on one front end is watched to its result on another")
        got = fe2.GetJob(pb.GetJobRequest(job_id=job.job_id), timeout=10)
        check(got.state == pb.JOB_STATE_SUCCEEDED and got.kind == "describe", "GetJob on another front end")
        ids = [j.job_id for j in fe2.ListJobs(pb.ListJobsRequest(limit=50), timeout=10).jobs]
        check(job.job_id in ids, "ListJobs on another front end")
        # Page tokens from one front end continue on another.
        first = fe1.ListJobs(pb.ListJobsRequest(limit=1), timeout=10)
        rest = fe2.ListJobs(pb.ListJobsRequest(limit=50, page_token=first.next_page_token), timeout=10)
        check(first.next_page_token and [j.job_id for j in first.jobs] + [j.job_id for j in rest.jobs] == ids,
              "a ListJobs page token from one front end continues on another")
        COUNTS["jobs_succeeded"] += 1
        # The workers' metrics count what they ran; their probes answer.
        ran = 0
        for name, w in c.workers.items():
            base = f"http://127.0.0.1:{w.metrics_port}"
            check(urllib.request.urlopen(base + "/readyz", timeout=5).status == 200, f"worker {name} is ready")
            text = urllib.request.urlopen(base + "/metrics", timeout=5).read().decode()
            for line in text.splitlines():
                if line.startswith('meshattn_jobs_total{') and 'kind="describe"' in line and 'state="succeeded"' in line:
                    ran += int(float(line.split()[-1]))
            check("meshattn_operator_cache_hits_total" in text, f"worker {name} exports its operator cache")
        check(ran >= 3, f"the workers' metrics count the describe jobs they ran ({ran})")
        disk = self.upload(fe2, "disk", data=off_to_obj(open(os.path.join(self.args.data, "disk.off")).read()).encode())
        self.reference[disk] = self.describe(fe2, disk)[0]
        fe2.DeleteMesh(pb.DeleteMeshRequest(mesh_id=disk), timeout=10, metadata=(("x-mesh-id", disk),))
        try:
            fe1.GetMesh(pb.GetMeshRequest(mesh_id=disk), timeout=10)
            check(False, "a mesh deleted on one front end is NOT_FOUND on another")
        except grpc.RpcError as e:
            check(e.code() == grpc.StatusCode.NOT_FOUND, "a mesh deleted on one front end is NOT_FOUND on another")
        del self.meshes["disk"]
        COUNTS["uploads_acknowledged"] -= 1  # deleted on purpose

    def order(self):
        fe1, fe2 = self.fe("fe1"), self.fe("fe2")
        torus = self.meshes["torus"]
        self.workers(0)
        low = self.submit(fe1, torus, priority=1)
        high = self.submit(fe2, torus, priority=8)
        mid = self.submit(fe1, torus, priority=5)
        short = self.submit(fe2, torus, priority=9, timeout_seconds=0.5)
        time.sleep(1.0)  # the short job's deadline passes while no worker runs
        self.workers(1)
        finished = {}
        for j in (low, high, mid):
            self.verify(fe1, j.job_id, torus)
            finished[j.job_id] = fe2.GetJob(pb.GetJobRequest(job_id=j.job_id), timeout=10).started_at.ToNanoseconds()
        check(finished[high.job_id] < finished[mid.job_id] < finished[low.job_id],
              "jobs from two front ends start by priority")
        s = self.wait_job(fe1, short.job_id)
        check(s.state == pb.JOB_STATE_EXPIRED, "a deadline passed while queued: EXPIRED on every front end")
        # Cancellation from another front end, of a running job (held at its check points).
        self.workers(1, hold=30)
        job = self.submit(fe1, torus)
        deadline = time.monotonic() + 20
        while fe2.GetJob(pb.GetJobRequest(job_id=job.job_id), timeout=10).state != pb.JOB_STATE_RUNNING:
            if time.monotonic() > deadline:
                break
            time.sleep(0.05)
        t = time.monotonic()
        fe2.CancelJob(pb.CancelJobRequest(job_id=job.job_id), timeout=10)
        ended = self.wait_job(fe1, job.job_id, timeout=15)
        check(ended.state == pb.JOB_STATE_CANCELLED and time.monotonic() - t < 5,
              f"a running job cancelled from another front end stops ({time.monotonic() - t:.2f} s)")
        # Admission on the deployment's backlog.
        self.workers(0)
        refused, queued = None, []
        for _ in range(self.c.queue_capacity + 1):
            try:
                queued.append(self.submit(fe1 if len(queued) % 2 else fe2, torus).job_id)
            except grpc.RpcError as e:
                refused = e
                COUNTS["jobs_submitted"] -= 1
                break
        check(refused is not None and refused.code() == grpc.StatusCode.RESOURCE_EXHAUSTED and
              len(queued) == self.c.queue_capacity, "the deployment's backlog is bounded (RESOURCE_EXHAUSTED)")
        for j in queued:
            fe1.CancelJob(pb.CancelJobRequest(job_id=j), timeout=10)
        COUNTS["jobs_submitted"] -= len(queued)

    def kills(self):
        fe1 = self.fe("fe1")
        torus = self.meshes["torus"]
        self.workers(2, hold=0.6)
        jobs, kills = [], 0
        deadline = time.monotonic() + max(60, self.args.kills * 3)
        while kills < self.args.kills and time.monotonic() < deadline:
            if len([j for j in jobs if self.wait_job(fe1, j, timeout=0).state in
                    (pb.JOB_STATE_QUEUED, pb.JOB_STATE_RUNNING)]) < 3:
                jobs.append(self.submit(fe1, torus).job_id)
            time.sleep(random.uniform(0.05, 0.7))  # a random point of a held job (or between jobs)
            victim = random.choice(sorted(self.c.workers))
            self.c.kill(victim)
            kills += 1
            COUNTS["workers_killed"] += 1
            self.c.start_worker(victim, extra=["--test_hold_seconds", "0.6"])
        check(kills >= self.args.kills, f"{kills} workers killed at random points of jobs")
        for j in jobs:
            self.verify(fe1, j, torus)

    def poison(self):
        fe1 = self.fe("fe1")
        poison = self.upload(fe1, "poison", data=b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"
                             b"f 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n")
        self.workers(2, extra=["--test_crash_mesh", poison])
        torus = self.meshes["torus"]
        bad = self.submit(fe1, poison)
        good = [self.submit(fe1, torus).job_id for _ in range(4)]
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:  # a supervisor: restart the workers the poison killed
            for name, p in list(self.c.workers.items()):
                if not p.alive():
                    COUNTS["workers_killed"] += 1
                    self.c.start_worker(name, extra=["--test_crash_mesh", poison])
            if self.wait_job(fe1, bad.job_id, timeout=0).state == pb.JOB_STATE_FAILED:
                break
            time.sleep(0.1)
        job = self.wait_job(fe1, bad.job_id, timeout=0)
        check(job.state == pb.JOB_STATE_FAILED and "tried 8 times" in job.error_message,
              f"a job that kills its workers ends FAILED after the cap ({job.error_message[:90]})")
        for j in good:
            self.verify(fe1, j, torus)

    def frontend(self):
        c = self.c
        proxy = c.start_haproxy()
        through = self.stub(proxy.address)
        torus = self.meshes["torus"]
        self.workers(1, hold=3)
        time.sleep(1.0)  # HAProxy's first health checks
        job = self.submit(self.fe("fe1"), torus)
        result = {}

        def watch_with_reconnect():
            for attempt in range(10):  # bounded reconnects through HAProxy
                try:
                    result["arrays"] = self.watch(self.fe("fe1") if attempt == 0 else through, job.job_id)[0]
                    result["attempts"] = attempt + 1
                    return
                except grpc.RpcError as e:
                    if e.code() not in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.CANCELLED,
                                        grpc.StatusCode.INTERNAL, grpc.StatusCode.UNKNOWN):
                        result["error"] = e
                        return
                    time.sleep(0.3)
        t = threading.Thread(target=watch_with_reconnect)
        t.start()
        time.sleep(1.0)
        c.kill("fe1")
        COUNTS["front_ends_killed"] += 1
        t.join(60)
        ok = result.get("arrays") == self.reference[torus] and result.get("attempts", 0) >= 2
        COUNTS["jobs_succeeded" if ok else "jobs_lost"] += 1
        check(ok, f"a watch whose front end was killed reconnects through HAProxy and ends with the result "
                  f"({result.get('attempts')} attempts)")
        c.start_front_end("fe1")
        time.sleep(1.0)  # HAProxy sees fe1 ready again
        # Through HAProxy every RPC reaches some front end; the C++ CLI sends x-mesh-id on mesh-scoped
        # calls, so one mesh's calls all meet one front end, while calls without it are spread.
        arrays, _, _ = self.describe(through, torus)
        check(arrays == self.reference[torus], "Describe through HAProxy")
        before = {n: self.requests(n) for n in ("fe1", "fe2")}
        for _ in range(8):
            subprocess.run([f"{self.c.bin}/meshattn", "--server", proxy.address, "mesh", torus], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            subprocess.run([f"{self.c.bin}/meshattn", "--server", proxy.address, "meshes"], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        after = {n: self.requests(n) for n in ("fe1", "fe2")}
        got = sorted(after[n].get("GetMesh", 0) - before[n].get("GetMesh", 0) for n in after)
        listed = sorted(after[n].get("ListMeshes", 0) - before[n].get("ListMeshes", 0) for n in after)
        check(got == [0, 8], f"x-mesh-id from the CLI: one mesh's calls meet one front end ({got})")
        check(listed[0] > 0 and sum(listed) >= 8, f"calls without x-mesh-id are spread round robin ({listed})")

    def requests(self, name):
        """RPCs a front end answered, by method (its Prometheus counters)."""
        import urllib.request
        text = urllib.request.urlopen(f"http://127.0.0.1:{self.c.front_ends[name].metrics_port}/metrics",
                                      timeout=10).read().decode()
        out = {}
        for line in text.splitlines():
            m = re.match(r'meshattn_requests_total\{(.*)\} ([0-9.e+]+)', line)
            if m:
                method = re.search(r'method="([^"]+)"', m.group(1)).group(1)
                out[method] = out.get(method, 0) + float(m.group(2))
        return out

    def database(self):
        fe1, fe2 = self.fe("fe1"), self.fe("fe2")
        torus = self.meshes["torus"]
        self.workers(2, hold=0.5)
        jobs = [self.submit(fe1 if i % 2 else fe2, torus).job_id for i in range(6)]
        time.sleep(0.3)
        self.c.restart_postgres(down_seconds=1.5)
        for j in jobs:
            self.verify(fe1, j, torus)
        fresh = self.upload(fe2, "after-restart", data=b"v 0 0 0\nv 2 0 0\nv 0 2 0\nv 0 0 2\n"
                            b"f 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n")
        check(bool(fresh), "uploads work after the database restart")

    def corrupt(self):
        fe1 = self.fe("fe1")
        self.workers(1)
        damaged = self.upload(fe1, "damaged", data=b"v 0 0 0\nv 3 0 0\nv 0 3 0\nv 0 0 3\n"
                              b"f 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n")
        blobs = os.path.join(self.c.volume, "blobs", "mesh")
        path = None
        # The damaged mesh's blob: the one whose bytes hold its 3.0 coordinate.
        three = struct.pack("<d", 3.0)
        for root, _, files in os.walk(blobs):
            for f in files:
                p = os.path.join(root, f)
                if three in open(p, "rb").read():
                    path = p
        check(path is not None, "the damaged mesh's blob is on the shared volume")
        data = bytearray(open(path, "rb").read())
        data[40] ^= 0xFF
        open(path, "wb").write(bytes(data))
        self.workers(1)  # a fresh worker: nothing of the mesh in its memory
        try:
            self.describe(fe1, damaged)
            check(False, "a damaged mesh blob is DATA_LOSS")
        except grpc.RpcError as e:
            check(e.code() == grpc.StatusCode.DATA_LOSS, f"a damaged mesh blob is DATA_LOSS ({e.code()})")
        del self.meshes["damaged"]
        COUNTS["uploads_acknowledged"] -= 1  # damaged on purpose
        # Damaged operators are detected and recomputed, with the same result.
        torus = self.meshes["torus"]
        ops = os.path.join(self.c.volume, "operators", torus)
        for f in os.listdir(ops):
            p = os.path.join(ops, f)
            data = bytearray(open(p, "rb").read())
            data[len(data) // 2] ^= 0xFF
            open(p, "wb").write(bytes(data))
        self.workers(1)
        arrays, summary, _ = self.describe(fe1, torus)
        check(arrays == self.reference[torus] and not summary.operators_cached,
              "damaged operators are recomputed, with the same result")

    def once(self):
        c = self.c
        c.start_front_end("fe3")
        self.workers(2)
        fronts = [self.fe(n) for n in ("fe1", "fe2", "fe3")]
        mesh = self.upload(fronts[0], "once", data=sphere_obj(24, 48).encode())
        summaries = [None] * 3

        def run(i):
            summaries[i] = self.describe(fronts[i], mesh, eigenpairs=48)[1]
        threads = [threading.Thread(target=run, args=(i,)) for i in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
        computed = sum(1 for s in summaries if s is not None and not s.operators_cached)
        check(all(s is not None for s in summaries) and computed == 1,
              f"the same operators requested on three front ends at once are computed once ({computed})")

    def final_checks(self):
        fe2 = self.fe("fe2")
        for name, mesh_id in self.meshes.items():
            try:
                fe2.GetMesh(pb.GetMeshRequest(mesh_id=mesh_id), timeout=10)
            except grpc.RpcError:
                COUNTS["uploads_lost"] += 1
        check(COUNTS["uploads_lost"] == 0, f"no acknowledged upload lost ({len(self.meshes)} meshes)")
        check(COUNTS["jobs_lost"] == 0 and COUNTS["wrong_results"] == 0, "no job lost, no wrong result")


def off_to_obj(text):
    """An OFF mesh as OBJ text (the suite uploads everything as OBJ)."""
    tokens = [t for line in text.splitlines() for t in line.split("#")[0].split()]
    nv, nf = int(tokens[1]), int(tokens[2])
    at, out = 4, []
    for _ in range(nv):
        out.append("v " + " ".join(tokens[at:at + 3]))
        at += 3
    for _ in range(nf):
        k = int(tokens[at])
        out.append("f " + " ".join(str(int(i) + 1) for i in tokens[at + 1:at + 1 + k]))
        at += 1 + k
    return "\n".join(out) + "\n"


def sphere_obj(rings, segments):
    """A UV sphere as OBJ text: a mesh no other phase uploads."""
    import math
    lines = ["v 0 0 1"]
    for r in range(1, rings):
        t = math.pi * r / rings
        for s in range(segments):
            p = 2 * math.pi * s / segments
            lines.append(f"v {math.sin(t) * math.cos(p):.9f} {math.sin(t) * math.sin(p):.9f} {math.cos(t):.9f}")
    lines.append("v 0 0 -1")
    south = 1 + (rings - 1) * segments + 1

    def v(r, s):
        return 2 + (r - 1) * segments + s % segments
    for s in range(segments):
        lines.append(f"f 1 {v(1, s)} {v(1, s + 1)}")
        lines.append(f"f {south} {v(rings - 1, s + 1)} {v(rings - 1, s)}")
    for r in range(1, rings - 1):
        for s in range(segments):
            lines.append(f"f {v(r, s)} {v(r + 1, s)} {v(r + 1, s + 1)}")
            lines.append(f"f {v(r, s)} {v(r + 1, s + 1)} {v(r, s + 1)}")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
