"""Aggregate evaluation run records into the paper's numbers: CSV of every run, summary JSON, markdown, PNG plots.

Metrics per (planner, steps), over the runs (scenes x seeds) present:

* ``reachable_pct``: mean over runs of the reachable fraction of the returned grasps, in percent (paper Fig. 5);
* ``plan_attempts``: mean ``attempts`` over the runs where some grasp got a motion plan (paper Sec. V-B), with
  ``plan_success`` = the fraction of runs where one did (the rest are not in the mean; ``plan_attempts_penalised``
  counts them as ``attempts_tried + 1``);
* ``lift_success``: fraction of lifted objects among the runs with a valid grasp (the first valid grasp is lifted);
* ``useful``: fraction of all runs whose first valid grasp exists and lifts;
* ``plan_seconds``: mean planning time;
* ``force_closure_pct``: mean over runs with grasps of the share of returned grasps with closed-hand force closure;
* ``any_feasible_rate``: fraction of runs that returned at least one grasp both IK-verified and in force closure
  (runs recorded before per-grasp verdicts are not counted; ``any_feasible_runs`` says how many were);
* the independent check (TRAC-IK, :mod:`reachgrasp.evaluation.tracik_check`), over the runs it ran on
  (``tracik_runs``; ``tracik_unavailable_runs`` had no verdicts: pytracik missing, an error, or an older record):
  ``reachable_pct_tracik`` beside ``reachable_pct_ik_checked`` (the evaluation's IK on the same runs), and the
  disagreement in grasps, ``ik_only`` (the evaluation's IK verified it, TRAC-IK did not) and ``tracik_only``;
* ``by_seed``: reachable % and runs per seed (the headline is over all seeds).

With feasibility labels (:mod:`reachgrasp.evaluation.feasibility`: scenes where an exhaustive run found no
IK-verified force-closure grasp are infeasible), the headline is also computed over the feasible scenes only
(``feasible_headline``; the issue targets, :data:`TARGETS_FEASIBLE`, are checked there for every planner) and
over the infeasible ones (listed by name). :func:`compare_sets` sets two summaries (tuning and report sets) side
by side and checks they are within 5 points of each other.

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

from reachgrasp.evaluation.harness import contact_model_of
from reachgrasp.grasping.autograsp import CONTACT_MODEL

__all__ = ["PAPER", "TARGETS", "TARGETS_FEASIBLE", "aggregate", "compare_sets", "write_outputs", "CSV_FIELDS", "PLOTS"]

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
TARGETS_FEASIBLE: dict[str, tuple[str, float]] = {
    # Issue 11 targets (both robots, feasible scenes, seeds 0-2).
    "reachable_pct": (">=", 98.0),
    "force_closure_pct": (">=", 85.0),
    "plan_attempts": ("<=", 1.05),
    "lift_success": (">=", 0.95),
    "any_feasible_rate": (">=", 0.99),
}
COMPARE_TOLERANCE_POINTS = 5.0
COMPARE_SCALE = {"reachable_pct": 1.0, "force_closure_pct": 1.0, "plan_attempts": 100.0, "lift_success": 100.0,
                 "any_feasible_rate": 100.0}  # fmt: skip
"""Points per unit of each compared metric: percentages as they are, fractions x 100, plan attempts in hundredths."""
PLANNER_LABELS = {
    "sa-cp": "SA-C&P",
    "sa-ours": "SA-Ours",
    "sa-ours-embedded": "SA-Ours embedded (paper)",
    "sa-ours-hand": "SA-Ours embedded (hand-aware)",
    "sa-ours-arm": "SA-Ours embedded (arm-aware)",
    "reachgrasp": "reachgrasp (IK-verified)",
    "reachgrasp-embedded": "reachgrasp embedded (IK-verified, paper + fallback)",
}
PLANNER_COLOURS = {"sa-cp": "tab:red", "sa-ours": "tab:blue", "sa-ours-embedded": "tab:green",
                   "sa-ours-hand": "tab:purple", "sa-ours-arm": "tab:orange", "reachgrasp": "black", "reachgrasp-embedded": "tab:gray"}  # fmt: skip
PLANNER_ORDER = ("sa-cp", "sa-ours", "sa-ours-embedded", "sa-ours-hand", "sa-ours-arm", "reachgrasp", "reachgrasp-embedded")
CROWDED = (("sa-ours", 10000), ("sa-ours-embedded", 10000), ("sa-cp", 10000), ("sa-cp", 40000))
"""Rows of the crowded-scene table; an SA-Ours row is shown beside the paper's SA-Ours figure."""
CSV_FIELDS = (
    "scene", "scene_index", "kind", "object", "robot", "planner", "steps", "seed", "n_grasps", "n_reachable",
    "reachable_fraction", "sdf_reachable", "force_closure", "mean_epsilon", "attempts", "attempts_tried",
    "attempts_cap", "plan_found", "first_valid_rank", "motion_failures", "lift_success", "lift_rise_m", "mass_kg",
    "plan_seconds", "embed_seconds", "ik_seconds", "motion_seconds", "lift_seconds", "total_seconds",
    "dropped_in_collision", "ik_reasons", "n_feasible", "tracik_status", "n_reachable_tracik",
    "reachable_fraction_tracik", "ik_only", "tracik_only", "tracik_seconds", "error", "scene_hash",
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
        "contact_models": sorted({contact_model_of(r) for r in recs}),
        **_quality_metrics(recs),
        **_tracik_metrics(recs),
        "by_seed": {str(sd): {"runs": len(g), "reachable_pct": 100.0 * _mean(r.get("reachable_fraction", 0.0) for r in g)}  # type: ignore[operator]
                    for sd in sorted({int(r["seed"]) for r in recs}) for g in [[r for r in recs if int(r["seed"]) == sd]]},
    }


