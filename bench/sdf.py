"""Benchmark the reachability SDF: generation (EDT vs scikit-fmm), obstacle embedding and lookup throughput.

Run:  /work/venv/bin/python bench/sdf.py [--json] [--skip-dense] [--dense-fmm] [--repeats N]

The reachability spaces are synthetic: a union of random 6-D ellipsoids (angle distance wrapped on periodic axes)
on the "paper" grid (675,840 cells) and the "dense" preset (21.6 M cells). skfmm on the dense grid takes minutes
(766 s in a probe), so it only runs with --dense-fmm. Every number printed is measured in this run. With --json
the LAST line is one JSON object with all figures (keys carry units).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from reachgrasp.reachability.grid import GRID_PRESETS, GridSpec  # noqa: E402
from reachgrasp.obstacles import Box  # noqa: E402
from reachgrasp.rotations import pose6_to_matrix  # noqa: E402
from reachgrasp.reachability import sdf as S  # noqa: E402
from reachgrasp.reachability.sdf import ReachabilitySDF, embed_obstacles, signed_distance_grid  # noqa: E402


def blobby_mask(grid: GridSpec, n_blobs: int = 6, seed: int = 0) -> np.ndarray:
    """Union of random axis-aligned 6-D ellipsoids; angle differences wrapped on periodic axes."""
    rng = np.random.default_rng(seed)
    axes = grid.axes()
    lo, hi = np.array(grid.mins), np.array(grid.maxs)
    mask = np.zeros(grid.shape, dtype=bool)
    for _ in range(n_blobs):
        c = rng.uniform(lo + 0.2 * (hi - lo), hi - 0.2 * (hi - lo))
        rad = rng.uniform(0.25, 0.6, 6) * (hi - lo)
        d2 = np.zeros(grid.shape, dtype=np.float32)
        for i in range(6):
            d = axes[i] - c[i]
            if grid.periodic[i]:
                d = (d + math.pi) % (2 * math.pi) - math.pi
            shp = [1] * 6
            shp[i] = -1
            d2 += ((d / rad[i]) ** 2).astype(np.float32).reshape(shp)
        mask |= d2 < 1.0
    return mask


def timed(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    """Median wall time (s) over ``repeats`` calls, and the last result."""
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def compare(edt: np.ndarray, fmm: np.ndarray) -> dict[str, float]:
    far = np.abs(edt) > 1.0
    return {
        "sign_agreement": float(np.mean(np.sign(edt) == np.sign(fmm))),
        "median_abs_fmm_over_edt": float(np.median(np.abs(fmm[far]) / np.abs(edt[far]))),
        "mean_abs_diff_units": float(np.mean(np.abs(fmm - edt))),
        "max_abs_diff_units": float(np.max(np.abs(fmm - edt))),
    }


def table_scene() -> list[Box]:
    """A table top in front of the robot and two boxes standing on it (base frame, metres)."""
    return [
        Box((0.8, 1.4, 0.05), pose6_to_matrix([0.8, 0.0, 0.7, 0, 0, 0])),
        Box((0.10, 0.10, 0.25), pose6_to_matrix([0.7, 0.25, 0.85, 0, 0, 0.4])),
        Box((0.08, 0.15, 0.20), pose6_to_matrix([0.75, -0.3, 0.825, 0, 0, -0.2])),
    ]


def lookup_rate(sdf: ReachabilitySDF, n: int, backend: str, grad: bool, repeats: int, seed: int = 1) -> float:
    rng = np.random.default_rng(seed)
    g = sdf.grid
    lo, hi = np.array(g.mins), np.array(g.maxs)
    poses = rng.uniform(lo, hi, (n, 6))
    sdf.query(poses[:1000], return_gradient=grad, backend=backend)  # warm up / compile
    t, _ = timed(lambda: sdf.query(poses, return_gradient=grad, backend=backend), repeats)
    return n / t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print all figures as one JSON object on the last line")
    ap.add_argument("--repeats", type=int, default=5, help="repeats for the fast timings (median)")
    ap.add_argument("--skip-dense", action="store_true", help="skip the 21.6 M-cell dense preset")
    ap.add_argument("--dense-fmm", action="store_true", help="also run skfmm on the dense preset (minutes)")
    ap.add_argument("--lookup-n", type=int, default=1_000_000, help="queries per lookup timing")
    args = ap.parse_args()
    R: dict[str, Any] = {"numba": S.HAVE_NUMBA, "cpu_count": os.cpu_count()}
    if S.HAVE_NUMBA:
        R["numba_threads"] = int(S.numba.get_num_threads())

    def say(msg: str) -> None:
        print(msg, flush=True)

    # -- paper grid: generation ----------------------------------------------------------------------------
    g = GRID_PRESETS["paper"]
    mask = blobby_mask(g)
    R["paper_cells"] = int(mask.size)
    R["paper_reachable_fraction"] = float(mask.mean())
    t = time.perf_counter()
    signed_distance_grid(mask, g, method="edt")
    R["edt_first_call_seconds"] = time.perf_counter() - t  # includes numba compile or cache load
    R["edt_paper_seconds"], edt = timed(lambda: signed_distance_grid(mask, g, method="edt"), args.repeats)
    R["fmm_paper_seconds"], fmm = timed(lambda: signed_distance_grid(mask, g, method="fmm", order=1), 3)
    R["fmm_over_edt_time_ratio_paper"] = R["fmm_paper_seconds"] / R["edt_paper_seconds"]
    for k, v in compare(edt, fmm).items():
        R[f"paper_{k}"] = v
    say(f"paper grid {g.shape} = {mask.size:,} cells, {100 * mask.mean():.1f} % reachable")
    say(f"  EDT  {R['edt_paper_seconds']:.3f} s (first call {R['edt_first_call_seconds']:.2f} s)")
    say(f"  fmm  {R['fmm_paper_seconds']:.3f} s (order 1)  -> fmm/edt time {R['fmm_over_edt_time_ratio_paper']:.1f}x")
    say(f"  signs agree {100 * R['paper_sign_agreement']:.2f} %, median |fmm|/|edt| (|edt|>1) "
        f"{R['paper_median_abs_fmm_over_edt']:.3f}, mean |diff| {R['paper_mean_abs_diff_units']:.3f} units")

    # -- embedding -------------------------------------------------------------------------------------------
    obs = table_scene()
    sdf = ReachabilitySDF.from_mask(mask, g)
    R["embed_paper_seconds"], new = timed(lambda: embed_obstacles(mask, g, obs, hand_radius=0.05), args.repeats)
    R["embed_cells_removed"] = int(mask.sum() - new.sum())
    R["embed_plus_regen_paper_seconds"], _ = timed(lambda: sdf.with_obstacles(obs, hand_radius=0.05), args.repeats)
    say(f"  embed table + 2 boxes (hand radius 0.05 m): {R['embed_paper_seconds'] * 1e3:.1f} ms, "
        f"{R['embed_cells_removed']:,} cells removed; embed + EDT regen {R['embed_plus_regen_paper_seconds']:.3f} s")
    # The hand-aware embedding (the Fetch's open hand as points) and the fallback decision near a target.
    from reachgrasp.reachability.scene_field import choose_embedding, hand_points_of
    from reachgrasp.resources import load_robot

    fetch = load_robot("fetch")
    hp = hand_points_of(fetch)
    embed_obstacles(mask, g, obs, mode="hand", hand_points=hp)  # compile / load the kernel
    R["embed_hand_seconds"], hnew = timed(lambda: embed_obstacles(mask, g, obs, mode="hand", hand_points=hp), args.repeats)
    R["embed_hand_cells_removed"] = int(mask.sum() - hnew.sum())
    R["embed_plus_regen_hand_seconds"], _ = timed(lambda: sdf.with_obstacles(obs, mode="hand", hand_points=hp), args.repeats)
    target = np.array([0.7, 0.0, 0.8])
    R["fallback_decision_paper_seconds"], _ = timed(lambda: choose_embedding(sdf, fetch, obs, "paper", target), args.repeats)
    say(f"  hand-aware embedding ({len(hp.points)} hand points): {R['embed_hand_seconds'] * 1e3:.1f} ms, "
        f"{R['embed_hand_cells_removed']:,} cells removed; embed + EDT regen {R['embed_plus_regen_hand_seconds']:.3f} s; "
        f"fallback decision {R['fallback_decision_paper_seconds'] * 1e3:.1f} ms")
    R["to_bytes_paper_seconds"], blob = timed(sdf.to_bytes, args.repeats)
    R["from_bytes_paper_seconds"], _ = timed(lambda: ReachabilitySDF.from_bytes(blob), args.repeats)
    R["to_bytes_paper_bytes"] = len(blob)
    say(f"  to_bytes {len(blob) / 1e3:.0f} kB in {R['to_bytes_paper_seconds'] * 1e3:.1f} ms, "
        f"from_bytes {R['from_bytes_paper_seconds'] * 1e3:.1f} ms")

    # -- lookup ----------------------------------------------------------------------------------------------
    n = args.lookup_n
    if S.HAVE_NUMBA:
        R["lookup_queries_per_s"] = lookup_rate(sdf, n, "numba", False, args.repeats)
        R["lookup_grad_queries_per_s"] = lookup_rate(sdf, n, "numba", True, args.repeats)
    R["lookup_numpy_queries_per_s"] = lookup_rate(sdf, n, "numpy", False, 1)
    if S.HAVE_NUMBA:
        R["lookup_numba_over_numpy"] = R["lookup_queries_per_s"] / R["lookup_numpy_queries_per_s"]
        sdf64 = ReachabilitySDF(sdf.values, g, mask, sdf.params, dtype=np.float64)
        R["lookup_float64_queries_per_s"] = lookup_rate(sdf64, n, "numba", False, args.repeats)
        say(f"  lookup N={n:,}: numba {R['lookup_queries_per_s'] / 1e6:.2f} M/s (float32 field), "
            f"{R['lookup_float64_queries_per_s'] / 1e6:.2f} M/s (float64), with gradient "
            f"{R['lookup_grad_queries_per_s'] / 1e6:.2f} M/s; numpy {R['lookup_numpy_queries_per_s'] / 1e6:.3f} M/s "
            f"-> {R['lookup_numba_over_numpy']:.0f}x")
    else:
        say(f"  lookup N={n:,}: numpy {R['lookup_numpy_queries_per_s'] / 1e6:.3f} M/s (numba missing)")

    # -- dense preset ------------------------------------------------------------------------------------------
    if not args.skip_dense:
        gd = GRID_PRESETS["dense"]
        t = time.perf_counter()
        md = blobby_mask(gd)
        R["dense_mask_build_seconds"] = time.perf_counter() - t
        R["dense_cells"] = int(md.size)
        R["dense_reachable_fraction"] = float(md.mean())
        R["edt_dense_seconds"], edt_d = timed(
            lambda: signed_distance_grid(md, gd, 0.05, math.pi / 8, 1.0, method="edt"), max(1, min(3, args.repeats))
        )
        say(f"dense grid {gd.shape} = {md.size:,} cells, {100 * md.mean():.1f} % reachable")
        say(f"  EDT  {R['edt_dense_seconds']:.2f} s")
        sd = ReachabilitySDF(edt_d, gd, md, S.SDFParams(0.05, math.pi / 8, 1.0, "edt", 1))
        R["embed_plus_regen_dense_seconds"], _ = timed(lambda: sd.with_obstacles(obs, hand_radius=0.05), 1)
        say(f"  embed + EDT regen {R['embed_plus_regen_dense_seconds']:.2f} s")
        R["embed_hand_dense_seconds"], _ = timed(lambda: embed_obstacles(md, gd, obs, mode="hand", hand_points=hp), 1)
        say(f"  hand-aware embedding (mask only) {R['embed_hand_dense_seconds']:.2f} s")
        if S.HAVE_NUMBA:
            R["lookup_dense_queries_per_s"] = lookup_rate(sd, n, "numba", False, args.repeats)
            sd64 = ReachabilitySDF(edt_d, gd, md, sd.params, dtype=np.float64)
            R["lookup_dense_float64_queries_per_s"] = lookup_rate(sd64, n, "numba", False, args.repeats)
            R["dense_field_float32_bytes"] = int(sd.values.nbytes)
            R["dense_field_float64_bytes"] = int(sd64.values.nbytes)
            say(f"  lookup N={n:,}: float32 {R['lookup_dense_queries_per_s'] / 1e6:.2f} M/s "
                f"({sd.values.nbytes / 2**20:.0f} MiB), float64 {R['lookup_dense_float64_queries_per_s'] / 1e6:.2f} M/s "
                f"({sd64.values.nbytes / 2**20:.0f} MiB)")
            del sd64
            keep = S.SORT_MIN_FIELD_BYTES
            S.SORT_MIN_FIELD_BYTES = 1 << 62  # baseline: the same queries in input order (no cell sort)
            try:
                R["lookup_dense_unsorted_queries_per_s"] = lookup_rate(sd, n, "numba", False, args.repeats)
            finally:
                S.SORT_MIN_FIELD_BYTES = keep
            R["lookup_dense_sorted_over_unsorted"] = R["lookup_dense_queries_per_s"] / R["lookup_dense_unsorted_queries_per_s"]
            say(f"  same queries in input order (no cell sort): {R['lookup_dense_unsorted_queries_per_s'] / 1e6:.2f} M/s "
                f"-> cell order {R['lookup_dense_sorted_over_unsorted']:.1f}x")
        if args.dense_fmm:
            R["fmm_dense_seconds"], fmm_d = timed(
                lambda: signed_distance_grid(md, gd, 0.05, math.pi / 8, 1.0, method="fmm", order=1), 1
            )
            R["fmm_over_edt_time_ratio_dense"] = R["fmm_dense_seconds"] / R["edt_dense_seconds"]
            for k, v in compare(edt_d, fmm_d).items():
                R[f"dense_{k}"] = v
            say(f"  fmm  {R['fmm_dense_seconds']:.1f} s -> {R['fmm_over_edt_time_ratio_dense']:.0f}x; signs agree "
                f"{100 * R['dense_sign_agreement']:.2f} %, median |fmm|/|edt| {R['dense_median_abs_fmm_over_edt']:.3f}")

    if args.json:
        print(json.dumps({k: (round(v, 6) if isinstance(v, float) else v) for k, v in R.items()}))


if __name__ == "__main__":
    main()
