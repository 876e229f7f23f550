"""Benchmark of the HTTP service with the embedded runner (printed, not asserted; starts the service itself).

* latency of a plan request (Fetch, 10K steps by default) on a cached scene and on a new obstacle set (the
  obstacle-embedded SDF built inside the job): p50 / p95 of the end-to-end time (POST /v1/scenes + POST /v1/plans
  until the final server-sent event) and of **the service's own overhead** = end-to-end minus the job's ``plan()``
  time (for a new obstacle set this includes building its field);
* throughput with 1 and 2 runner processes (``--jobs`` plans submitted at once), and the ratio;
* the same latency and throughput with the Redis backend (``--redis-workers``, default 1, 2 and 4 worker
  processes; a private ``redis-server`` on a free port and ``dramatiq workers.actors`` processes per setting),
  and the SDF cache hit latency (Redis GET + decode of the Fetch paper-grid field).

Targets on the 2-core development machine: overhead p95 <= 0.15 s (with Redis too); a new obstacle set adds <= 0.5 s
over a cached one; throughput 2 runners / 1 runner >= 1.8; cache hit <= 15 ms. (4 workers oversubscribe 2 cores.)

Usage: ``python bench/service.py [--steps 10000] [--n 10] [--jobs 4] [--redis-workers 1,2,4] [--json]``; ``--json`` prints one JSON object
as the last line. Talks only to 127.0.0.1.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MESH = ROOT / "objects" / "006_mustard_bottle" / "mesh.obj"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Service:
    """The service with ``workers`` embedded runners, or (``redis``) a private redis-server and ``workers``
    worker processes."""

    def __init__(self, data_dir: Path, workers: int, redis: bool = False) -> None:
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, "REACHGRASP_PORT": str(self.port), "REACHGRASP_HOST": "127.0.0.1",
               "REACHGRASP_DATA_DIR": str(data_dir), "REACHGRASP_WORKERS": str(workers),
               "REACHGRASP_WARMUP_ROBOTS": "fetch", "PYTHONPATH": str(ROOT)}
        self.log = open(data_dir.parent / f"service-{'redis-' if redis else ''}{workers}.log", "ab")
        self.helpers: list[subprocess.Popen] = []
        if redis:
            rport = _free_port()
            rdir = data_dir.parent / f"redis-{workers}"
            rdir.mkdir(parents=True, exist_ok=True)
            self.helpers.append(subprocess.Popen(
                ["redis-server", "--port", str(rport), "--bind", "127.0.0.1", "--dir", str(rdir), "--appendonly",
                 "yes", "--save", "", "--maxmemory", "1gb", "--maxmemory-policy", "volatile-lru"],
                stdout=self.log, stderr=subprocess.STDOUT))
            env["REDIS_URL"] = self.redis_url = f"redis://127.0.0.1:{rport}/0"
            time.sleep(0.5)
            for _ in range(workers):  # one process each, as `reachgrasp worker` runs them
                self.helpers.append(subprocess.Popen(
                    [sys.executable, "-m", "dramatiq", "workers.actors", "--processes", "1", "--threads", "1"],
                    cwd=ROOT, env=env, stdout=self.log,
                    stderr=subprocess.STDOUT, start_new_session=True))
        self.proc = subprocess.Popen([sys.executable, "-m", "service"], cwd=ROOT, env=env, stdout=self.log,
                                     stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            try:
                r = httpx.get(self.url + "/readyz", timeout=2)
                if r.status_code == 200 and r.json()["runners_warm"] >= workers:
                    return
            except httpx.TransportError:
                pass
            if self.proc.poll() is not None:
                raise SystemExit(f"service exited ({self.proc.returncode}):\n{Path(self.log.name).read_text()[-3000:]}")
            time.sleep(0.2)
        self.close()
        raise SystemExit(f"service not ready in 300 s:\n{Path(self.log.name).read_text()[-3000:]}")

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        for p in reversed(self.helpers):  # workers (their own process groups), then redis-server
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM) if os.getpgid(p.pid) == p.pid else p.terminate()
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        self.log.close()


def _scene(mesh_id: str, box_y: float) -> dict:
    pose = lambda x, y, z: {"position": [x, y, z], "quaternion_xyzw": [0, 0, 0, 1]}  # noqa: E731
    return {"robot": "fetch", "embedding": "paper",
            "object": {"mesh": mesh_id, "pose": pose(0.75, 0.0, 0.83)},
            "obstacles": [{"type": "box", "size": [0.6, 1.2, 0.04], "pose": pose(0.85, 0.0, 0.68)},
                          {"type": "box", "size": [0.1, 0.1, 0.2], "pose": pose(0.8, box_y, 0.8)},
                          {"type": "box", "size": [0.1, 0.1, 0.2], "pose": pose(0.8, -0.3, 0.8)}]}


def _finish(c: httpx.Client, job_id: str) -> dict:
    """Follow the job's events to the final one; returns the job record."""
    with c.stream("GET", f"/v1/jobs/{job_id}/events", timeout=600) as r:
        for line in r.iter_lines():
            if line.startswith("event: ") and line[7:] in ("succeeded", "failed", "cancelled"):
                break
    return c.get(f"/v1/jobs/{job_id}").json()