def _quality_metrics(recs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    with_grasps = [r for r in recs if (r.get("n_grasps") or 0) > 0]
    fc = _mean(r.get("force_closure") for r in with_grasps)
    known = [r for r in recs if r.get("n_feasible") is not None]
    return {
        "force_closure_pct": None if fc is None else 100.0 * fc,
        "any_feasible_rate": (sum(r["n_feasible"] > 0 for r in known) / len(known)) if known else None,
        "any_feasible_runs": len(known),
        "any_reachable_rate": (sum((r.get("n_reachable") or 0) > 0 for r in recs) / len(recs)) if recs else None,
    }


def _tracik_metrics(recs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in recs if r.get("tracik_status") == "ok"]
    none = not ok
    return {
        "tracik_runs": len(ok),
        "tracik_unavailable_runs": len(recs) - len(ok),
        "tracik_statuses": sorted({str(r.get("tracik_status") or "not recorded") for r in recs if r not in ok}),
        "cross_checked_grasps": None if none else sum(len(r.get("tracik_verdicts") or []) for r in ok),
        "reachable_pct_tracik": None if none else 100.0 * _mean(r.get("reachable_fraction_tracik", 0.0) for r in ok),  # type: ignore[operator]
        "reachable_pct_ik_checked": None if none else 100.0 * _mean(r.get("reachable_fraction", 0.0) for r in ok),  # type: ignore[operator]
        "ik_only": None if none else sum(int(r.get("ik_only") or 0) for r in ok),
        "tracik_only": None if none else sum(int(r.get("tracik_only") or 0) for r in ok),
    }


def aggregate(records: Iterable[dict[str, Any]], robot: str, report_steps: int | None = None,
              feasibility: dict[str, bool] | None = None) -> dict[str, Any]:  # fmt: skip
    """Summary dict (JSON-friendly) of run records; runs with an ``error`` are counted but not aggregated.
    ``feasibility``: scene name -> feasible (labels of the scenes as they are now; module docstring)."""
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
    feas = feasibility_section(recs, planners, report_steps, feasibility)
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
        "feasibility": feas,
    }


def _check(v: Any, op: str, thr: float) -> bool | None:
    return None if v is None else (v >= thr if op == ">=" else v <= thr)


def feasibility_section(recs: Sequence[dict[str, Any]], planners: Sequence[str], report_steps: int | None,
                        labels: dict[str, bool] | None) -> dict[str, Any]:  # fmt: skip
    """Headline metrics over the feasible scenes and over the infeasible ones, and the issue targets per planner
    (over the feasible scenes; over all scenes, flagged, when there are no labels)."""
    scenes = sorted({r["scene"] for r in recs})
    at = [r for r in recs if report_steps is not None and int(r["steps"]) == report_steps]
    out: dict[str, Any] = {"labelled": labels is not None}
    if labels is not None:
        feasible = [s for s in scenes if labels.get(s) is True]
        infeasible = [s for s in scenes if labels.get(s) is False]
        out.update(feasible_scenes=len(feasible), infeasible_scenes=infeasible,
                   unlabelled_scenes=[s for s in scenes if s not in labels])  # fmt: skip
        fs, ins = set(feasible), set(infeasible)
        out["feasible_headline"] = {p: cell_metrics(g) if (g := [r for r in at if r["planner"] == p and r["scene"] in fs]) else None for p in planners}
        out["infeasible_headline"] = {p: cell_metrics(g) if (g := [r for r in at if r["planner"] == p and r["scene"] in ins]) else None for p in planners}
        base = out["feasible_headline"]
    else:
        base = {p: cell_metrics(g) if (g := [r for r in at if r["planner"] == p]) else None for p in planners}
    out["targets"] = {
        p: {m: {"target": f"{op} {thr}", "value": (h or {}).get(m), "met": _check((h or {}).get(m), op, thr)}
            for m, (op, thr) in TARGETS_FEASIBLE.items()}
        for p, h in base.items()
    }  # fmt: skip
    out["targets_over"] = "feasible scenes" if labels is not None else "all scenes (no feasibility labels)"
    return out


