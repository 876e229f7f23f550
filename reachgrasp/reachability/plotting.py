"""Figures: cross-sections of a reachability space and its SDF (like the paper's Fig. 1).

Uses matplotlib's object API with the Agg canvas directly (no pyplot, no global backend change), so it works
headless and inside other programs.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from reachgrasp.reachability.grid import GridSpec
from reachgrasp.rotations import rpy_to_matrix

__all__ = ["plot_cross_sections", "orientation_indices"]


def _nearest(axis_values: NDArray[np.float64], v: float, periodic: bool) -> int:
    if periodic:
        d = np.abs((axis_values - v + np.pi) % (2 * np.pi) - np.pi)
    else:
        d = np.abs(axis_values - v)
    return int(np.argmin(d))


def orientation_indices(grid: GridSpec, rpy: Sequence[Any]) -> list[tuple[int, int, int]]:
    """Normalise orientation slices: one or several (roll, pitch, yaw), each as 3 ints (indices) or floats (rad)."""
    arr = np.asarray(rpy, dtype=object)
    rows = [rpy] if arr.ndim == 1 else list(rpy)
    axes = grid.axes()
    out = []
    for row in rows:
        if len(row) != 3:
            raise ValueError(f"orientation must be 3 values (roll, pitch, yaw), got {row!r}")
        if all(isinstance(v, (int, np.integer)) for v in row):
            idx = tuple(int(v) for v in row)
            for k, (i, n) in enumerate(zip(idx, grid.shape[3:])):
                if not 0 <= i < n:
                    raise ValueError(f"orientation index {i} out of range [0, {n}) on axis {('roll', 'pitch', 'yaw')[k]}")
        else:
            idx = tuple(_nearest(axes[3 + k], float(v), grid.periodic[3 + k]) for k, v in enumerate(row))
        out.append(idx)  # type: ignore[arg-type]
    return out


def plot_cross_sections(
    space_mask: NDArray[np.bool_],
    grid: GridSpec,
    sdf: Any,
    z: float,
    rpy_index_or_values: Sequence[Any],
    path: str | Path,
    approach_axis: int = 0,
    upsample: int = 4,
    dpi: int = 120,
) -> Path:
    """Write a PNG with one column per orientation slice at height ``z`` (m, nearest grid layer).

    Top row: an arrow per x-y cell along the end effector's approach direction (its local axis ``approach_axis``,
    0 = x, projected on the x-y plane), green if reachable, red if not; a near-vertical approach is drawn as a
    triangle pointing up or down. Bottom row (if ``sdf`` is given, a
    :class:`~reachgrasp.reachability.sdf.ReachabilitySDF`): the field on the same slice, sampled ``upsample`` times finer by
    its own interpolation, with the zero contour in black. Returns the path written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    mask = np.asarray(space_mask)
    if mask.shape != tuple(grid.shape):
        raise ValueError(f"space_mask shape {mask.shape} does not match the grid shape {tuple(grid.shape)}")
    if approach_axis not in (0, 1, 2):
        raise ValueError(f"approach_axis must be 0, 1 or 2, got {approach_axis!r}")
    slices = orientation_indices(grid, rpy_index_or_values)
    axes = grid.axes()
    xs, ys = axes[0], axes[1]
    iz = _nearest(axes[2], float(z), False)
    n_rows = 2 if sdf is not None else 1
    n_cols = len(slices)
    fig = Figure(figsize=(3.6 * n_cols + 0.8, 3.4 * n_rows), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    extent = (xs[0] - grid.steps[0] / 2, xs[-1] + grid.steps[0] / 2, ys[0] - grid.steps[1] / 2, ys[-1] + grid.steps[1] / 2)
    norm = None
    if sdf is not None:  # diverging colours centred on the zero level, full value range of the field
        from matplotlib.colors import TwoSlopeNorm

        lo, hi = float(np.min(sdf.values)), float(np.max(sdf.values))
        norm = TwoSlopeNorm(vcenter=0.0, vmin=min(lo, -1e-6), vmax=max(hi, 1e-6))
    images = []
    for c, (ir, ip, iy) in enumerate(slices):
        rpy = np.array([axes[3][ir], axes[4][ip], axes[5][iy]])
        d = rpy_to_matrix(rpy)[:, approach_axis]
        reach = mask[:, :, iz, ir, ip, iy]
        ax = fig.add_subplot(n_rows, n_cols, c + 1)
        u = np.full(X.shape, d[0])
        v = np.full(X.shape, d[1])
        vertical = math.hypot(d[0], d[1]) < 0.3  # approach mostly along z: markers, not stubby arrows
        for sel, colour in ((reach, "tab:green"), (~reach, "tab:red")):
            if np.any(sel) and vertical:
                ax.scatter(X[sel], Y[sel], c=colour, s=14, marker="v" if d[2] < 0 else "^")
            elif np.any(sel):
                ax.quiver(X[sel], Y[sel], u[sel], v[sel], color=colour, angles="xy", scale_units="xy",
                          scale=1.0 / (0.6 * min(grid.steps[0], grid.steps[1])), pivot="middle", width=0.012,
                          headwidth=3.0, headlength=3.5, headaxislength=3.0)
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
        ax.set_aspect("equal")
        ax.set_title(f"z={axes[2][iz]:.2f} m  rpy=({rpy[0]:.2f}, {rpy[1]:.2f}, {rpy[2]:.2f})", fontsize=8)
        ax.set_xlabel("x [m]", fontsize=8)
        ax.set_ylabel("y [m]", fontsize=8)
        ax.tick_params(labelsize=7)
        if sdf is not None:
            fx = np.linspace(xs[0], xs[-1], max(2, (len(xs) - 1) * upsample + 1))
            fy = np.linspace(ys[0], ys[-1], max(2, (len(ys) - 1) * upsample + 1))
            FX, FY = np.meshgrid(fx, fy, indexing="ij")
            q = np.column_stack([FX.ravel(), FY.ravel(), np.full(FX.size, axes[2][iz]), np.tile(rpy, (FX.size, 1))])
            F = np.asarray(sdf.query(q)).reshape(FX.shape)
            ax2 = fig.add_subplot(n_rows, n_cols, n_cols + c + 1)
            im = ax2.imshow(F.T, origin="lower", extent=(fx[0], fx[-1], fy[0], fy[-1]), cmap="RdYlGn",
                            norm=norm, interpolation="nearest")
            if F.min() < 0 < F.max():
                ax2.contour(FX, FY, F, levels=[0.0], colors="k", linewidths=1.2)
            ax2.set_aspect("equal")
            ax2.set_xlabel("x [m]", fontsize=8)
            ax2.set_ylabel("y [m]", fontsize=8)
            ax2.tick_params(labelsize=7)
            ax2.set_title("SDF (zero contour black)", fontsize=8)
            images.append((ax2, im))
    if images:
        cb = fig.colorbar(images[-1][1], ax=[a for a, _ in images], shrink=0.85, label="SDF [units of res_lin]")
        vmin, vmax = norm.vmin, norm.vmax  # type: ignore[union-attr]
        ticks = np.unique(np.round(np.r_[np.linspace(vmin, 0.0, 4), np.linspace(0.0, vmax, 3)], 1))
        cb.set_ticks(ticks[(ticks >= vmin) & (ticks <= vmax)])  # label both halves of the two-slope scale
    path = Path(path)
    fig.savefig(path, format="png")
    return path
