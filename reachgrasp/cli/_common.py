"""What every CLI command shares: the one-line error exit, the planner list, and the progress bar drawn from the
core's ``on_progress`` callback."""

from __future__ import annotations

import sys
from typing import Any, Callable, NoReturn

import typer

__all__ = ["fail", "PLANNERS", "ENERGIES", "OPTION_OF_FIELD", "fail_for", "progress_bar", "read_list_file"]

PLANNERS = ("reachgrasp", "sa-ours", "sa-cp")
"""The planners of :func:`reachgrasp.plan` (the evaluation adds embedded variants)."""
ENERGIES = ("sa-ours", "sa-cp")
"""The energies :func:`reachgrasp.rank` scores with."""
OPTION_OF_FIELD = {
    "robot": "--robot",
    "object.mesh": "--mesh",
    "object.pose": "--object-pose",
    "object.collision_mesh": "--mesh",
    "obstacles": "--obstacles",
    "embedding": "--embedding",
    "sdf": "--sdf",
    "request.planner": "--planner",
    "request.steps": "--steps",
    "request.n_grasps": "--n-grasps",
    "request.candidates": "--candidates",
    "request.seed": "--seed",
    "request.pregrasp_distance": "--pregrasp-distance",
    "request.object_mass_kg": "--mass",
    "request.preshape": "--preshape",
    "planner": "--planner",
}


def fail(msg: str) -> NoReturn:
    """Print ``error: msg`` on stderr and exit with code 2."""
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code=2)


def fail_for(err: Any) -> NoReturn:
    """A :class:`~reachgrasp.errors.ReachgraspError` as a one-line error naming the CLI option it came from."""
    field = str(getattr(err, "field", ""))
    head = field.split("[")[0]
    opt = OPTION_OF_FIELD.get(field) or OPTION_OF_FIELD.get(head) or next(
        (o for f, o in OPTION_OF_FIELD.items() if field.startswith(f + ".")), field)  # fmt: skip
    detail = field[len(head):] if opt != field and field.startswith(head) and field != head else ""
    fail(f"{opt}{detail}: {getattr(err, 'reason', err)}" if opt else str(err))


def progress_bar(enabled: bool) -> tuple[Callable[[str, float], None] | None, Callable[[], None]]:
    """(on_progress callback drawing a tqdm bar per phase on stderr, close function)."""
    if not enabled:
        return None, lambda: None
    from tqdm import tqdm

    bars: dict[str, Any] = {}

    def on_progress(phase: str, fraction: float) -> None:
        bar = bars.get(phase)
        if bar is None:
            bar = bars[phase] = tqdm(total=1000, desc=phase, unit="‰", file=sys.stderr, leave=False,
                                     bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}<{remaining}")  # fmt: skip
        bar.update(max(0, int(round(fraction * 1000)) - bar.n))

    def close() -> None:
        for b in bars.values():
            b.close()

    return on_progress, close


def read_list_file(path: Any, option: str, key: str, non_empty: bool = False) -> list[Any]:
    """A JSON (or, by suffix, TOML) file holding a list or ``{key: [...]}`` -> the list; else a one-line error."""
    import json
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        fail(f"{option}: file not found: {path}")
    try:
        if path.suffix.lower() == ".toml":
            import tomllib

            data: Any = tomllib.loads(path.read_text())
        else:
            data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        fail(f"{option}: cannot parse {path} ({e})")
    items = data.get(key) if isinstance(data, dict) else data
    if not isinstance(items, list) or (non_empty and not items):
        fail(f"{option}: {path}: expected a {'non-empty ' if non_empty else ''}list or an object with a {key!r} list")
    return items
