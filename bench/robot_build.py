"""Benchmark: a new robot's paper-grid reachability space built by 2 Dramatiq workers over Redis (createRobot, then
its build job) against the single-machine ``reachgrasp reachability build --workers 2``, in the same run.

The robot is the bare Staubli TX60L (``tests/data/staubli_tx60l``) onboarded by ``reachgrasp robot init`` (its
SRDF included in the package, so the upload does not generate one) on the paper's grid resolution
(:data:`PAPER_GRID`), under a fresh name and fresh chunk caches for
both builds. Printed: the CLI's wall time (process start to exit), the service's upload time (POST /v1/robots:
unpack + ``robot check``), its build time (the job's ``created_at`` to ``finished_at``) and upload + build, and
the ratio service / CLI (target <= 1.2). Workers are started and warmed (Fetch) before the upload, as a deployment
runs them. Run it ``nice`` with ``NUMBA_NUM_THREADS=1`` on a shared machine.

Usage: ``python bench/robot_build.py [--samples 2000] [--workers 2] [--json]``; ``--json`` prints one JSON object as
the last line. Talks only to 127.0.0.1.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from service import Service  # noqa: E402 - the service benchmark's process wrapper

TX60L = ROOT / "tests" / "data" / "staubli_tx60l"
PAPER_GRID = """[grids.paper]
x = [-1.0, 1.0, 0.1]
y = [-1.0, 1.0, 0.1]
z = [-0.6, 1.5, 0.1]
roll = ["-pi", "pi", "pi"]
pitch = ["-pi", "pi", "pi/4"]
yaw = ["-pi", "pi", "pi/4"]
"""
"""The paper's resolution (10 cm, pi/4, roll step pi as Fetch's paper grid) around the arm's 0.92 m reach: 537,600
poses (``robot init`` suggests a finer 7.5 cm grid for this 6-DOF arm, 5.6 M poses)."""


def _package(parent: Path, name: str, samples: int) -> Path:
    from reachgrasp.kinematics.robot_init import init_robot

    d = parent / name
    shutil.copytree(TX60L, d)
    (d / "staubli_tx60l.urdf").rename(d / f"{name}.urdf")
    init_robot(d, samples=samples)
    cfg = d / "robot.toml"
    text = cfg.read_text().replace('licence = "unknown"', 'licence = "Apache-2.0"')
    cfg.write_text(text[: text.index("[grids.paper]")] + PAPER_GRID)
    return d


def _tar(d: Path) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as t:
        t.add(d, arcname=d.name)
    return buf.getvalue()


def cli_build(pkg: Path, out: Path, cache: Path, workers: int) -> dict:
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", "from reachgrasp.cli import main; main()", "reachability", "build",
                        "--robot", str(pkg), "--grid", "paper", "--out", str(out), "--workers", str(workers),
                        "--cache-dir", str(cache), "--quiet", "--json"], capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(f"reachability build failed:\n{r.stderr[-3000:]}")
    info = json.loads(r.stdout.strip().splitlines()[-1])
    return {"wall_s": wall, "n_poses": info.get("n_poses"), "n_reachable": info.get("n_reachable")}


def service_build(pkg: Path, base: Path, workers: int) -> dict:
    svc = Service(base / "data", workers, redis=True)
    try:
        with httpx.Client(base_url=svc.url, timeout=600) as c:
            t = time.perf_counter()
            r = c.post("/v1/robots", files={"file": ("robot.tar.gz", _tar(pkg), "application/gzip")})
            upload = time.perf_counter() - t
            if r.status_code != 202:
                raise SystemExit(f"createRobot answered {r.status_code}: {r.text}")
            jid = r.json()["job"]["id"]
            while True:
                j = c.get(f"/v1/jobs/{jid}").json()
                if j["status"] in ("succeeded", "failed", "cancelled"):
                    break
                time.sleep(0.05)
            done = time.perf_counter() - t
            if j["status"] != "succeeded":
                raise SystemExit(f"build job {j['status']}: {j.get('error')}")
            got = c.get(f"/v1/robots/{pkg.name}")
            if got.status_code != 200:
                raise SystemExit(f"getRobot answered {got.status_code}: {got.text}")
            info = got.json()["reachability"]
            import redis

            rc = redis.Redis.from_url(svc.redis_url)
            by = {}
            for raw in rc.lrange(f"rg:robot-computed:{jid}", 0, -1):
                w = raw.decode().split(":", 1)[1]
                by[w] = by.get(w, 0) + 1
        return {"upload_s": upload, "build_s": j["finished_at"] - j["created_at"], "end_to_end_s": done,
                "n_poses": info["n_poses"], "n_reachable": info["reachable"], "chunks_per_worker": sorted(by.values())}
    finally:
        svc.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=2000, help="robot init's self-collision samples")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    base = Path(tempfile.mkdtemp(prefix="rg-bench-robot-"))
    try:
        pkg = _package(base / "pkgs", f"tx60l_bench_{os.getpid()}", a.samples)
        cli = cli_build(pkg, base / "cli.npz", base / "cli-cache", a.workers)
        svc = service_build(pkg, base, a.workers)
    finally:
        shutil.rmtree(base, ignore_errors=True)
    ratio = svc["end_to_end_s"] / cli["wall_s"]
    print(f"robot {pkg.name}: paper grid, {cli['n_poses']:,} poses ({cli['n_reachable']:,} reachable by the CLI, "
          f"{svc['n_reachable']:,} by the workers)")
    print(f"reachgrasp reachability build --workers {a.workers}: {cli['wall_s']:.1f} s (process start to exit)")
    print(f"createRobot + build job on {a.workers} Redis workers: upload {svc['upload_s']:.2f} s, build "
          f"{svc['build_s']:.1f} s, together {svc['end_to_end_s']:.1f} s; chunks per worker {svc['chunks_per_worker']}")
    print(f"ratio service / CLI: {ratio:.2f} (target <= 1.2)")
    if a.json:
        print(json.dumps({"n_poses": cli["n_poses"], "workers": a.workers, "cli_build_s": cli["wall_s"],
                          "service_upload_s": svc["upload_s"], "service_build_s": svc["build_s"],
                          "service_total_s": svc["end_to_end_s"], "ratio_x": ratio,
                          "cli_reachable": cli["n_reachable"], "service_reachable": svc["n_reachable"],
                          "chunks_per_worker": svc["chunks_per_worker"]}))


if __name__ == "__main__":
    main()
