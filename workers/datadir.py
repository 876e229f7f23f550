"""The data directory as the workers see it: the layout the API writes (``service.storage`` documents it).

Workers read meshes and write job records, results and the prepared-mesh markers; every write is atomic
(temporary file + ``os.replace``), so the API and workers on several hosts can share one volume. Ids are checked
against their charset before they touch a path.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any

__all__ = ["DataDir", "atomic_write", "read_json", "HEX64", "JOB_ID"]

HEX64 = re.compile(r"^[0-9a-f]{64}$")
JOB_ID = re.compile(r"^j[0-9a-f]{16}[0-9a-f]{8}$")


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so readers see the old file or the whole new one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def read_json(path: Path) -> Any | None:
    """The JSON document at ``path``, or None when it is missing or not JSON (a torn or foreign file)."""
    try:
        return json.loads(path.read_bytes())
    except (FileNotFoundError, ValueError):
        return None


class DataDir:
    """``root`` = the API's ``data_dir``."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    @property
    def core_cache(self) -> Path:
        """The default of the core's disk cache (object distance fields) for workers: ``cache/core``, on the
        volume every host shares (``$REACHGRASP_CACHE`` overrides it)."""
        return self.root / "cache" / "core"

    def mesh_meta(self, mesh_id: str) -> dict[str, Any] | None:
        return read_json(self.root / "meshes" / f"{mesh_id}.json") if HEX64.match(mesh_id) else None

    def mesh_bytes(self, mesh_id: str) -> bytes | None:
        meta = self.mesh_meta(mesh_id)
        if meta is None:
            return None
        return (self.root / "meshes" / f"{mesh_id}.{meta['format']}").read_bytes()

    def _prepared_marker(self, mesh_id: str) -> Path:
        assert HEX64.match(mesh_id)
        return self.root / "cache" / "objects" / f"{mesh_id}.json"

    def is_prepared(self, mesh_id: str) -> bool:
        return self._prepared_marker(mesh_id).is_file()

    def mark_prepared(self, mesh_id: str, seconds: float) -> None:
        """The API reports a mesh ``prepared`` once ``cache/objects/<id>.json`` exists."""
        p = self._prepared_marker(mesh_id)
        if not p.is_file():
            atomic_write(p, json.dumps({"seconds": seconds}).encode())

    def put_job(self, record: dict[str, Any]) -> None:
        assert JOB_ID.match(record["id"])
        atomic_write(self.root / "jobs" / f"{record['id']}.json", json.dumps(record).encode())

    def put_result(self, job_id: str, result_json: str) -> None:
        assert JOB_ID.match(job_id)
        atomic_write(self.root / "results" / f"{job_id}.json", result_json.encode())

    def result(self, job_id: str) -> dict[str, Any] | None:
        return read_json(self.root / "results" / f"{job_id}.json") if JOB_ID.match(job_id) else None