def compare_sets(a: dict[str, Any], b: dict[str, Any], names: tuple[str, str] = ("tuning", "report"),
                 tolerance: float = COMPARE_TOLERANCE_POINTS) -> dict[str, Any]:  # fmt: skip
    """Two summaries (e.g. the tuning and the report set of one robot) metric by metric, per planner in both:
    ``{planner: {metric: {names[0]: v, names[1]: v, "points": |difference| in points (COMPARE_SCALE), "within": bool}}}``.
    Over the feasible scenes when both are labelled, else over all scenes."""
    def head(s: dict[str, Any]) -> dict[str, Any]:
        f = s.get("feasibility") or {}
        return f.get("feasible_headline") if f.get("labelled") else s.get("headline") or {}

    both_labelled = all((s.get("feasibility") or {}).get("labelled") for s in (a, b))
    ha, hb = (head(a) if both_labelled else a.get("headline") or {}), (head(b) if both_labelled else b.get("headline") or {})
    out: dict[str, Any] = {"sets": list(names), "tolerance_points": tolerance,
                           "over": "feasible scenes" if both_labelled else "all scenes", "planners": {}}  # fmt: skip
    for p in [p for p in ha if p in hb and ha[p] and hb[p]]:
        row = {}
        for m, scale in COMPARE_SCALE.items():
            va, vb = ha[p].get(m), hb[p].get(m)
            pts = None if va is None or vb is None else abs(va - vb) * scale
            row[m] = {names[0]: va, names[1]: vb, "points": pts, "within": None if pts is None else pts <= tolerance}
        out["planners"][p] = row
    return out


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
    older = {p: m for p, h in summary["headline"].items() if h
             for m in [[x for x in h.get("contact_models") or [] if x != CONTACT_MODEL]] if m}  # fmt: skip
    if older:
        L += ["", "Contact model: force closure (and the runs' any-feasible verdicts) of "
              + "; ".join(f"{PLANNER_LABELS.get(p, p)}: some or all runs in the `{'`, `'.join(m)}` model" for p, m in older.items())
              + f", not today's `{CONTACT_MODEL}` (re-run them to compare)."]  # fmt: skip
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
    L += _markdown_checks(summary)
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


