"""What every CLI command shares: the one-line error exit, the planner list, and the progress bar drawn from the
core's ``on_progress`` callback."""

from __future__ import annotations

import sys
from typing import Any, Callable, NoReturn

import typer

__all__ = ["fail", "PLANNERS", "OPTION_OF_FIELD", "fail_for", "progress_bar"]

PLANNERS = ("sa-ours", "sa-cp")
"""The planners of :func:`reachgrasp.plan` (the evaluation adds embedded variants)."""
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
