"""A meshattn deployment on one machine, for the cluster suite and scripts/cluster-demo.

LocalCluster starts real processes on loopback: a PostgreSQL server (initdb into a scratch folder,
run as the `postgres` user when this runs as root, listening on a Unix socket in that folder
only), meshattn-server front ends, meshattn-worker processes and, optionally, HAProxy in front of
the front ends. Every process is killed when the cluster stops (also on an exception). Nothing
listens beyond 127.0.0.1. With a Container, the front ends and workers run from the container
image instead of the host's build (podman, host network, the scratch folder mounted at its own
path), as the distributed overlay deploys them.
"""
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import tempfile
import time


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def postgres_bin():
    for major in ("17", "16", "15", "14", "13"):
        d = f"/usr/lib/postgresql/{major}/bin"
        if os.path.exists(os.path.join(d, "initdb")):
            return d
    raise RuntimeError("PostgreSQL's initdb is not installed (Debian package postgresql)")


class Process:
    def __init__(self, name, args, log_path, env=None):
        self.name, self.args, self.log_path = name, args, log_path
        self.log = open(log_path, "ab")
        self.popen = subprocess.Popen(args, stdout=self.log, stderr=subprocess.STDOUT, env=env)

    def alive(self):
        return self.popen.poll() is None

    def signal(self, sig):
        if self.alive():
            self.popen.send_signal(sig)

    def wait(self, timeout):
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def wait_serving(self, what, seconds=60):
        """Waits for the process's "serving" log line; RuntimeError with its log if it dies first."""
        deadline = time.monotonic() + seconds
        while '"event":"serving"' not in self.log_text():
            if not self.alive() or time.monotonic() > deadline:
                raise RuntimeError(f"{what} did not start:\n{self.log_text()[-3000:]}")
            time.sleep(0.05)
        return self

    def log_text(self):
        self.log.flush()
        with open(self.log_path, "rb") as f:
            return f.read().decode(errors="replace")


