"""CLI command: ``reachgrasp eval`` -- the paper's simulated experiments over a scene file (issue 5).

Runs scenes x planners x steps x seeds (parallel with ``--workers``, resumable through ``<out>/runs.jsonl``), then
writes ``runs.csv``, ``summary.json``, ``summary.md`` and PNG plots in ``--out``. ``--label-feasibility`` instead runs
the exhaustive search of :mod:`reachgrasp.evaluation.feasibility` (default: every planner, 40K steps, seeds 0-4,
stopping at the first IK-verified force-closure grasp) into ``<out>/feasibility.json``; the report then gives the
issue targets over the feasible scenes and lists the infeasible ones. ``--compare-with`` sets another evaluation
directory's summary beside this one (tuning vs report set). Bad input prints one line on
stderr naming the option and exits with code 2.
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import sys
from pathlib import Path
from typing import Any, NoReturn, Optional

import typer

from reachgrasp.cli._common import fail as _fail

QUICK_STEPS = (500, 1000)
QUICK_SCENES = 2
FULL_STEPS = (1000, 2000, 5000, 10000, 20000, 40000)




def _int_list(value: str, option: str, minimum: int) -> list[int]:
    out: list[int] = []
    for part in value.replace(" ", "").split(","):
        if not part:
            continue
        try:
            v = int(float(part[:-1]) * 1000) if part.lower().endswith("k") else int(part)
        except ValueError:
            _fail(f"{option}: expected comma-separated integers, got {part!r}")
        if v < minimum:
            _fail(f"{option}: values must be >= {minimum}, got {v}")
        if v not in out:
            out.append(v)
    if not out:
        _fail(f"{option}: empty list")
    return out


def machine_description(workers: int) -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()} cores ({cpu}), {platform.system()} {platform.release()}, Python {platform.python_version()}, {workers} worker(s)"


_RUN_FIELDS = {"planner", "steps", "n_grasps", "seed", "object_mass_kg"}
"""PlanRequest fields the evaluation sets itself."""


def _plan_options(items: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings -> PlanRequest fields (values read as JSON, else as strings), validated."""
    from pydantic import ValidationError

    from reachgrasp.models import PlanRequest

    out: dict[str, Any] = {}
    for it in items:
        key, sep, raw = it.partition("=")
        key = key.strip()
        if not sep or not key:
            _fail(f"--plan-option: expected KEY=VALUE, got {it!r}")
        if key in _RUN_FIELDS:
            _fail(f"--plan-option: {key!r} is set by the evaluation itself")
        if key not in PlanRequest.model_fields:
            _fail(f"--plan-option: unknown PlanRequest field {key!r}")
        try:
            out[key] = json.loads(raw)
        except ValueError:
            out[key] = raw
    try:
        PlanRequest(**out)
    except ValidationError as e:
        err = e.errors()[0]
        _fail(f"--plan-option: {'.'.join(map(str, err['loc']))}: {err['msg']}")
    return out


