"""Fixtures of the service tests: a real uvicorn server (``python -m service``) on a free 127.0.0.1 port with a
temporary data directory and one runner process, talked to over real HTTP with httpx.

Every test on the ``server`` fixture runs against both job backends (``backend``): the embedded process pool,
and Dramatiq workers on Redis (a private ``redis-server`` and one real worker process, :mod:`.stack`)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

import pytest

httpx = pytest.importorskip("httpx")
pytest.importorskip("fastapi")
pytest.importorskip("uvicorn")

ROOT = Path(__file__).resolve().parents[2]
OBJECTS = ROOT / "objects"
START_TIMEOUT_S = 180.0
CORE_CACHE: list[Path] = []
"""The core's disk cache (object distance fields) shared by every server of the session, so each mesh's field is
built once per test run."""


@pytest.fixture(scope="session", autouse=True)
def _core_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    CORE_CACHE.append(tmp_path_factory.mktemp("core-cache"))


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    """One ``python -m service`` process; ``start`` waits for ``/readyz``, ``stop`` ends it (SIGTERM, then kill)."""

    def __init__(self, data_dir: Path, **env: str) -> None:
        self.data_dir, self.env = data_dir, env
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen | None = None
        self.log = data_dir.parent / f"server-{self.port}.log"

    def start(self, wait_ready: bool = True) -> "Server":
        env = {**os.environ, "REACHGRASP_HOST": "127.0.0.1", "REACHGRASP_PORT": str(self.port),
               "REACHGRASP_DATA_DIR": str(self.data_dir), "REACHGRASP_WORKERS": "1",
               "REACHGRASP_WARMUP_ROBOTS": "fetch", "PYTHONPATH": str(ROOT),
               "REACHGRASP_ROBOT_SRDF_SAMPLES": "300", "REACHGRASP_ROBOT_CHUNK_SIZE": "1024",
               "REACHGRASP_MAX_ROBOT_UNPACKED_BYTES": str(16 * 1024 * 1024),
               "REACHGRASP_MAX_ROBOT_UPLOAD_BYTES": str(8 * 1024 * 1024),
               **({"REACHGRASP_CACHE": str(CORE_CACHE[0])} if CORE_CACHE else {}), **self.env}
        self._logf = open(self.log, "ab")
        self.proc = subprocess.Popen([sys.executable, "-m", "service"], cwd=ROOT, env=env,
                                     stdout=self._logf, stderr=subprocess.STDOUT)
        headers = {"Authorization": f"Bearer {self.env['REACHGRASP_API_KEYS'].split(',')[0]}"} \
            if self.env.get("REACHGRASP_API_KEYS") else {}
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}:\n{self.log.read_text()[-4000:]}")
            try:
                r = httpx.get(self.url + ("/readyz" if wait_ready else "/healthz"), headers=headers, timeout=2)
                if r.status_code == 200:
                    return self
            except httpx.TransportError:
                pass
            time.sleep(0.2)
        self.stop()
        raise RuntimeError(f"server not ready in {START_TIMEOUT_S} s:\n{self.log.read_text()[-4000:]}")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self.proc = None
        if getattr(self, "_logf", None) is not None:
            self._logf.close()
            self._logf = None

    def client(self, **kw: object) -> "httpx.Client":
        return httpx.Client(base_url=self.url, timeout=60, **kw)


def _have_workers() -> bool:
    from .stack import HAVE_REDIS

    try:
        import dramatiq  # noqa: F401
        import redis  # noqa: F401
    except ImportError:
        return False
    return HAVE_REDIS


BACKENDS = ["embedded", "redis"] if _have_workers() else ["embedded"]


class Backend:
    """The job backend under a server: nothing (embedded) or a private Redis with ``workers`` worker processes
    sharing the server's data directory. ``env`` goes to the :class:`Server`."""

    def __init__(self, kind: str, base: Path, workers: int = 1) -> None:
        self.kind, self.base, self.n = kind, base, workers
        self.env: dict[str, str] = {}
        self.redis = self.workers = None

    def start(self) -> "Backend":
        if self.kind == "redis":
            from .stack import RedisServer, Workers

            self.redis = RedisServer(self.base / "redis").start()
            cache = {"REACHGRASP_CACHE": str(CORE_CACHE[0])} if CORE_CACHE else {}
            self.workers = Workers(self.redis.url, self.base / "data", self.base, **cache).start(self.n)
            self.env = {"REDIS_URL": self.redis.url}
        return self

    def stop(self) -> None:
        if self.workers is not None:
            self.workers.stop()
        if self.redis is not None:
            self.redis.stop()


@pytest.fixture(scope="session", params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> str:
    """``embedded`` or ``redis``: the job backend of the session's server."""
    return request.param


@pytest.fixture(scope="session")
def server(backend: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """The shared server of the service tests (its data directory lives for the session)."""
    base = tmp_path_factory.mktemp(f"service-{backend}")
    b = Backend(backend, base).start()
    try:
        s = Server(base / "data", **b.env).start()
    except BaseException:
        b.stop()
        raise
    s.backend = b
    yield s
    s.stop()
    b.stop()


@pytest.fixture()
def client(server: Server) -> Iterator["httpx.Client"]:
    with server.client() as c:
        yield c


def upload(client: "httpx.Client", path: Path, name: str | None = None, scale: float | None = None) -> "httpx.Response":
    files = {"file": (name or path.name, path.read_bytes(), "application/octet-stream")}
    data = {"scale": str(scale)} if scale is not None else {}
    return client.post("/v1/meshes", files=files, data=data)


def wait_job(client: "httpx.Client", job_id: str, timeout: float = 240.0) -> dict:
    """Poll a job until it finishes; returns its record."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        j = client.get(f"/v1/jobs/{job_id}").json()
        if j["status"] in ("succeeded", "failed", "cancelled"):
            return j
        time.sleep(0.2)
    raise AssertionError(f"job {job_id} did not finish in {timeout} s: {j}")


def is_problem(r: "httpx.Response", status: int, field: str | None = None) -> dict:
    """Assert an RFC 9457 problem response with that status (and field); returns the body."""
    assert r.status_code == status, (r.status_code, r.text)
    assert r.headers["content-type"].startswith("application/problem+json"), r.headers["content-type"]
    body = r.json()
    assert body["status"] == status and body["title"] and body["detail"]
    if field is not None:
        assert body.get("field") == field, body
    return body
