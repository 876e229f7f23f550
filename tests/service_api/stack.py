"""Test processes of the Redis backend: a private ``redis-server`` (free port, own directory, AOF on) and real
``dramatiq workers.actors`` worker processes (one process, one thread each) on it."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
WARM_TIMEOUT_S = 240.0
HAVE_REDIS = shutil.which("redis-server") is not None


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class RedisServer:
    """``redis-server --port N --dir TMP --appendonly yes --save ''``; restartable on the same port and dir."""

    def __init__(self, directory: Path) -> None:
        self.dir = directory
        self.dir.mkdir(parents=True, exist_ok=True)
        self.port = free_port()
        self.url = f"redis://127.0.0.1:{self.port}/0"
        self.proc: subprocess.Popen | None = None

    def start(self) -> "RedisServer":
        self.proc = subprocess.Popen(
            ["redis-server", "--port", str(self.port), "--bind", "127.0.0.1", "--dir", str(self.dir),
             "--appendonly", "yes", "--save", "", "--maxmemory", "256mb", "--maxmemory-policy", "volatile-lru"],
            stdout=open(self.dir / "redis.log", "ab"), stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            try:
                if self.client().ping():
                    return self
            except Exception:  # noqa: BLE001 - not up yet
                time.sleep(0.05)
        raise RuntimeError("redis-server did not start")

    def client(self) -> Any:
        import redis

        return redis.Redis.from_url(self.url, socket_connect_timeout=1, socket_timeout=5)

    def stop(self) -> None:
        """SIGTERM: Redis flushes its AOF and exits."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=20)
        self.proc = None


class Workers:
    """Worker processes (``dramatiq workers.actors --processes 1 --threads 1``), each in its own session."""

    def __init__(self, redis_url: str, data_dir: Path, log_dir: Path, **env: str) -> None:
        self.redis_url, self.data_dir, self.log_dir, self.env = redis_url, data_dir, log_dir, env
        self.procs: list[subprocess.Popen] = []

    def start(self, n: int = 1, wait: bool = True, cli: bool = False) -> "Workers":
        """Start ``n`` workers (``cli``: by ``reachgrasp worker``, which execs the same dramatiq command)."""
        env = {**os.environ, "REDIS_URL": self.redis_url, "REACHGRASP_DATA_DIR": str(self.data_dir),
               "REACHGRASP_WARMUP_ROBOTS": "fetch", "REACHGRASP_BROKER_HEARTBEAT_S": "3",
               "PYTHONPATH": str(ROOT), **self.env}
        before = len(self.procs)
        for _ in range(n):
            log = open(self.log_dir / f"worker-{len(self.procs)}-{time.time_ns()}.log", "ab")
            cmd = ([sys.executable, "-c", "from reachgrasp.cli import main; main()", "worker", "--processes", "1"]
                   if cli else
                   [sys.executable, "-m", "dramatiq", "workers.actors", "--processes", "1", "--threads", "1"])
            self.procs.append(subprocess.Popen(
                cmd,
                cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True))
        if wait:
            self.wait_warm(before + n)
        return self

    def heartbeats(self) -> list[dict]:
        r = _client(self.redis_url)
        names = list(r.scan_iter(match="rg:worker:*"))
        return [json.loads(v) for v in r.mget(names) if v is not None] if names else []

    def wait_warm(self, n: int) -> None:
        deadline = time.monotonic() + WARM_TIMEOUT_S
        while time.monotonic() < deadline:
            for p in self.procs:
                if p.poll() is not None:
                    raise RuntimeError(f"worker exited with {p.returncode}; logs in {self.log_dir}")
            try:
                if sum(1 for h in self.heartbeats() if h.get("warm")) >= n:
                    return
            except Exception:  # noqa: BLE001 - Redis may be restarting
                pass
            time.sleep(0.2)
        raise RuntimeError(f"{n} workers not warm in {WARM_TIMEOUT_S} s; logs in {self.log_dir}")

    def kill(self, proc: subprocess.Popen) -> None:
        """SIGKILL a worker's whole process group (the dramatiq parent and its worker process)."""
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        self.procs.remove(proc)

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)
        self.procs = []


def _client(url: str) -> Any:
    import redis

    return redis.Redis.from_url(url, socket_connect_timeout=1, socket_timeout=5)
