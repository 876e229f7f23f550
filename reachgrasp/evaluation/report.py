"""Aggregate evaluation run records into the paper's numbers: CSV of every run, summary JSON, markdown, PNG plots.

Metrics per (planner, steps), over the runs (scenes x seeds) present:

* ``reachable_pct``: mean over runs of the reachable fraction of the returned grasps, in percent (paper Fig. 5);
* ``plan_attempts``: mean ``attempts`` over the runs where some grasp got a motion plan (paper Sec. V-B), with
  ``plan_success`` = the fraction of runs where one did (the rest are not in the mean; ``plan_attempts_penalised``
  counts them as ``attempts_tried + 1``);
* ``lift_success``: fraction of lifted objects among the runs with a valid grasp (the first valid grasp is lifted);
* ``useful``: fraction of all runs whose first valid grasp exists and lifts;
* ``plan_seconds``: mean planning time.

The headline table uses one step count (``report_steps``; default: the largest step count every planner was run
at). The crowded-scene table (paper Tables II/III) compares SA-Ours at 10K steps with SA-C&P at 10K and 40K over
the scenes and seeds run at those counts; a trial succeeds when its first valid grasp lifts the object.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

__all__ = ["PAPER", "TARGETS", "aggregate", "write_outputs", "CSV_FIELDS", "PLOTS"]

PAPER: dict[str, dict[str, dict[str, float]]] = {
    # Sec. V-B, Fig. 5 caption and text; SA-Ours plan attempts / lift are reported once (SDF variant not stated).
    "fetch": {
        "reachable_pct": {"sa-cp": 48.2, "sa-ours": 84.3, "sa-ours-embedded": 95.7},
        "plan_attempts": {"sa-cp": 2.75, "sa-ours": 1.10},
        "lift_success": {"sa-cp": 0.95, "sa-ours": 0.93},
        # Table II (real robot, crowded scene, 3 trials)
        "crowded": {"sa-ours@10000": 1.0, "sa-cp@10000": 0.333, "sa-cp@40000": 0.666},
        "crowded_seconds": {"sa-ours@10000": 8.706, "sa-cp@10000": 8.360, "sa-cp@40000": 32.31},
    },
    "staubli_barrett": {
        "reachable_pct": {"sa-cp": 18.8, "sa-ours": 50.2, "sa-ours-embedded": 86.1},
        "plan_attempts": {"sa-cp": 6.2, "sa-ours": 1.27},
        "lift_success": {"sa-cp": 0.75, "sa-ours": 0.95},
        # Table III (real robot, crowded scene, 5 trials)
        "crowded": {"sa-ours@10000": 1.0, "sa-cp@10000": 0.40, "sa-cp@40000": 0.60},
        "crowded_seconds": {"sa-ours@10000": 11.36, "sa-cp@10000": 9.53, "sa-cp@40000": 31.98},
    },
}
TARGETS: dict[str, dict[str, tuple[str, float]]] = {
    # Issue 5 targets for SA-Ours with embedded obstacles.
    "fetch": {"reachable_pct": (">=", 97.0), "plan_attempts": ("<=", 1.05), "lift_success": (">=", 0.95)},
    "staubli_barrett": {"reachable_pct": (">=", 92.0), "plan_attempts": ("<=", 1.15), "lift_success": (">=", 0.95)},
}
PLANNER_LABELS = {
    "sa-cp": "SA-C&P",
    "sa-ours": "SA-Ours",
    "sa-ours-embedded": "SA-Ours embedded (paper)",
    "sa-ours-hand": "SA-Ours embedded (hand-aware)",
    "sa-ours-arm": "SA-Ours embedded (arm-aware)",
    "reachgrasp": "reachgrasp (IK-verified)",
}
PLANNER_COLOURS = {"sa-cp": "tab:red", "sa-ours": "tab:blue", "sa-ours-embedded": "tab:green",
                   "sa-ours-hand": "tab:purple", "sa-ours-arm": "tab:orange", "reachgrasp": "black"}  # fmt: skip
PLANNER_ORDER = ("sa-cp", "sa-ours", "sa-ours-embedded", "sa-ours-hand", "sa-ours-arm", "reachgrasp")
CROWDED = (("sa-ours", 10000), ("sa-ours-embedded", 10000), ("sa-cp", 10000), ("sa-cp", 40000))
"""Rows of the crowded-scene table; an SA-Ours row is shown beside the paper's SA-Ours figure."""
CSV_FIELDS = (
    "scene", "scene_index", "kind", "object", "robot", "planner", "steps", "seed", "n_grasps", "n_reachable",
    "reachable_fraction", "sdf_reachable", "force_closure", "mean_epsilon", "attempts", "attempts_tried",
    "attempts_cap", "plan_found", "first_valid_rank", "motion_failures", "lift_success", "lift_rise_m", "mass_kg",
    "plan_seconds", "embed_seconds", "ik_seconds", "motion_seconds", "lift_seconds", "total_seconds",
    "dropped_in_collision", "ik_reasons", "error", "scene_hash",
)  # fmt: skip
PLOTS = ("reachable_vs_steps.png", "plan_attempts.png", "lift_success.png", "planning_time.png")