class Container:
    """Runs a LocalCluster's meshattn processes from a container image: each one `podman run` in
    the foreground (podman passes SIGTERM on to it), named meshattn-NAME, with the image's own
    binaries and bundled models."""
    bin = "/usr/local/bin"
    models = "/opt/meshattn/models"

    def __init__(self, image, podman=("podman", "--runtime", "/usr/sbin/runc")):
        self.image, self.podman = image, list(podman)

    def command(self, name, args, mounts):
        # Explicit ulimits: podman's defaults may exceed what a sandboxed host grants.
        return self.podman + ["run", "--rm", "--name", f"meshattn-{name}", "--network=host", "--ulimit",
                              "nofile=20000:20000", "--ulimit", "nproc=4096:4096"] + \
            [f"--volume={m}:{m}" for m in mounts] + ["--entrypoint", args[0], self.image] + args[1:]

    def kill(self, name, sig):
        """A signal to the container itself: a SIGKILL of the podman client would leave it running."""
        subprocess.run(self.podman + ["kill", "--signal", str(int(sig)), f"meshattn-{name}"],
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def remove(self, name):
        subprocess.run(self.podman + ["rm", "-f", f"meshattn-{name}"], stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)


class LocalCluster:
    def __init__(self, bin_dir, models, work=None, lease_seconds=1.0, max_attempts=3, queue_capacity=64,
                 repo=None, container=None):
        self.container = container
        self.bin = container.bin if container else bin_dir
        self.models = container.models if container else models
        self.work = work or tempfile.mkdtemp(prefix="meshattn-cluster-")
        self.lease_seconds, self.max_attempts, self.queue_capacity = lease_seconds, max_attempts, queue_capacity
        self.repo = repo
        self.volume = os.path.join(self.work, "volume")
        os.makedirs(self.volume, exist_ok=True)
        if container:  # the image's processes run as their own user
            os.chmod(self.work, 0o777)
            os.chmod(self.volume, 0o777)
        self.pg_dir = os.path.join(self.work, "pg")
        self.front_ends, self.workers = {}, {}
        self.haproxy = None
        self.dsn = None
        self._pg_prefix = []

    # --- PostgreSQL -------------------------------------------------------------------------
    def start_postgres(self):
        bindir = postgres_bin()
        os.makedirs(self.pg_dir, exist_ok=True)
        if os.geteuid() == 0:
            os.chmod(self.pg_dir, 0o777)
            shutil.chown(self.pg_dir, "postgres", "postgres")
            self._pg_prefix = ["runuser", "-u", "postgres", "--"]
        self._pg = bindir
        data = os.path.join(self.pg_dir, "data")
        if not os.path.exists(data):
            subprocess.run(self._pg_prefix + [f"{bindir}/initdb", "-D", data, "-A", "trust", "-U", "meshattn",
                                              "-E", "UTF8", "--no-sync"], check=True, stdout=subprocess.DEVNULL)
        self._pg_ctl("start")
        self.dsn = f"host={self.pg_dir} port=5432 user=meshattn dbname=postgres"

    def _pg_ctl(self, action, mode="fast"):
        data = os.path.join(self.pg_dir, "data")
        args = self._pg_prefix + [f"{self._pg}/pg_ctl", "-D", data, "-w", "-t", "60"]
        if action == "start":
            args += ["-l", os.path.join(self.pg_dir, "server.log"), "-o",
                     f"-k {self.pg_dir} -c listen_addresses='' -p 5432 -c fsync=off -c max_connections=300",
                     "start"]
        else:
            args += ["-m", mode, "stop"]
        subprocess.run(args, check=True, stdout=subprocess.DEVNULL)

    def restart_postgres(self, down_seconds=1.0):
        self._pg_ctl("stop")
        time.sleep(down_seconds)
        self._pg_ctl("start")

    # --- meshattn processes ---------------------------------------------------------------------
    def _log_path(self, name):
        """A fresh log per start of a process (name.0.log, name.1.log, ...), so a start waits for
        its own "serving" line and earlier runs stay readable."""
        starts = getattr(self, "_starts", {})
        self._starts = starts
        starts[name] = starts.get(name, -1) + 1
        return os.path.join(self.work, f"{name}.{starts[name]}.log")

    def _process(self, name, args, log):
        if self.container:
            self.container.remove(name)  # a killed one's leftovers
            args = self.container.command(name, args, [self.work])  # the volume and PostgreSQL's socket are in it
        return Process(name, args, log)

    def start_front_end(self, name, front_end_only=True, extra=()):
        """Starts (or restarts, on the same ports) a front end; returns its Process."""
        ports = getattr(self, "_ports", {})
        self._ports = ports
        if name not in ports:
            ports[name] = (free_port(), free_port())
        port, metrics_port = ports[name]
        log = self._log_path(name)
        args = [f"{self.bin}/meshattn-server", "--listen", f"127.0.0.1:{port}", "--metrics_listen",
                f"127.0.0.1:{metrics_port}", "--models", self.models, "--data_directory",
                os.path.join(self.work, name), "--database", self.dsn, "--blob_directory", self.volume,
                "--lease_seconds", str(self.lease_seconds), "--max_attempts", str(self.max_attempts),
                "--queue_capacity", str(self.queue_capacity), "--grace_seconds", "5"]
        if front_end_only:
            args.append("--front_end_only")
        p = self._process(name, args + list(extra), log)
        p.address, p.metrics_port = f"127.0.0.1:{port}", metrics_port
        self.front_ends[name] = p.wait_serving(f"front end {name}")
        return p

    def start_worker(self, name, extra=()):
        log = self._log_path(name)
        args = [f"{self.bin}/meshattn-worker", "--database", self.dsn, "--blob_directory", self.volume,
                "--models", self.models, "--threads", "1", "--lease_seconds", str(self.lease_seconds),
                "--max_attempts", str(self.max_attempts), "--queue_capacity", str(self.queue_capacity),
                "--grace_seconds", "5", "--runner_id", name]
        metrics_port = free_port()
        args += ["--metrics_listen", f"127.0.0.1:{metrics_port}"]
        self.workers[name] = self._process(name, args + list(extra), log).wait_serving(f"worker {name}")
        self.workers[name].metrics_port = metrics_port
        return self.workers[name]

    def start_haproxy(self):
        if not shutil.which("haproxy"):
            raise RuntimeError("haproxy is not installed")
        port = free_port()
        template = open(os.path.join(self.repo, "deploy", "distributed", "haproxy.cfg")).read()
        servers = "\n".join(
            f"    server {name} {p.address} proto h2 check port {p.metrics_port} check-proto h1 inter 300ms fall 1 rise 1"
            for name, p in self.front_ends.items())
        cfg = re.sub(r"bind :50051[^\n]*", f"bind 127.0.0.1:{port} proto h2", template) \
                      .replace("bind :8404", f"bind 127.0.0.1:{free_port()}")
        cfg = re.sub(r"    # servers:.*?\n    server-template [^\n]*\n", lambda m: servers + "\n", cfg, flags=re.S)
        path = os.path.join(self.work, "haproxy.cfg")
        open(path, "w").write(cfg)
        subprocess.run(["haproxy", "-c", "-q", "-f", path], check=True)
        self.haproxy = Process("haproxy", ["haproxy", "-db", "-f", path], os.path.join(self.work, "haproxy.log"))
        self.haproxy.address = f"127.0.0.1:{port}"
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                return self.haproxy
            except OSError:
                time.sleep(0.05)
        raise RuntimeError("haproxy did not start:\n" + self.haproxy.log_text())

    def kill(self, name, sig=signal.SIGKILL):
        p = self.front_ends.get(name) or self.workers.get(name)
        if self.container:
            self.container.kill(name, sig)
        else:
            p.signal(sig)
        p.wait(30)

    def stop(self):
        procs = list(self.front_ends.values()) + list(self.workers.values()) + ([self.haproxy] if self.haproxy else [])
        for p in procs:
            p.signal(signal.SIGTERM)
        for p in procs:
            if p.wait(15) is None:
                if self.container and p is not self.haproxy:
                    self.container.kill(p.name, signal.SIGKILL)
                p.signal(signal.SIGKILL)
                p.wait(5)
        if self.container:
            for name in list(self.front_ends) + list(self.workers):
                self.container.remove(name)
        if self.dsn:
            try:
                self._pg_ctl("stop", mode="immediate")
            except subprocess.CalledProcessError:
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