def _timed_plan(c: httpx.Client, scene: dict, steps: int, seed: int, planner: str) -> tuple[float, dict]:
    t = time.perf_counter()
    sid = c.post("/v1/scenes", json=scene).json()["scene_id"]
    job = c.post("/v1/plans", json={"scene_id": sid, "request": {"planner": planner, "steps": steps, "n_grasps": 20, "seed": seed}}).json()
    rec = _finish(c, job["id"])
    e2e = time.perf_counter() - t
    if rec["status"] != "succeeded":
        raise SystemExit(f"job failed: {rec['error']}")
    return e2e, rec


def _pct(xs: list[float]) -> dict[str, float]:
    return {"p50": float(np.percentile(xs, 50)), "p95": float(np.percentile(xs, 95))}


def latency(svc: Service, steps: int, n: int, planner: str) -> dict:
    with httpx.Client(base_url=svc.url, timeout=120) as c:
        mesh_id = c.post("/v1/meshes", files={"file": (MESH.name, MESH.read_bytes())}).json()["mesh_id"]
        _timed_plan(c, _scene(mesh_id, 0.3), steps, 0, planner)  # prepares the mesh and caches the scene's field
        out: dict[str, dict] = {}
        for kind in ("cached", "new_obstacles"):
            e2e, over, plan_s, sdf_s = [], [], [], []
            for i in range(n):
                y = 0.3 if kind == "cached" else 0.31 + 0.01 * i + 0.001 * steps % 7  # a new field every time
                t, rec = _timed_plan(c, _scene(mesh_id, y), steps, i, planner)
                assert rec["timings"]["sdf_cache_hit"] is (kind == "cached"), rec["timings"]
                e2e.append(t)
                plan_s.append(rec["timings"]["plan"])
                sdf_s.append(rec["timings"]["sdf"])
                over.append(t - rec["timings"]["plan"])
            out[kind] = {"end_to_end": _pct(e2e), "overhead": _pct(over), "plan": _pct(plan_s), "sdf": _pct(sdf_s)}
    return out


def throughput(svc: Service, steps: int, jobs: int, planner: str) -> float:
    with httpx.Client(base_url=svc.url, timeout=120) as c:
        mesh_id = c.post("/v1/meshes", files={"file": (MESH.name, MESH.read_bytes())}).json()["mesh_id"]
        sid = c.post("/v1/scenes", json=_scene(mesh_id, 0.3)).json()["scene_id"]
        body = {"scene_id": sid, "request": {"planner": planner, "steps": steps, "n_grasps": 20, "seed": 0}}
        for _ in range(2):  # every runner prepares the mesh and loads the field once
            ids = [c.post("/v1/plans", json=body).json()["id"] for _ in range(2)]
            [_finish(c, i) for i in ids]
        t = time.perf_counter()
        ids = [c.post("/v1/plans", json={**body, "request": {**body["request"], "seed": s}}).json()["id"]
               for s in range(jobs)]
        recs = [_finish(c, i) for i in ids]
        wall = time.perf_counter() - t
        assert all(r["status"] == "succeeded" for r in recs)
    return jobs / wall