def eval_command(
    robot: str = typer.Option(..., "--robot", help="Robot name (robots/<name>) or config path, e.g. fetch."),
    scenes: Path = typer.Option(..., "--scenes", help="Scene file (.toml / .json): a list of scenes, e.g. scenes/fetch.toml."),
    out: Path = typer.Option(..., "--out", help="Output directory (runs.jsonl, runs.csv, summary.json/.md, PNGs)."),
    planners: Optional[str] = typer.Option(None, "--planners", help="Comma-separated: sa-cp, sa-ours, sa-ours-embedded, sa-ours-hand, sa-ours-arm, reachgrasp, reachgrasp-embedded (default: sa-cp, sa-ours, sa-ours-embedded, reachgrasp)."),
    steps: Optional[str] = typer.Option(None, "--steps", help="Comma-separated annealing step counts (default 1000,2000,5000,10000,20000,40000; --quick 500,1000)."),
    seeds: Optional[str] = typer.Option(None, "--seeds", help="Comma-separated seeds (default 0,1,2; --quick 0)."),
    sdf: Optional[Path] = typer.Option(None, "--sdf", help="Reachability SDF .npz for every scene instead of each scene's own 'sdf' (e.g. one built on the dense grid); use its own --out."),
    only: Optional[str] = typer.Option(None, "--only", help="Comma-separated scene names or glob patterns to run (default: all)."),
    workers: int = typer.Option(1, "--workers", help="Parallel worker processes (each loads the robot once)."),
    quick: bool = typer.Option(False, "--quick", help=f"Smoke run: {QUICK_SCENES} scenes (one far, one near), steps {','.join(map(str, QUICK_STEPS))}, seed 0."),
    report_steps: Optional[int] = typer.Option(None, "--report-steps", help="Step count of the headline table (default: the largest every planner ran)."),
    max_attempts: Optional[int] = typer.Option(None, "--max-attempts", help="Motion-planning attempts per run before giving up (default: all returned grasps)."),
    motion_time: float = typer.Option(3.0, "--motion-time", help="RRT-Connect time limit per attempt (s; at 1 s about 1 in 10 feasible motions timed out)."),
    no_lift: bool = typer.Option(False, "--no-lift", help="Skip the MuJoCo lift test."),
    no_cross_check: bool = typer.Option(False, "--no-cross-check", help="Skip the TRAC-IK check of every returned grasp."),
    plan_option: Optional[list[str]] = typer.Option(None, "--plan-option", help="KEY=VALUE: a PlanRequest field every plan() gets, e.g. antipodal_rescue=false (repeatable; recorded in every run; use its own --out)."),
    plan_with_mass: bool = typer.Option(False, "--plan-with-mass", help="Give plan() the object's mass (object_mass_kg, the YCB mass the lift uses; use its own --out)."),
    label_feasibility: bool = typer.Option(False, "--label-feasibility", help="Label the scenes feasible / infeasible by an exhaustive search into <out>/feasibility.json (defaults then: every planner, --steps 40000, --seeds 0,1,2,3,4) instead of running the matrix."),
    label_quick_steps: int = typer.Option(10000, "--label-quick-steps", help="With --label-feasibility: steps of the cheap first pass (every planner at the first seed; 0: none, straight to --steps)."),
    search_infeasible: bool = typer.Option(False, "--search-infeasible", help="With --label-feasibility: search the scenes labelled infeasible again with these settings (e.g. more seeds); a witness makes them feasible."),
    feasibility: Optional[Path] = typer.Option(None, "--feasibility", help="Feasibility labels for the report (default: <out>/feasibility.json when present)."),
    compare_with: Optional[Path] = typer.Option(None, "--compare-with", help="Another evaluation directory (its summary.json) to compare with, e.g. the tuning set's beside the report set's."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON on stdout."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Progress bar with ETA on stderr."),
) -> None:
    """Reproduce the paper's experiments: percent reachable grasps, plan attempts and lift success per planner."""
    import fnmatch

    from reachgrasp.evaluation.harness import DEFAULT_PLANNERS, PLANNERS, EvalSettings, read_records, run_matrix
    from reachgrasp.evaluation.scenes import SceneFileError, load_scene_file
    from reachgrasp.kinematics.robot import find_robot_config

    try:
        find_robot_config(robot)
    except (FileNotFoundError, ValueError) as e:
        _fail(f"--robot: {e}")
    robot_name = Path(robot).stem if robot.endswith(".toml") else robot
    if workers < 1:
        _fail(f"--workers: must be >= 1, got {workers}")
    if motion_time <= 0:
        _fail(f"--motion-time: must be > 0, got {motion_time}")
    if max_attempts is not None and max_attempts < 1:
        _fail(f"--max-attempts: must be >= 1, got {max_attempts}")
    if report_steps is not None and report_steps < 0:
        _fail(f"--report-steps: must be >= 0, got {report_steps}")
    from reachgrasp.evaluation.feasibility import LABEL_PLANNERS, LabelSettings, label_scenes, read_labels

    plist = [p.strip() for p in (planners or ",".join(LABEL_PLANNERS if label_feasibility else DEFAULT_PLANNERS)).split(",") if p.strip()]
    for p in plist:
        if p not in PLANNERS:
            _fail(f"--planners: unknown planner {p!r}; choose from {list(PLANNERS)}")
    if not plist:
        _fail("--planners: empty list")
    plist = list(dict.fromkeys(plist))
    label_defaults = LabelSettings()
    slist = _int_list(steps, "--steps", 0) if steps is not None else (
        [label_defaults.steps] if label_feasibility else list(QUICK_STEPS if quick else FULL_STEPS))
    dlist = _int_list(seeds, "--seeds", 0) if seeds is not None else (
        list(label_defaults.seeds) if label_feasibility else ([0] if quick else [0, 1, 2]))
    if label_feasibility and len(slist) != 1:
        _fail(f"--steps: --label-feasibility takes one step count, got {slist}")
    if label_quick_steps < 0:
        _fail(f"--label-quick-steps: must be >= 0, got {label_quick_steps}")
    if feasibility is not None and not feasibility.is_file():
        _fail(f"--feasibility: file not found: {feasibility}")
    other = None
    if compare_with is not None:
        try:
            other = json.loads((compare_with / "summary.json").read_text())
        except (OSError, ValueError) as e:
            _fail(f"--compare-with: cannot read {compare_with / 'summary.json'} ({e})")
    if quick and seeds is None:
        dlist = dlist[:1]
    if out.exists() and not out.is_dir():
        _fail(f"--out: not a directory: {out}")
    try:
        specs = load_scene_file(scenes, robot=robot_name)
    except SceneFileError as e:
        _fail(f"--scenes: {e}")
    if sdf is not None:
        if not sdf.is_file():
            _fail(f"--sdf: file not found: {sdf}")
        import dataclasses

        specs = [dataclasses.replace(s, data={**s.data, "sdf": str(sdf.resolve())}, spec=s.spec.model_copy(update={"sdf": str(sdf.resolve())})) for s in specs]
    if only:
        pats = [s.strip() for s in only.split(",") if s.strip()]
        specs = [s for s in specs if any(fnmatch.fnmatchcase(s.name, p) for p in pats)]
        if not specs:
            _fail(f"--only: no scene matches {only!r}")
    if quick:
        far = [s for s in specs if s.kind == "far"][:1]
        near = [s for s in specs if s.kind == "near"][:1]
        picked = far + near
        specs = picked if len(picked) == QUICK_SCENES else specs[:QUICK_SCENES]
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        _fail(f"--out: cannot create {out} ({e.strerror})")
    options = _plan_options(plan_option or [])
    settings = EvalSettings(max_attempts=max_attempts, motion_time_limit=motion_time, lift=not no_lift,
                            cross_check=not no_cross_check, plan_options=options, plan_with_mass=plan_with_mass)  # fmt: skip
    argv = sys.argv[1:] if Path(sys.argv[0]).name == "reachgrasp" and sys.argv[1:2] == ["eval"] else None
    command = "reachgrasp " + " ".join(shlex.quote(a) for a in argv) if argv else None
    if label_feasibility:
        ls = LabelSettings(steps=slist[0], seeds=tuple(dlist), planners=tuple(plist),
                           quick_steps=label_quick_steps or None)  # fmt: skip
        lst = label_scenes(specs, robot_name, out, ls, workers=workers, command=command, progress=progress,
                           search_infeasible=search_infeasible)  # fmt: skip
        if as_json:
            typer.echo(json.dumps(lst))
        else:
            per = "–" if lst["seconds_per_scene"] is None else f"{lst['seconds_per_scene']:.0f}"
            over = f", {lst['overturned']} infeasible ones turned feasible by a recorded run" if lst.get("overturned") else ""
            typer.echo(f"{lst['ran']} scenes labelled ({lst['skipped']} already in {out / 'feasibility.json'}{over}) in "
                       f"{lst['seconds']:.0f} s ({per} s per scene): {lst['feasible']} feasible, {lst['infeasible']} "
                       f"infeasible, {lst['undecided']} undecided")  # fmt: skip
        return
    stats = run_matrix(specs, robot_name, plist, slist, dlist, out, workers=workers, settings=settings, progress=progress)
    # Report on every record in runs.jsonl for these scenes (as they are now): earlier invocations into the same
    # --out (other planners, steps or seeds) add to the summary; stale records of changed scenes do not.
    from reachgrasp.evaluation.report import write_outputs

    current = {s.name: s.hash for s in specs}
    recs = [r for r in read_records(out).values() if current.get(r.get("scene")) == r.get("scene_hash")]
    machine = machine_description(workers)
    log = out / "commands.log"
    if command and stats["ran"]:
        with open(log, "a") as f:
            f.write(f"{command}  # {stats['ran']} runs, {stats['seconds']:.0f} s, {machine}\n")
    commands = [c for c in log.read_text().splitlines() if c.strip()] if log.is_file() else ([command] if command else [])
    labels = read_labels(feasibility if feasibility is not None else out, specs)
    names = (out.name or str(out), compare_with.name if compare_with is not None else "other")
    summary = write_outputs(recs, out, robot_name, report_steps, command=commands or None, machine=machine,
                            feasibility=labels, compare_with=other, compare_names=names)  # fmt: skip
    summary["run_stats"] = stats
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        typer.echo(f"{stats['ran']} runs done ({stats['skipped']} already in {out / 'runs.jsonl'}, {stats['errors']} errors) "
                   f"in {stats['seconds']:.1f} s; wrote runs.csv, summary.json, summary.md and plots to {out}")  # fmt: skip
        for p, h in summary["headline"].items():
            if h:
                typer.echo(f"  {p:18s} reachable {h['reachable_pct']:5.1f} %  attempts {_num(h['plan_attempts'])}  "
                           f"lift {_num(h['lift_success'])}  plan {h['plan_seconds']:.2f} s")  # fmt: skip


def _num(v: Any) -> str:
    return "  –  " if v is None else f"{v:5.2f}"


def register(app: typer.Typer) -> None:
    """Add ``eval`` to the root app."""
    app.command("eval")(eval_command)
