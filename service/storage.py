"""Content-addressed files under the data directory, each written atomically (temp file + ``os.replace``).

Layout (``root`` = the ``data_dir`` setting)::

    meshes/<mesh_id>.<ext>     uploaded bytes            user data
    meshes/<mesh_id>.json      mesh metadata              user data
    scenes/<scene_id>.json     SceneSpec (canonical hash)  user data
    jobs/<job_id>.json         job record                 user data
    results/<job_id>.json      PlanResult                 user data
    idempotency/<sha256>.json  Idempotency-Key -> job     user data
    robots/<name>/             robot packages added over HTTP (their space in reachability/paper.npz)
    robot-builds/<name>.json   the robot's latest build job user data
    cache/reachability/chunks/ finished reachability chunks (resumable robot builds): cache
    tmp/                       archives being unpacked and checked (removed after each upload)
    cache/sdf/<key>.bin        ReachabilitySDF.to_bytes() cache: rebuilt from the scene on a miss
    cache/objects/<id>.json    'prepared' marker          cache: the mesh's distance field is built
    run/<job_id>/              progress.json, stop        live state shared with the runner processes
    run/warm/<pid>.json        a runner is warm           live state (cleared at start)

Deleting ``cache/`` loses nothing a client gave us. Ids are validated (hex / job-id charset) before they touch a
path, so no request can name a file outside the directory.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any, Iterator

from workers.datadir import HEX64, JOB_ID, atomic_write, read_json as _read_json

__all__ = ["Storage", "atomic_write", "HEX64", "JOB_ID"]

NAME = re.compile(r"^[a-z0-9_-]{1,64}$")
MESH_EXTS = ("stl", "obj", "ply", "glb")


class Storage:
    """The data directory. Safe to share between the API process and the runner processes (atomic writes)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        for sub in ("meshes", "scenes", "jobs", "results", "idempotency", "cache/sdf", "cache/objects", "run"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)

    # -- health -----------------------------------------------------------------------------------------------
    def writable(self) -> bool:
        try:
            atomic_write(self.root / "run" / ".probe", b"ok")
            return True
        except OSError:
            return False

    # -- meshes -----------------------------------------------------------------------------------------------
    def mesh_path(self, mesh_id: str) -> Path | None:
        meta = self.mesh_meta(mesh_id)
        return None if meta is None else self.root / "meshes" / f"{mesh_id}.{meta['format']}"

    def mesh_meta(self, mesh_id: str) -> dict[str, Any] | None:
        if not HEX64.match(mesh_id):
            return None
        return _read_json(self.root / "meshes" / f"{mesh_id}.json")

    def mesh_bytes(self, mesh_id: str) -> bytes | None:
        p = self.mesh_path(mesh_id)
        return None if p is None else p.read_bytes()

    def put_mesh(self, mesh_id: str, data: bytes, meta: dict[str, Any]) -> None:
        """Bytes first, metadata last: a mesh exists once its metadata does."""
        assert HEX64.match(mesh_id) and meta["format"] in MESH_EXTS
        atomic_write(self.root / "meshes" / f"{mesh_id}.{meta['format']}", data)
        atomic_write(self.root / "meshes" / f"{mesh_id}.json", json.dumps(meta).encode())

    # -- scenes -----------------------------------------------------------------------------------------------
    def scene(self, scene_id: str) -> dict[str, Any] | None:
        return _read_json(self.root / "scenes" / f"{scene_id}.json") if HEX64.match(scene_id) else None

    def put_scene(self, scene_id: str, spec_json: dict[str, Any]) -> bool:
        """Store a scene; True if it was new."""
        assert HEX64.match(scene_id)
        p = self.root / "scenes" / f"{scene_id}.json"
        if p.exists():
            return False
        atomic_write(p, json.dumps(spec_json).encode())
        return True

    # -- jobs and results -------------------------------------------------------------------------------------
    def put_job(self, job_id: str, record: dict[str, Any]) -> None:
        assert JOB_ID.match(job_id)
        atomic_write(self.root / "jobs" / f"{job_id}.json", json.dumps(record).encode())

    def job(self, job_id: str) -> dict[str, Any] | None:
        return _read_json(self.root / "jobs" / f"{job_id}.json") if JOB_ID.match(job_id) else None

    def jobs(self) -> Iterator[dict[str, Any]]:
        for p in sorted((self.root / "jobs").glob("j*.json")):
            d = _read_json(p)
            if d is not None:
                yield d

    def put_result(self, job_id: str, result_json: str) -> None:
        assert JOB_ID.match(job_id)
        atomic_write(self.root / "results" / f"{job_id}.json", result_json.encode())

    def result(self, job_id: str) -> dict[str, Any] | None:
        return _read_json(self.root / "results" / f"{job_id}.json") if JOB_ID.match(job_id) else None

    # -- idempotency ------------------------------------------------------------------------------------------
    def idempotency(self, key_hash: str) -> dict[str, Any] | None:
        return _read_json(self.root / "idempotency" / f"{key_hash}.json") if HEX64.match(key_hash) else None

    def put_idempotency(self, key_hash: str, entry: dict[str, Any]) -> None:
        assert HEX64.match(key_hash)
        atomic_write(self.root / "idempotency" / f"{key_hash}.json", json.dumps(entry).encode())

    # -- cache ------------------------------------------------------------------------------------------------
    def robot_build(self, name: str) -> str | None:
        """The id of the latest job building robot ``name``'s space, if it was added over HTTP."""
        d = _read_json(self.root / "robot-builds" / f"{name}.json") if NAME.match(name) else None
        return None if d is None else str(d["job_id"])

    def put_robot_build(self, name: str, job_id: str) -> None:
        assert NAME.match(name) and JOB_ID.match(job_id)
        atomic_write(self.root / "robot-builds" / f"{name}.json", json.dumps({"job_id": job_id}).encode())

    def sdf_path(self, key: str) -> Path:
        assert HEX64.match(key), key
        return self.root / "cache" / "sdf" / f"{key}.bin"

    def has_sdf(self, key: str) -> bool:
        return HEX64.match(key) is not None and self.sdf_path(key).is_file()

    def object_field_path(self, mesh_id: str) -> Path:
        assert HEX64.match(mesh_id)
        return self.root / "cache" / "objects" / f"{mesh_id}.json"

    # -- live job state ---------------------------------------------------------------------------------------
    def run_dir(self, job_id: str) -> Path:
        assert JOB_ID.match(job_id)
        return self.root / "run" / job_id

    def progress(self, job_id: str) -> dict[str, Any] | None:
        try:
            return _read_json(self.run_dir(job_id) / "progress.json")
        except ValueError:  # a torn read cannot happen (atomic rename), but never fail a status request on it
            return None

    def put_progress(self, job_id: str, data: dict[str, Any]) -> None:
        atomic_write(self.run_dir(job_id) / "progress.json", json.dumps(data).encode())

    def request_stop(self, job_id: str, reason: str = "cancel") -> None:
        """Ask the runner to stop the job: ``cancel`` (the client's) or ``shutdown`` (the server's, re-run later)."""
        atomic_write(self.run_dir(job_id) / "stop", reason.encode())

    def stop_requested(self, job_id: str) -> bool:
        return (self.run_dir(job_id) / "stop").exists()

    def stop_reason(self, job_id: str) -> str | None:
        try:
            return (self.run_dir(job_id) / "stop").read_text() or "cancel"
        except FileNotFoundError:
            return None

    def mark_warm(self, pid: int, info: dict[str, Any]) -> None:
        """A runner process finished warming up (read by ``/readyz``)."""
        atomic_write(self.root / "run" / "warm" / f"{int(pid)}.json", json.dumps(info).encode())

    def warm_pids(self) -> list[int]:
        return sorted(int(p.stem) for p in (self.root / "run" / "warm").glob("*.json") if p.stem.isdigit())

    def clear_warm(self, pids: list[int] | None = None) -> None:
        for p in (self.root / "run" / "warm").glob("*.json"):
            if pids is None or (p.stem.isdigit() and int(p.stem) in pids):
                p.unlink(missing_ok=True)

    def clear_run(self, job_id: str) -> None:
        d = self.run_dir(job_id)
        for name in ("progress.json", "stop"):
            try:
                (d / name).unlink()
            except FileNotFoundError:
                pass
        try:
            d.rmdir()
        except OSError:
            pass