def cache_hit_ms(redis_url: str, n: int = 50) -> dict[str, float]:
    """Redis GET + decode of the Fetch paper-grid field (the grid of every Fetch scene field)."""
    sys.path.insert(0, str(ROOT))
    import redis
    import reachgrasp
    from workers.sdf_cache import SDFCache

    res = reachgrasp.Resources()
    robot = res.robot("fetch")
    cache, key = SDFCache(redis.Redis.from_url(redis_url), ttl_s=600), secrets.token_hex(32)
    cache.put(key, res.base_sdf(robot))
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        assert cache.get(key, robot) is not None
        ts.append((time.perf_counter() - t) * 1e3)
    return _pct(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--n", type=int, default=10, help="plans per latency series")
    ap.add_argument("--jobs", type=int, default=4, help="plans submitted at once for the throughput")
    ap.add_argument("--redis-workers", default="1,2,4",
                    help="worker process counts of the Redis backend (comma-separated; empty: skip it)")
    ap.add_argument("--planner", default="sa-ours", choices=["reachgrasp", "sa-ours", "sa-cp"],
                    help="the plans' planner (default sa-ours, as the README's figures were measured; the service's "
                         "own default is reachgrasp)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    res: dict = {"steps": a.steps, "n": a.n, "jobs": a.jobs}
    redis_counts = [int(x) for x in a.redis_workers.split(",") if x.strip()]
    with tempfile.TemporaryDirectory() as d:
        for workers in (1, 2):
            svc = Service(Path(d) / f"data{workers}", workers)
            try:
                if workers == 1:
                    res["latency"] = latency(svc, a.steps, a.n, a.planner)
                res[f"throughput_{workers}"] = throughput(svc, a.steps, a.jobs, a.planner)
            finally:
                svc.close()
        for workers in redis_counts:
            svc = Service(Path(d) / f"redis-data{workers}", workers, redis=True)
            try:
                res.setdefault("redis", {})[str(workers)] = {"latency": latency(svc, a.steps, a.n, a.planner),
                                                             "throughput": throughput(svc, a.steps, a.jobs, a.planner)}
                if "cache_hit_ms" not in res:
                    res["cache_hit_ms"] = cache_hit_ms(svc.redis_url)
            finally:
                svc.close()
    res["throughput_ratio"] = res["throughput_2"] / res["throughput_1"]
    lat = res["latency"]
    res["new_obstacles_extra_p50"] = lat["new_obstacles"]["end_to_end"]["p50"] - lat["cached"]["end_to_end"]["p50"]
    # the same difference without plan() (whose time varies with the field and the machine's load)
    res["new_obstacles_extra_outside_plan_p50"] = lat["new_obstacles"]["overhead"]["p50"] - lat["cached"]["overhead"]["p50"]
    for kind in ("cached", "new_obstacles"):
        L = lat[kind]
        print(f"{kind:14s} end-to-end p50 {L['end_to_end']['p50']:.3f} s  p95 {L['end_to_end']['p95']:.3f} s | "
              f"overhead p50 {L['overhead']['p50']:.3f} s  p95 {L['overhead']['p95']:.3f} s (target p95 <= 0.15) | "
              f"plan() p50 {L['plan']['p50']:.3f} s | sdf p50 {L['sdf']['p50']:.3f} s")
    print(f"new obstacle set adds {res['new_obstacles_extra_outside_plan_p50']:.3f} s outside plan() at p50 "
          f"(target <= 0.5 s; end-to-end p50 difference {res['new_obstacles_extra_p50']:.3f} s)")
    print(f"throughput: 1 runner {res['throughput_1']:.3f} plans/s, 2 runners {res['throughput_2']:.3f} plans/s, "
          f"ratio {res['throughput_ratio']:.2f} (target >= 1.8)")
    for workers, run in res.get("redis", {}).items():
        for kind in ("cached", "new_obstacles"):
            L = run["latency"][kind]
            print(f"redis {workers} worker(s) {kind:14s} end-to-end p50 {L['end_to_end']['p50']:.3f} s  p95 "
                  f"{L['end_to_end']['p95']:.3f} s | overhead p50 {L['overhead']['p50']:.3f} s  p95 "
                  f"{L['overhead']['p95']:.3f} s (target p95 <= 0.15)")
        print(f"redis {workers} worker(s) throughput {run['throughput']:.3f} plans/s")
    if "cache_hit_ms" in res:
        h = res["cache_hit_ms"]
        print(f"SDF cache hit (Redis GET + decode, paper grid): p50 {h['p50']:.1f} ms  p95 {h['p95']:.1f} ms "
              "(target <= 15 ms)")
    if a.json:
        print(json.dumps(res))


if __name__ == "__main__":
    main()
