"""Benchmark: full reachability build, and on a random sample of grid poses, TRAC-IK and a per-pose Pinocchio
DLS loop as baselines, plus agreement with a thorough reference IK.

    python bench/reachability_build.py [--robot fetch] [--group G] [--workers 2] [--sample 2000] [--skip-full] [--json]

Printed, never asserted. Timings depend on machine load (report it). The last line with --json is one JSON object.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import replace

import numpy as np
import typer

PAPER_REACHABLE = 102_692


def _tracik_solver(robot, timeout: float):
    """TRAC-IK (Speed mode) on the planning chain: the evaluation's cross-check solver
    (:func:`reachgrasp.evaluation.tracik_check.tracik_solver`)."""
    from reachgrasp.evaluation.tracik_check import tracik_solver

    return tracik_solver(robot, timeout, 1e-5, "Speed")


def run_tracik(robot, T: np.ndarray, timeout: float = 0.005):
    """TRAC-IK + the same collision check; returns (labels, q, seconds)."""
    import pytracik

    from reachgrasp.kinematics.collision import checker_for
    from reachgrasp.rotations import matrix_to_quat

    s, T_root_base, order = _tracik_solver(robot, timeout)
    checker = checker_for(robot)
    n = len(T)
    labels = np.zeros(n, bool)
    q_out = np.full((n, robot.n_dof), np.nan)
    seed = np.where(np.isfinite(robot.lower), 0.5 * (np.nan_to_num(robot.lower) + np.nan_to_num(robot.upper)), 0.0)[order]
    t0 = time.perf_counter()
    for i in range(n):
        Tr = T_root_base @ T[i]
        qx, qy, qz, qw = matrix_to_quat(Tr[:3, :3])
        r = pytracik.ik(s, seed, Tr[0, 3], Tr[1, 3], Tr[2, 3], qx, qy, qz, qw)
        if r[0] >= 0:
            q = np.empty(robot.n_dof)
            q[order] = r[1:]
            if checker.classify(q[None])[0] == 0:
                labels[i] = True
                q_out[i] = q
    return labels, q_out, time.perf_counter() - t0


def run_pin_dls(robot, T: np.ndarray, max_iter: int = 100, restarts: int = 10, seed: int = 0):
    """The per-pose Pinocchio DLS loop (tutorial style, clipping, random restarts) + collision check."""
    import pinocchio as pin

    from reachgrasp.kinematics.collision import checker_for

    m = robot.model
    d = m.createData()
    fid = robot.ee_frame_id
    checker = checker_for(robot)
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    T_world_base = robot.T_world_base
    labels = np.zeros(len(T), bool)
    t0 = time.perf_counter()
    for i in range(len(T)):
        oMdes = pin.SE3(T_world_base @ T[i])
        for r in range(restarts + 1):
            q = robot.to_pin_q(0.5 * (lo + hi) if r == 0 else lo + (hi - lo) * rng.random(robot.n_dof))[0]
            ok = False
            for _ in range(max_iter):
                pin.forwardKinematics(m, d, q)
                iMd = pin.updateFramePlacement(m, d, fid).actInv(oMdes)
                err = pin.log(iMd).vector
                if np.linalg.norm(err[:3]) < 1e-4 and np.linalg.norm(err[3:]) < 1e-3:
                    ok = True
                    break
                J = pin.computeFrameJacobian(m, d, q, fid)
                J = -np.dot(pin.Jlog6(iMd.inverse()), J)
                v = -J.T.dot(np.linalg.solve(J.dot(J.T) + 1e-6 * np.eye(6), err))
                q = pin.integrate(m, q, v)
                th = robot.from_pin_q(q)[0]
                th = np.where(np.isfinite(robot.lower), np.clip(th, robot.lower, robot.upper), th)
                q = robot.to_pin_q(th)[0]
            if ok and checker.classify(robot.from_pin_q(q))[0] == 0:
                labels[i] = True
                break
    return labels, time.perf_counter() - t0


def confirm(robot, q: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Independent re-check of stored solutions: FK via Pinocchio, limits, and pair-wise (non broad-phase)
    self- and environment-collision checks. True where confirmed."""
    import pinocchio as pin

    from reachgrasp.kinematics.collision import _env_model
    from reachgrasp.rotations import matrix_to_pose6

    if len(q) == 0:
        return np.zeros(0, bool)
    T_fk = robot.fk(q)
    dp = np.linalg.norm(T_fk[:, :3, 3] - T[:, :3, 3], axis=1)
    Rrel = np.einsum("nji,njk->nik", T_fk[:, :3, :3], T[:, :3, :3])
    ang = np.arccos(np.clip((np.trace(Rrel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    ok = (dp <= 1e-3) & (ang <= 1e-2) & robot.within_limits(np.where(np.isfinite(robot.lower), q, 0.0))
    m = robot.model
    geoms = [robot.collision_model] + ([_env_model(robot, robot.environment)] if robot.environment else [])
    for g in geoms:
        d, gd = m.createData(), g.createData()
        for i in np.flatnonzero(ok):
            if pin.computeCollisions(m, d, g, gd, robot.to_pin_q(q[i])[0], True):
                ok[i] = False
    return ok


def main(
    robot: str = typer.Option("fetch", help="Robot name."),
    group: str = typer.Option(None, help="Planning group (default from config)."),
    workers: int = typer.Option(2, help="Processes for the full build."),
    sample: int = typer.Option(2000, help="Random grid poses for the baselines and the reference."),
    dls_sample: int = typer.Option(0, help="Poses for the slow Pinocchio DLS baseline (0: same as --sample)."),
    skip_full: bool = typer.Option(False, help="Skip the full-grid build."),
    skip_baselines: bool = typer.Option(False, help="Skip TRAC-IK and the DLS loop."),
    seed: int = typer.Option(0, help="Sample seed."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object as the last line."),
) -> None:
    from reachgrasp.kinematics.ik import IKSettings, IKSolver
    from reachgrasp.reachability.space import DEFAULT_BUILD_SETTINGS, build_reachability
    from reachgrasp.resources import load_robot
    from reachgrasp.rotations import as_transforms

    rb = load_robot(robot, group)
    grid = rb.config.grid()
    out: dict = {"robot": rb.name, "group": rb.config.group, "n_poses": grid.n_poses, "cpu_count": os.cpu_count(),
                 "load_avg_1min": os.getloadavg()[0]}  # fmt: skip
    print(f"robot {rb.name} group {rb.config.group}: grid {grid.shape} = {grid.n_poses} poses; load {os.getloadavg()}")

    space = None
    if not skip_full:
        t = time.perf_counter()
        space = build_reachability(rb, grid, workers=workers, use_cache=False, progress=False)
        dt = time.perf_counter() - t
        out.update(build_seconds=dt, poses_per_s=grid.n_poses / dt, n_reachable=space.n_reachable,
                   paper_n_reachable=PAPER_REACHABLE if rb.name == "fetch" else None, workers=workers)  # fmt: skip
        print(f"full build: {dt:.1f} s wall, {grid.n_poses / dt:,.0f} poses/s, {workers} workers; "
              f"reachable {space.n_reachable:,} (paper, Fetch, MoveIt IK: {PAPER_REACHABLE:,})")  # fmt: skip

    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(grid.n_poses, size=min(sample, grid.n_poses), replace=False))
    P = grid.poses(idx)
    T = as_transforms(P)

    # The fast solver on the sample alone (no neighbour seeds: a fair per-pose throughput).
    solver = IKSolver(rb, DEFAULT_BUILD_SETTINGS)
    solver.solve(T[:20])  # JIT warm-up
    t = time.perf_counter()
    fast = solver.solve(T)
    dt_fast = time.perf_counter() - t
    fast_rate = len(T) / dt_fast
    out.update(sample=len(T), fast_sample_poses_per_s=fast_rate)
    print(f"fast IK on {len(T)} sampled poses (1 process): {dt_fast:.2f} s, {fast_rate:,.0f} poses/s, "
          f"{fast.success.sum()} reachable")  # fmt: skip
    if space is not None:
        labels = space.mask.reshape(-1)[idx]
        q_lab = space.solution_of_cells(idx)
        per_proc_rate = grid.n_poses / out["build_seconds"] / workers
    else:
        labels, q_lab, per_proc_rate = fast.success, fast.q, fast_rate

    # Thorough reference: many restarts, long runs, no stall cut-off.
    ref_settings = IKSettings(max_iter=300, restarts=60, stall_every=1000, seed=12345)
    t = time.perf_counter()
    ref = IKSolver(rb, ref_settings).solve(T)
    dt_ref = time.perf_counter() - t
    agree = float(np.mean(ref.success == labels))
    unconfirmed = int(np.sum(~confirm(rb, q_lab[labels], T[labels])))
    out.update(agreement_vs_reference=agree, reference_reachable=int(ref.success.sum()),
               fast_reachable_in_sample=int(labels.sum()), missed_vs_reference=int(np.sum(ref.success & ~labels)),
               extra_vs_reference=int(np.sum(~ref.success & labels)), unconfirmed_reachable=unconfirmed,
               reference_seconds=dt_ref)  # fmt: skip
    print(f"reference ({ref_settings.restarts} restarts x {ref_settings.max_iter} it): {dt_ref:.1f} s, "
          f"{ref.success.sum()} reachable; agreement {agree * 100:.2f} % (fast misses {out['missed_vs_reference']}, "
          f"fast-only {out['extra_vs_reference']}); reachable labels not confirmed by FK + collision: {unconfirmed}")  # fmt: skip

    if not skip_baselines:
        lab_t, _, dt_t = run_tracik(rb, T)
        tr_rate = len(T) / dt_t
        out.update(tracik_poses_per_s=tr_rate, tracik_reachable=int(lab_t.sum()),
                   tracik_agreement_vs_reference=float(np.mean(lab_t == ref.success)),
                   speedup_vs_tracik=per_proc_rate / tr_rate)  # fmt: skip
        print(f"TRAC-IK (Speed, 5 ms) + collision check: {dt_t:.1f} s, {tr_rate:,.0f} poses/s, {lab_t.sum()} reachable, "
              f"agreement with reference {out['tracik_agreement_vs_reference'] * 100:.2f} %")  # fmt: skip
        nd = dls_sample or len(T)
        lab_d, dt_d = run_pin_dls(rb, T[:nd])
        d_rate = nd / dt_d
        out.update(dls_sample=nd, dls_poses_per_s=d_rate, dls_reachable=int(lab_d.sum()),
                   dls_agreement_vs_reference=float(np.mean(lab_d == ref.success[:nd])),
                   speedup_vs_dls=per_proc_rate / d_rate)  # fmt: skip
        print(f"Pinocchio DLS loop (100 it x 11 starts) on {nd}: {dt_d:.1f} s, {d_rate:,.0f} poses/s, "
              f"{lab_d.sum()} reachable, agreement with reference {out['dls_agreement_vs_reference'] * 100:.2f} %")  # fmt: skip
        print(f"speed-up per process (full build rate / {workers} workers vs 1 baseline process): "
              f"{out['speedup_vs_tracik']:.0f}x vs TRAC-IK, {out['speedup_vs_dls']:.0f}x vs DLS loop")  # fmt: skip
    if as_json:
        print(json.dumps(out))


if __name__ == "__main__":
    typer.run(main)
