#!/usr/bin/python3
"""Load through the distributed mode, against the embedded mode in the same run (loopback only).

Starts the processes itself (tests/cluster/local_cluster.py) and runs meshattn-load against them:
  overhead   a cache-hit Describe, one closed-loop client: p50 of the embedded server against the
             distributed mode (front end + worker process, direct and through HAProxy)
  scaling    a CPU-bound Deform mix, 8 closed-loop clients: 1 against 2 worker processes of one
             thread each
  overload   open loop at 4x the measured 2-worker capacity with a small queue: only
             RESOURCE_EXHAUSTED with retry delays, the admitted p99, every process's peak RSS
  soak       open loop at half the capacity for --soak-seconds: every process's RSS sampled,
             the database's and the blob volume's sizes before and after
Prints one JSON object. --parts runs some of them (overload and soak need scaling's capacity);
--scaling-mesh changes the mesh of the CPU-bound mix (the committed hand by default): on a larger
mesh each request computes longer, so the share of the front end, the database and the load
generator, which run on the same cores, shrinks.

    bench/cluster_load.py --bin build/bin [--models models] [--soak-seconds 600]
                          [--parts overhead,scaling,overload,soak] [--scaling-mesh FILE]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(root, "tests", "cluster"))
from local_cluster import LocalCluster, Process, free_port  # noqa: E402


def load(bin_dir, server, mesh, args):
    out = subprocess.run([f"{bin_dir}/meshattn-load", "--server", server, "--mesh", mesh] + args,
                         check=True, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    sys.stderr.write(out.stderr)
    return json.loads(out.stdout)["levels"]


def rss_bytes(pid):
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def du(path):
    return int(subprocess.run(["du", "-sb", path], text=True, stdout=subprocess.PIPE).stdout.split()[0])


def embedded(bin_dir, models, work):
    port, metrics = free_port(), free_port()
    p = Process("embedded", [f"{bin_dir}/meshattn-server", "--listen", f"127.0.0.1:{port}", "--metrics_listen",
                             f"127.0.0.1:{metrics}", "--models", models, "--data_directory",
                             os.path.join(work, "embedded"), "--threads", "1"], os.path.join(work, "embedded.log"))
    p.wait_serving("the embedded server")
    p.address = f"127.0.0.1:{port}"
    return p


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=os.path.join(root, "build", "bin"))
    ap.add_argument("--models", default=os.path.join(root, "models"))
    ap.add_argument("--soak-seconds", type=float, default=600)
    ap.add_argument("--work")
    ap.add_argument("--parts", default="overhead,scaling,overload,soak")
    ap.add_argument("--scaling-mesh", default=os.path.join(root, "tests", "data", "hand_posed.obj"))
    args = ap.parse_args()
    parts = set(args.parts.split(","))
    unknown = parts - {"overhead", "scaling", "overload", "soak"}
    if unknown:
        sys.exit(f"cluster_load.py: unknown parts {sorted(unknown)} (overhead, scaling, overload, soak)")
    if parts & {"overload", "soak"} and "scaling" not in parts:
        sys.exit("cluster_load.py: overload and soak run at rates set by scaling's capacity: add scaling")
    work = args.work or tempfile.mkdtemp(prefix="meshattn-cluster-load-")
    os.makedirs(work, exist_ok=True)
    os.chmod(work, 0o755)
    torus = os.path.join(root, "tests", "data", "torus.obj")
    hand = args.scaling_mesh
    result = {"benchmark": "cluster_load", "scaling_mesh": os.path.basename(hand)}

    emb = embedded(args.bin, args.models, work)
    try:
        if "overhead" in parts:
            result["overhead"] = {"embedded": load(args.bin, emb.address, torus,
                                                   ["--clients", "1", "--requests", "400", "--mix", "describe"])[0]}
        if "scaling" in parts:
            result["scaling"] = {"embedded_1_thread": load(args.bin, emb.address, hand,
                                                           ["--clients", "8", "--requests", "80", "--mix",
                                                            "deform"])[0]}
    finally:
        emb.signal(15)
        emb.wait(30)

    with LocalCluster(args.bin, args.models, work=os.path.join(work, "cluster"), queue_capacity=8,
                      repo=root) as c:
        measure_cluster(c, args, parts, result, torus, hand)
    print(json.dumps(result, indent=1))


def measure_cluster(c, args, parts, result, torus, hand):
    """Starts PostgreSQL, a front end, workers and HAProxy in `c` and measures the distributed side
    of `parts` into `result` (scaling's capacity sets overload's and soak's rates)."""
    c.start_postgres()
    fe = c.start_front_end("fe1")
    c.start_worker("w1")
    proxy = c.start_haproxy()
    time.sleep(1.0)
    if "overhead" in parts:
        o = result["overhead"]
        o["distributed"] = load(args.bin, fe.address, torus, ["--clients", "1", "--requests", "400", "--mix",
                                                              "describe"])[0]
        o["distributed_through_haproxy"] = load(args.bin, proxy.address, torus,
                                                ["--clients", "1", "--requests", "400", "--mix", "describe"])[0]
        # The database's timestamps of those requests: queued -> held by a worker -> finished.
        rows = subprocess.run(["psql", "-h", c.pg_dir, "-U", "meshattn", "-d", "postgres", "-tAF,", "-c",
                               "SELECT extract(epoch from started_at - submitted_at), extract(epoch from "
                               "finished_at - started_at) FROM meshattn_jobs WHERE kind = 'describe' AND "
                               "state = 'succeeded'"], check=True, text=True, stdout=subprocess.PIPE).stdout
        waits = sorted(float(r.split(",")[0]) for r in rows.split())
        runs = sorted(float(r.split(",")[1]) for r in rows.split())
        o["queued_to_claimed_p50_ms"] = 1e3 * waits[len(waits) // 2]
        o["claimed_to_finished_p50_ms"] = 1e3 * runs[len(runs) // 2]
        o["p50_added_ms"] = o["distributed"]["latency_p50_ms"] - o["embedded"]["latency_p50_ms"]
        o["p50_added_through_haproxy_ms"] = (o["distributed_through_haproxy"]["latency_p50_ms"] -
                                             o["embedded"]["latency_p50_ms"])
    if "scaling" not in parts:
        return
    s = result["scaling"]
    s["one_worker"] = load(args.bin, fe.address, hand, ["--clients", "8", "--requests", "80", "--mix", "deform"])[0]
    c.start_worker("w2")
    s["two_workers"] = load(args.bin, fe.address, hand, ["--clients", "8", "--requests", "160", "--mix",
                                                         "deform"])[0]
    s["speedup"] = s["two_workers"]["throughput_rps"] / s["one_worker"]["throughput_rps"]
    capacity = s["two_workers"]["throughput_rps"]
    procs = {"fe1": fe, "w1": c.workers["w1"], "w2": c.workers["w2"], "haproxy": proxy}

    peaks = {n: 0 for n in procs}
    if "overload" not in parts:
        return
    overload = load(args.bin, fe.address, hand, ["--rate", f"{4 * capacity:.2f}", "--seconds", "20",
                                                 "--requests", "100000", "--mix", "deform"])[0]
    for n, p in procs.items():
        peaks[n] = max(peaks[n], rss_bytes(p.popen.pid))
    result["overload"] = {"rate_rps": 4 * capacity, "level": overload, "rss_bytes_after": peaks}
    if "soak" not in parts:
        return

    db = lambda: int(subprocess.run(["psql", "-h", c.pg_dir, "-U", "meshattn", "-d", "postgres", "-tAc",
                                     "SELECT pg_database_size('postgres')"], text=True,
                                    stdout=subprocess.PIPE).stdout.strip())
    soak = {"rate_rps": 0.5 * capacity, "seconds": args.soak_seconds, "db_bytes_before": db(),
            "volume_bytes_before": du(c.volume), "rss_samples": {n: [] for n in procs}}
    runner = subprocess.Popen([f"{args.bin}/meshattn-load", "--server", fe.address, "--mesh", hand, "--rate",
                               f"{0.5 * capacity:.2f}", "--seconds", str(args.soak_seconds), "--requests",
                               "10000000", "--mix", "deform,describe"], text=True, stdout=subprocess.PIPE,
                              stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    while runner.poll() is None and time.monotonic() - t0 < args.soak_seconds + 120:
        for n, p in procs.items():
            soak["rss_samples"][n].append(rss_bytes(p.popen.pid))
        time.sleep(10)
    soak["level"] = json.loads(runner.communicate()[0])["levels"][0]
    soak["db_bytes_after"], soak["volume_bytes_after"] = db(), du(c.volume)
    growth = {}
    for n, samples in soak["rss_samples"].items():
        warm = samples[len(samples) // 5:] or samples  # the first fifth is warm-up
        growth[n] = (max(warm) - warm[0]) / max(1, warm[0])
    soak["rss_growth_after_warmup"] = growth
    result["soak"] = soak


if __name__ == "__main__":
    sys.exit(main())
