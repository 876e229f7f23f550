"""Images the viewer lays over the scene: the reachability cross-section at a height (the paper's Fig. 1 slice).

The slice is a horizontal plane of the robot's reachability SDF at height ``z`` (base frame, m), each pixel the
best value over every orientation of the grid (``max over roll, pitch, yaw``): green where some hand orientation
is reachable (value > 0), red where none is, fading out with the distance from the boundary, and a dark line on the
zero contour. The PNG is pixel-exact over ``extent`` (no axes), row 0 at the top = the largest y.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["slice_values", "reachability_slice_png"]


def slice_values(sdf: Any, z: float, resolution: float = 0.02) -> tuple[NDArray[np.float64], tuple[float, float, float, float]]:
    """Best SDF value over the grid's orientations on a horizontal plane.

    Args:
        sdf: a :class:`~reachgrasp.reachability.sdf.ReachabilitySDF`.
        z: height of the plane (m, base frame).
        resolution: pixel size (m).

    Returns:
        (values (ny, nx), row j at ``ymin + (j + 0.5) * resolution``; extent ``(xmin, xmax, ymin, ymax)`` of the
        pixels' edges, m, base frame: the grid's position box).
    """
    from reachgrasp.errors import ReachgraspError

    if not (np.isfinite(z) and np.isfinite(resolution) and resolution > 0):
        raise ReachgraspError("slice", f"z and resolution must be finite (resolution > 0), got z={z}, resolution={resolution}")
    g = sdf.grid
    axes = g.axes()
    x0, x1 = float(axes[0][0]), float(axes[0][-1])
    y0, y1 = float(axes[1][0]), float(axes[1][-1])
    nx = max(2, int(round((x1 - x0) / resolution)))
    ny = max(2, int(round((y1 - y0) / resolution)))
    xs = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
    ys = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
    R, P, Y = np.meshgrid(axes[3], axes[4], axes[5], indexing="ij")
    rpy = np.stack([R.ravel(), P.ravel(), Y.ravel()], axis=1)
    X, Yy = np.meshgrid(xs, ys, indexing="xy")
    out = np.empty((ny, nx))
    rows = max(1, 400_000 // (nx * len(rpy)))
    for j0 in range(0, ny, rows):
        xy = np.stack([X[j0:j0 + rows].ravel(), Yy[j0:j0 + rows].ravel()], axis=1)
        poses = np.empty((len(xy), len(rpy), 6))
        poses[:, :, 0] = xy[:, None, 0]
        poses[:, :, 1] = xy[:, None, 1]
        poses[:, :, 2] = z
        poses[:, :, 3:] = rpy[None]
        v = np.asarray(sdf.query(poses.reshape(-1, 6))).reshape(len(xy), len(rpy)).max(axis=1)
        out[j0:j0 + rows] = v.reshape(-1, nx)
    return out, (x0, x1, y0, y1)


def reachability_slice_png(sdf: Any, z: float, resolution: float = 0.02, alpha: float = 0.75) -> tuple[bytes, tuple[float, float, float, float]]:
    """The slice of :func:`slice_values` as an RGBA PNG and its extent (base frame, m)."""
    from matplotlib import colormaps
    from matplotlib.image import imsave

    v, extent = slice_values(sdf, z, resolution)
    scale = max(float(np.abs(v).max()), 1e-9)
    t = np.clip(0.5 + 0.5 * v / min(scale, 3.0), 0.0, 1.0)
    rgba = colormaps["RdYlGn"](t)
    rgba[..., 3] = alpha * np.clip(0.35 + 0.65 * np.abs(v) / min(scale, 3.0), 0.0, 1.0)
    pos = v > 0
    edge = np.zeros_like(pos)
    edge[:, 1:] |= pos[:, 1:] != pos[:, :-1]
    edge[1:, :] |= pos[1:, :] != pos[:-1, :]
    rgba[edge] = (0.1, 0.1, 0.1, 0.95)
    buf = io.BytesIO()
    imsave(buf, rgba, origin="lower", format="png")
    return buf.getvalue(), extent
