"""Move evaluation run records to the content-based scene hash.

Records written before the scene hash depended on file contents carry a hash of the scene dict with the object
mesh's absolute path (so a moved checkout matched nothing and reran everything). For each record of ``runs.jsonl``
whose hash equals that older hash of the scene as it is now, with the mesh under one of the ``--old-root`` checkouts,
the hash is replaced by the current :attr:`reachgrasp.evaluation.scenes.SceneEntry.hash`; other records are kept
as they are (a scene changed since is still run again).

    python scripts/rehash_runs.py --scenes scenes/fetch_tuning.toml --out results/fetch_tuning --old-root /work/main
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Optional

import typer

from reachgrasp.evaluation.scenes import SceneEntry, load_scene_file


def path_based_hash(entry: SceneEntry, root: Path, checkout: Path) -> str:
    """The earlier scene hash: the scene dict plus the mesh's absolute path, as if the checkout were at ``root``."""
    d = dict(entry.data)
    mesh = entry.mesh_path
    try:
        mesh = root / mesh.relative_to(checkout)
    except ValueError:
        pass
    d["_mesh"] = str(mesh)
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:12]


def main(
    scenes: Path = typer.Option(..., "--scenes", help="The scene file the records were run on."),
    out: Path = typer.Option(..., "--out", help="The evaluation directory holding runs.jsonl."),
    old_root: list[Path] = typer.Option(..., "--old-root", help="Checkout(s) the records were written in."),
    sdf: Optional[Path] = typer.Option(None, "--sdf", help="The --sdf the records were run with, if any."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Only count."),
) -> None:
    import dataclasses

    checkout = Path(__file__).resolve().parents[1]
    specs = load_scene_file(scenes)
    if sdf is not None:
        specs = [dataclasses.replace(s, data={**s.data, "sdf": str(sdf.resolve())}) for s in specs]
    by_name = {s.name: s for s in specs}
    old = {(s.name, path_based_hash(s, r.resolve(), checkout)): s.hash for s in specs for r in old_root}
    path = out / "runs.jsonl"
    lines = path.read_text().splitlines()
    moved = kept = current = 0
    new_lines = []
    for line in lines:
        try:
            rec = json.loads(line)
        except ValueError:
            new_lines.append(line)
            continue
        key = (rec.get("scene"), rec.get("scene_hash"))
        if rec.get("scene") in by_name and rec.get("scene_hash") == by_name[rec["scene"]].hash:
            current += 1
        elif key in old:
            rec["scene_hash"] = old[key]
            line = json.dumps(rec, allow_nan=False)
            moved += 1
        else:
            kept += 1
        new_lines.append(line)
    if not dry_run and moved:
        path.write_text("\n".join(new_lines) + "\n")
    typer.echo(f"{path}: {moved} records moved to the content hash, {current} already current, {kept} left as they are")


if __name__ == "__main__":
    typer.run(main)