def _markdown_checks(summary: dict[str, Any]) -> list[str]:
    """The TRAC-IK cross-check, the feasibility split with the issue targets, per-seed figures, the set comparison."""
    S = summary.get("report_steps")
    head = {p: h for p, h in summary.get("headline", {}).items() if h}
    L: list[str] = [f"## Independent reachability check (TRAC-IK + the same collision checks, {S} steps)", ""]
    if head and all(h.get("tracik_runs", 0) == 0 for h in head.values()):
        sts = sorted({st for h in head.values() for st in h.get("tracik_statuses", [])})
        L += [f"TRAC-IK: not available for these runs ({', '.join(sts)}); no agreement is claimed.", ""]
    elif head:
        L += ["| planner | runs checked | grasps | reachable % (evaluation IK) | reachable % (TRAC-IK) | IK only | TRAC-IK only | runs without check |",
              "|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for p, h in head.items():
            L.append(f"| {PLANNER_LABELS.get(p, p)} | {h['tracik_runs']} | {_f(h['cross_checked_grasps'], 'd')} | "
                     f"{_f(h['reachable_pct_ik_checked'], '.1f')} | {_f(h['reachable_pct_tracik'], '.1f')} | "
                     f"{_f(h['ik_only'], 'd')} | {_f(h['tracik_only'], 'd')} | {h['tracik_unavailable_runs']} |")  # fmt: skip
        L += ["", "IK only = returned grasps the evaluation's IK verified and TRAC-IK did not; TRAC-IK only = the reverse. "
              "Both percentages are over the runs the check ran on.", ""]  # fmt: skip
    f = summary.get("feasibility") or {}
    if f:
        L += [f"## Issue targets over {f.get('targets_over')} ({S} steps)", ""]
        if f.get("labelled"):
            inf = f.get("infeasible_scenes") or []
            L += [f"Feasibility labels: {f.get('feasible_scenes')} feasible, {len(inf)} infeasible, "
                  f"{len(f.get('unlabelled_scenes') or [])} unlabelled scenes.", ""]  # fmt: skip
        tg = f.get("targets") or {}
        ps = [p for p in tg if any(d["value"] is not None for d in tg[p].values())]
        if ps:
            L += ["| metric | target | " + " | ".join(PLANNER_LABELS.get(p, p) for p in ps) + " |", "|---|---|" + "---|" * len(ps)]
            for m in TARGETS_FEASIBLE:
                cells = []
                for p in ps:
                    d = tg[p][m]
                    cells.append(_f(d["value"], ".2f") + ("" if d["met"] is None else (" ✓" if d["met"] else " ✗")))
                L.append(f"| {m} | {tg[ps[0]][m]['target']} | " + " | ".join(cells) + " |")
            L += ["", "any_feasible_rate = runs returning at least one IK-verified grasp with force closure "
                  "(runs recorded before per-grasp verdicts not counted).", ""]  # fmt: skip
        if f.get("labelled") and f.get("infeasible_scenes"):
            L += ["Infeasible scenes (reported separately): " + ", ".join(f"`{s}`" for s in f["infeasible_scenes"]), ""]
            ih = {p: h for p, h in (f.get("infeasible_headline") or {}).items() if h}
            if ih:
                L += ["| planner (infeasible scenes) | runs | reachable % | force closure % | any feasible |", "|---|---|---|---|---|"]
                for p, h in ih.items():
                    L.append(f"| {PLANNER_LABELS.get(p, p)} | {h['runs']} | {_f(h['reachable_pct'], '.1f')} | "
                             f"{_f(h['force_closure_pct'], '.1f')} | {_f(h['any_feasible_rate'], '.2f')} |")  # fmt: skip
                L.append("")
    seeds = sorted({sd for h in head.values() for sd in (h.get("by_seed") or {})}, key=int)
    if len(seeds) > 1:
        L += [f"Reachable % per seed (the tables are over all {len(seeds)} seeds):", "",
              "| planner | " + " | ".join(f"seed {sd}" for sd in seeds) + " |", "|---|" + "---|" * len(seeds)]  # fmt: skip
        for p, h in head.items():
            L.append(f"| {PLANNER_LABELS.get(p, p)} | " + " | ".join(_f((h['by_seed'].get(sd) or {}).get('reachable_pct'), '.1f') for sd in seeds) + " |")
        L.append("")
    c = summary.get("comparison")
    if c:
        a, b = c["sets"]
        L += [f"## {a} vs {b} set (within {c['tolerance_points']:.0f} points, over {c['over']})", "",
              f"| planner | metric | {a} | {b} | points | within |", "|---|---|---|---|---|---|"]  # fmt: skip
        for p, row in c["planners"].items():
            for m, d in row.items():
                w = "–" if d["within"] is None else ("yes" if d["within"] else "**no**")
                L.append(f"| {PLANNER_LABELS.get(p, p)} | {m} | {_f(d[a], '.2f')} | {_f(d[b], '.2f')} | {_f(d['points'], '.1f')} | {w} |")
        L += ["", "points: percentages as they are, fractions x 100, plan attempts in hundredths.", ""]
    return L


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
                  command: str | Sequence[str] | None = None, machine: str | None = None, plots: bool = True,
                  feasibility: dict[str, bool] | None = None, compare_with: dict[str, Any] | None = None,
                  compare_names: tuple[str, str] = ("this", "other")) -> dict[str, Any]:  # fmt: skip
    """runs.csv, summary.json, summary.md and the PNGs in ``out_dir``; returns the summary. ``compare_with``: another
    set's summary (:func:`compare_sets`, ``compare_names`` = (this set, the other))."""
    out = Path(out_dir)
    recs = list(records)
    summary = aggregate(recs, robot, report_steps, feasibility)
    if compare_with is not None:
        summary["comparison"] = compare_sets(summary, compare_with, compare_names)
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