def _mean(xs: Iterable[Any]) -> float | None:
    v = [float(x) for x in xs if x is not None]
    return float(np.mean(v)) if v else None


def _sem(xs: Iterable[Any]) -> float | None:
    v = [float(x) for x in xs if x is not None]
    return float(np.std(v, ddof=1) / math.sqrt(len(v))) if len(v) > 1 else None


def _ordered(planners: Iterable[str]) -> list[str]:
    ps = set(planners)
    return [p for p in PLANNER_ORDER if p in ps] + sorted(ps - set(PLANNER_ORDER))


def cell_metrics(recs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Metrics of one group of runs (module docstring)."""
    found = [r for r in recs if r.get("plan_found")]
    lifted = [r["lift_success"] for r in found if r.get("lift_success") is not None]
    pen = [r["attempts"] if r.get("plan_found") else (r.get("attempts_tried") or 0) + 1 for r in recs]
    return {
        "runs": len(recs),
        "scenes": len({r["scene"] for r in recs}),
        "seeds": sorted({int(r["seed"]) for r in recs}),
        "reachable_pct": None if not recs else 100.0 * _mean(r.get("reachable_fraction", 0.0) for r in recs),  # type: ignore[operator]
        "reachable_pct_sem": None if len(recs) < 2 else 100.0 * _sem(r.get("reachable_fraction", 0.0) for r in recs),  # type: ignore[operator]
        "sdf_reachable_pct": (lambda m: None if m is None else 100.0 * m)(_mean(r.get("sdf_reachable") for r in recs)),
        "plan_attempts": _mean(r["attempts"] for r in found),
        "plan_attempts_penalised": _mean(pen),
        "plan_success": len(found) / len(recs) if recs else None,
        "lift_success": _mean(lifted),
        "lift_trials": len(lifted),
        "useful": (sum(bool(r.get("lift_success")) for r in found) / len(recs)) if recs else None,
        "plan_seconds": _mean(r.get("plan_seconds") for r in recs),
        "embed_seconds": _mean(r.get("embed_seconds") for r in recs),
        "ik_seconds": _mean(r.get("ik_seconds") for r in recs),
        "motion_seconds": _mean(r.get("motion_seconds") for r in recs),
        "lift_seconds": _mean(r.get("lift_seconds") for r in recs),
        "n_grasps": _mean(r.get("n_grasps") for r in recs),
    }


def aggregate(records: Iterable[dict[str, Any]], robot: str, report_steps: int | None = None) -> dict[str, Any]:
    """Summary dict (JSON-friendly) of run records; runs with an ``error`` are counted but not aggregated."""
    all_recs = list(records)
    recs = [r for r in all_recs if r.get("error") is None]
    errors = [r for r in all_recs if r.get("error") is not None]
    planners = _ordered({r["planner"] for r in recs})
    steps_of = {p: sorted({int(r["steps"]) for r in recs if r["planner"] == p}) for p in planners}
    by: dict[str, dict[str, Any]] = {}
    for p in planners:
        by[p] = {}
        for n in steps_of[p]:
            by[p][str(n)] = cell_metrics([r for r in recs if r["planner"] == p and int(r["steps"]) == n])
    common = set.intersection(*(set(v) for v in steps_of.values())) if steps_of else set()
    if report_steps is None:
        report_steps = max(common) if common else None
    headline = {p: by[p].get(str(report_steps)) for p in planners} if report_steps is not None else {}
    by_kind: dict[str, dict[str, Any]] = {}
    if report_steps is not None:
        for kind in sorted({r.get("kind", "") for r in recs}):
            by_kind[kind or "-"] = {
                p: cell_metrics([r for r in recs if r["planner"] == p and int(r["steps"]) == report_steps and r.get("kind", "") == kind])
                for p in planners
            }
    crowded: dict[str, Any] = {}
    for p, n in CROWDED:
        g = [r for r in recs if r["planner"] == p and int(r["steps"]) == n]
        crowded[f"{p}@{n}"] = None if not g else {
            "trials": len(g),
            "success_rate": sum(bool(r.get("plan_found")) and bool(r.get("lift_success")) for r in g) / len(g),
            "reachable_grasp_rate": sum(r.get("n_reachable", 0) > 0 for r in g) / len(g),
            "plan_seconds": _mean(r.get("plan_seconds") for r in g),
            "seeds": sorted({int(r["seed"]) for r in g}),
            "scenes": len({r["scene"] for r in g}),
        }  # fmt: skip
    targets = {}
    emb = headline.get("sa-ours-embedded")
    for metric, (op, thr) in TARGETS.get(robot, {}).items():
        v = None if emb is None else emb.get(metric)
        targets[metric] = {"target": f"{op} {thr}", "value": v,
                           "met": None if v is None else (v >= thr if op == ">=" else v <= thr)}  # fmt: skip
    return {
        "robot": robot,
        "runs": len(all_recs),
        "errors": len(errors),
        "error_examples": sorted({str(r["error"]) for r in errors})[:5],
        "scenes": len({r["scene"] for r in recs}),
        "planners": planners,
        "steps": {p: steps_of[p] for p in planners},
        "report_steps": report_steps,
        "by_planner_steps": by,
        "headline": headline,
        "by_kind": by_kind,
        "crowded": crowded,
        "paper": PAPER.get(robot, {}),
        "targets_sa_ours_embedded": targets,
    }


# -- outputs ------------------------------------------------------------------------------------------------------
def write_csv(records: Iterable[dict[str, Any]], path: Path) -> None:
    rows = sorted(records, key=lambda r: (r.get("scene_index") or 0, r["planner"], int(r["steps"]), int(r["seed"])))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(CSV_FIELDS), extrasaction="ignore")
        w.writeheader()
        for r in rows:
            row = {k: r.get(k) for k in CSV_FIELDS}
            row["ik_reasons"] = json.dumps(r.get("ik_reasons") or {}, sort_keys=True)
            for k, v in row.items():
                if isinstance(v, float):
                    row[k] = f"{v:.6g}"
            w.writerow(row)


def _f(v: Any, fmt: str, none: str = "–") -> str:
    return none if v is None else format(v, fmt)


def markdown(summary: dict[str, Any], command: str | Sequence[str] | None = None, machine: str | None = None) -> str:
    robot = summary["robot"]
    paper = summary.get("paper", {})
    S = summary.get("report_steps")
    L: list[str] = [f"# Evaluation: {robot}", ""]
    if isinstance(command, str):
        L += [f"Command: `{command}`", ""]
    elif command:
        L += ["Commands (in order; each adds the runs missing from `runs.jsonl`):", ""] + [f"    {c}" for c in command] + [""]
    if machine:
        L += [f"Machine: {machine}", ""]
    L += [f"{summary['runs']} runs ({summary['errors']} with errors), {summary['scenes']} scenes. "
          f"Headline numbers at {S} annealing steps; the paper's numbers are for its own scenes and GraspIt!.", ""]  # fmt: skip
    L += ["## Reachable grasps, plan attempts, lift success (ours vs paper)", "",
          "| planner | reachable % | paper | plan attempts | paper | plan found | lift success | paper | useful | plan time (s) |",
          "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for p in summary["planners"]:
        h = summary["headline"].get(p)
        if h is None:
            continue
        pa = paper.get("plan_attempts", {}).get("sa-ours" if p.startswith("sa-ours") else p)
        pl = paper.get("lift_success", {}).get("sa-ours" if p.startswith("sa-ours") else p)
        pr = paper.get("reachable_pct", {}).get(p)
        L.append(
            f"| {PLANNER_LABELS.get(p, p)} | {_f(h['reachable_pct'], '.1f')} ± {_f(h['reachable_pct_sem'], '.1f')} | "
            f"{_f(pr, '.1f')} | {_f(h['plan_attempts'], '.2f')} | {_f(pa, '.2f')} | {_f(h['plan_success'], '.2f')} | "
            f"{_f(h['lift_success'], '.2f')} ({h['lift_trials']}) | {_f(pl, '.2f')} | {_f(h['useful'], '.2f')} | "
            f"{_f(h['plan_seconds'], '.2f')} |"
        )
    L += ["", "reachable % = mean over runs of the fraction of returned grasps with a collision-free IK solution (± s.e.m.); "
          "plan attempts = mean over runs where some grasp got an arm motion (plan found = fraction of such runs); "
          "lift success over those runs (trials in brackets); useful = runs whose first valid grasp lifts. "
          "The paper gives one SA-Ours figure for plan attempts and lift success (shown on every SA-Ours row).", ""]  # fmt: skip
    t = summary.get("targets_sa_ours_embedded") or {}
    if t:
        L += ["## Issue targets (SA-Ours embedded)", "", "| metric | target | ours | met |", "|---|---|---|---|"]
        for m, d in t.items():
            met = "–" if d["met"] is None else ("yes" if d["met"] else "**no**")
            L.append(f"| {m} | {d['target']} | {_f(d['value'], '.2f')} | {met} |")
        L.append("")
    L += ["## Mean reachable % vs planning steps (paper Fig. 5)", ""]
    all_steps = sorted({int(n) for p in summary["planners"] for n in summary["by_planner_steps"][p]})
    L += ["| planner | " + " | ".join(f"{n}" for n in all_steps) + " | paper |",
          "|---|" + "---|" * (len(all_steps) + 1)]  # fmt: skip
    for p in summary["planners"]:
        cells = [_f((summary["by_planner_steps"][p].get(str(n)) or {}).get("reachable_pct"), ".1f") for n in all_steps]
        L.append(f"| {PLANNER_LABELS.get(p, p)} | " + " | ".join(cells) + f" | {_f(paper.get('reachable_pct', {}).get(p), '.1f')} |")
    L += ["", "Planning time (s) per run:", "",
          "| planner | " + " | ".join(f"{n}" for n in all_steps) + " |", "|---|" + "---|" * len(all_steps)]  # fmt: skip
    for p in summary["planners"]:
        cells = [_f((summary["by_planner_steps"][p].get(str(n)) or {}).get("plan_seconds"), ".2f") for n in all_steps]
        L.append(f"| {PLANNER_LABELS.get(p, p)} | " + " | ".join(cells) + " |")
    if summary.get("by_kind"):
        L += ["", f"## By pose kind at {S} steps (far = workspace extent, near = close to the robot)", "",
              "| kind | planner | runs | reachable % | plan attempts | plan found | lift success |", "|---|---|---|---|---|---|---|"]  # fmt: skip
        for kind, d in summary["by_kind"].items():
            for p, m in d.items():
                L.append(f"| {kind} | {PLANNER_LABELS.get(p, p)} | {m['runs']} | {_f(m['reachable_pct'], '.1f')} | "
                         f"{_f(m['plan_attempts'], '.2f')} | {_f(m['plan_success'], '.2f')} | {_f(m['lift_success'], '.2f')} |")  # fmt: skip
    L += ["", "## Crowded scenes (paper Tables II / III)", "",
          "Simulated: every scene (target + 2 distractors on the table) and seed is a trial; success = the first valid "
          "grasp (IK + arm motion) lifts the object. The paper's trials are real-robot executions in one crowded scene.", "",
          "| planner | steps | trials | success rate | paper | mean planning time (s) | paper |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for key, c in summary.get("crowded", {}).items():
        p, n = key.split("@")
        pkey = f"sa-ours@{n}" if p.startswith("sa-ours") else key
        ps, pt = paper.get("crowded", {}).get(pkey), paper.get("crowded_seconds", {}).get(pkey)
        if c is None:
            L.append(f"| {PLANNER_LABELS.get(p, p)} | {int(n) // 1000}K | not run | – | {_f(ps, '.1%')} | – | {_f(pt, '.2f')} |")
        else:
            L.append(f"| {PLANNER_LABELS.get(p, p)} | {int(n) // 1000}K | {c['trials']} | {c['success_rate']:.1%} | "
                     f"{_f(ps, '.1%')} | {_f(c['plan_seconds'], '.2f')} | {_f(pt, '.2f')} |")  # fmt: skip
    L += ["", "Plots: " + ", ".join(f"`{n}`" for n in PLOTS), ""]
    return "\n".join(L)


def plot_all(summary: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    robot = summary["robot"]
    paper = summary.get("paper", {})
    planners = summary["planners"]
    written = []
    title = {"fetch": "Fetch", "staubli_barrett": "Staubli-Barrett"}.get(robot, robot)

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)

    # Fig. 5: mean fraction of reachable grasps vs steps.
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for p in planners:
        d = summary["by_planner_steps"][p]
        xs = sorted(int(n) for n in d)
        ys = [d[str(n)]["reachable_pct"] / 100.0 for n in xs]
        es = [(d[str(n)]["reachable_pct_sem"] or 0.0) / 100.0 for n in xs]
        c = PLANNER_COLOURS.get(p)
        ax.plot(xs, ys, "o-", color=c, label=PLANNER_LABELS.get(p, p))
        ax.fill_between(xs, np.subtract(ys, es), np.add(ys, es), color=c, alpha=0.15, lw=0)
        pr = paper.get("reachable_pct", {}).get(p)
        if pr is not None:
            ax.axhline(pr / 100.0, color=c, ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("planning steps")
    ax.set_ylabel("mean fraction of reachable grasps")
    ax.set_ylim(0, 1.02)
    ax.set_title(f"{title}: reachable grasps vs planning steps (dotted: paper)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    save(fig, "reachable_vs_steps.png")

    S = summary.get("report_steps")
    head = summary.get("headline", {})
    labels = [PLANNER_LABELS.get(p, p).replace(" embedded ", "\nembedded ") for p in planners]
    for metric, name, ylabel, pkey in (
        ("plan_attempts", "plan_attempts.png", "mean plan attempts to the first valid grasp", "plan_attempts"),
        ("lift_success", "lift_success.png", "lift success (first valid grasp)", "lift_success"),
    ):
        fig, ax = plt.subplots(figsize=(6.0, 4.0))
        vals = [(head.get(p) or {}).get(metric) for p in planners]
        x = np.arange(len(planners))
        ax.bar(x, [v if v is not None else 0.0 for v in vals], color=[PLANNER_COLOURS.get(p, "grey") for p in planners])
        for i, p in enumerate(planners):
            pv = paper.get(pkey, {}).get("sa-ours" if p.startswith("sa-ours") else p)
            if pv is not None:
                ax.plot([i - 0.4, i + 0.4], [pv, pv], "k--", lw=1.2, label="paper" if i == 0 or "paper" not in ax.get_legend_handles_labels()[1] else None)
            if vals[i] is not None:
                ax.text(i, vals[i], f"{vals[i]:.2f}", ha="center", va="bottom", fontsize=8)
        ax.set_xticks(x, labels, fontsize=7)
        ax.set_ylabel(ylabel)
        if metric == "lift_success":
            ax.set_ylim(0, 1.1)
        ax.set_title(f"{title}, {S} steps")
        if ax.get_legend_handles_labels()[1]:
            ax.legend(fontsize=8)
        ax.grid(axis="y", alpha=0.3)
        save(fig, name)

    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for p in planners:
        d = summary["by_planner_steps"][p]
        xs = sorted(int(n) for n in d)
        ax.plot(xs, [d[str(n)]["plan_seconds"] for n in xs], "o-", color=PLANNER_COLOURS.get(p), label=PLANNER_LABELS.get(p, p))
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("planning steps")
    ax.set_ylabel("mean planning time (s)")
    ax.set_title(f"{title}: planning time")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    save(fig, "planning_time.png")
    return written


def write_outputs(records: Iterable[dict[str, Any]], out_dir: str | Path, robot: str, report_steps: int | None = None,
                  command: str | Sequence[str] | None = None, machine: str | None = None, plots: bool = True) -> dict[str, Any]:  # fmt: skip
    """runs.csv, summary.json, summary.md and the PNGs in ``out_dir``; returns the summary."""
    out = Path(out_dir)
    recs = list(records)
    summary = aggregate(recs, robot, report_steps)
    if command:
        summary["command"] = command
    if machine:
        summary["machine"] = machine
    write_csv(recs, out / "runs.csv")
    (out / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n")
    (out / "summary.md").write_text(markdown(summary, command, machine))
    if plots and summary["planners"]:
        plot_all(summary, out)
    return summary
