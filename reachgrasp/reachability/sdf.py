"""Reachability signed distance field (SDF) on the 6-D pose grid: the field, its generation and persistence.

Metric (the paper's): a pose difference ``(dxyz, drpy)`` has length
``sqrt(|dxyz / res_lin|^2 + r * |drpy / res_rot|^2)``, so the field is dimensionless: 1.0 is one ``res_lin`` of
translation, or one ``res_rot / sqrt(r)`` of rotation. One grid step along axis ``i`` is ``metric_steps[i]`` units
(``step / res_lin`` in position, ``sqrt(r) * step / res_rot`` in angle). Angle axes that cover a full turn are
periodic (``GridSpec.periodic``).

Sign: POSITIVE inside the reachable region, negative outside, zero on the boundary half-way between a reachable
and an unreachable cell.

Half-cell conventions of the two generators:

* ``method="edt"`` (default): exact. Each cell is a voxel (a box one step wide, centred on its sample); the value at
  a cell centre is the exact metric distance to the nearest voxel of the opposite class, i.e. to the boundary of
  the union of reachable voxels. For the nearest opposite cell ``k`` steps away along one axis this is the
  centre-to-centre distance minus half a step, ``(k - 1/2) * metric_step``; diagonally it is the distance to the
  nearest face/corner of that voxel. Computed by a separable Felzenszwalb-Huttenlocher lower envelope per axis:
  the 1-D kernel ``step^2 * max(|k| - 1/2, 0)^2`` equals the min of the parabola envelope evaluated at ``p - 1/2``
  and ``p + 1/2`` (and the cell itself), so every pass is exact; periodic lines are padded with n/2 + 1 wrapped
  samples per side (exact: the nearest periodic image is at most n/2 away). Lines of <= 8 cells use a direct
  O(n^2) minimum instead of the envelope (same result, less overhead). This equals the simpler
  "centre-to-centre EDT minus half a cell" only for axis-aligned neighbours on unit steps; it stays right for
  unequal steps (the paper grid's roll step is 4 units, so a roll neighbour's boundary is 2 units away, not 0.5).
* ``method="fmm"`` (the paper's, scikit-fmm): ``phi = +0.5`` on reachable and ``-0.5`` on unreachable cells, so the
  zero level sits half-way between neighbours, ``dx = metric_steps``. First/second-order fast marching
  over-estimates distances in 6-D (median 1.2-1.35x for order 1); it is kept as the reference method.

Degenerate masks (no reachable cell, or all reachable) have no boundary; the field is then the constant
``-cap`` / ``+cap`` with ``cap`` the metric length of the grid box diagonal, and a warning is issued.

Lookup (:meth:`ReachabilitySDF.query`) is 6-D multilinear interpolation over the 64 corners of the cell; angles
wrap on periodic axes. Outside the grid box (beyond the first/last sample of a non-periodic axis) the value is
``min(v_edge, 0) - d_box`` where ``v_edge`` is the value at the nearest point of the box and ``d_box > 0`` its metric
distance: strictly negative and decreasing away from the grid, so no pose outside the grid looks reachable. A pose
with a NaN or infinite coordinate reads ``-inf`` (the limit of that rule), with gradient 0.

Persistence: :meth:`ReachabilitySDF.save` / :meth:`~ReachabilitySDF.load` write and read ``.npz`` files;
:meth:`~ReachabilitySDF.to_bytes` / :meth:`~ReachabilitySDF.from_bytes` a compact pickle-free blob (JSON header +
zstd payload) for caches and the wire. Both record the robot the field was built for (name and
:attr:`reachgrasp.kinematics.robot.Robot.hash`) and refuse to load a field for another robot when one is given.

The array kernels live in :mod:`reachgrasp.reachability._sdf_kernels`, obstacle embedding in
:mod:`reachgrasp.reachability.embedding` (both re-exported here).
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.errors import ReachgraspError
from reachgrasp.reachability._sdf_kernels import HAVE_NUMBA, _edt_signed, _query_numpy, numba
from reachgrasp.reachability.embedding import _check_mask, embed_obstacles, obstacle_cells
from reachgrasp.reachability.grid import GridSpec

if HAVE_NUMBA:
    from reachgrasp.reachability._sdf_kernels import (
        _gather_rows,
        _query_numba,
        _scatter_rows,
        _xyz_bucket_order,
        sdf_value_at_transform,
    )

__all__ = [
    "ReachabilitySDF",
    "SDFParams",
    "metric_steps",
    "signed_distance_grid",
    "embed_obstacles",
    "obstacle_cells",
    "classify",
    "HAVE_NUMBA",
]

Method = Literal["edt", "fmm"]
_FORMAT = "reachgrasp.reachability.sdf/1"  # .npz files (save/load)
BYTES_MAGIC = b"RGSDF\n"
"""First bytes of a :meth:`ReachabilitySDF.to_bytes` blob."""
BYTES_VERSION = 1
"""Format version of :meth:`ReachabilitySDF.to_bytes` blobs, also part of :meth:`ReachabilitySDF.digest`."""
_warned_no_numba = False


def _warn_no_numba(what: str) -> None:
    global _warned_no_numba
    if not _warned_no_numba:
        warnings.warn(f"numba is not installed: {what} uses the numpy fallback (same result, much slower)", stacklevel=3)
        _warned_no_numba = True


# =============================================================================================================
# metric and generation
# =============================================================================================================
def metric_steps(grid: GridSpec, res_lin: float = 0.10, res_rot: float = math.pi / 4, r: float = 1.0) -> NDArray[np.float64]:
    """(6,) length of one grid step along each axis in SDF units: ``step/res_lin`` or ``sqrt(r)*step/res_rot``."""
    for name, v in (("res_lin", res_lin), ("res_rot", res_rot), ("r", r)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    s = np.asarray(grid.steps, dtype=np.float64)
    a = np.empty(6)
    a[:3] = s[:3] / res_lin
    a[3:] = math.sqrt(r) * s[3:] / res_rot
    return a


def _degenerate_cap(grid: GridSpec, a: NDArray[np.float64]) -> float:
    """Metric length of the grid box diagonal (the constant used for degenerate masks)."""
    return float(np.sqrt(np.sum((np.asarray(grid.shape) * a) ** 2)))


def _fmm_signed(mask: NDArray[np.bool_], a: NDArray[np.float64], periodic: Sequence[bool], order: int) -> NDArray[np.float64]:
    import skfmm

    phi = np.where(mask, 0.5, -0.5)
    return np.asarray(skfmm.distance(phi, dx=tuple(float(x) for x in a), periodic=tuple(periodic), order=order))


def signed_distance_grid(
    mask: NDArray[np.bool_],
    grid: GridSpec,
    res_lin: float = 0.10,
    res_rot: float = math.pi / 4,
    r: float = 1.0,
    method: Method = "edt",
    order: int = 1,
) -> NDArray[np.float64]:
    """Signed distance (SDF units, positive reachable) at every cell of a boolean 6-D mask; float64."""
    mask = _check_mask(mask, grid)
    a = metric_steps(grid, res_lin, res_rot, r)
    if method not in ("edt", "fmm"):
        raise ValueError(f"method must be 'edt' or 'fmm', got {method!r}")
    if order not in (1, 2):
        raise ValueError(f"order must be 1 or 2, got {order!r}")
    n_in = int(np.count_nonzero(mask))
    if n_in == 0 or n_in == mask.size:
        cap = _degenerate_cap(grid, a)
        what = "no reachable cell" if n_in == 0 else "every cell reachable"
        warnings.warn(
            f"reachability mask is degenerate ({what}): there is no boundary, the SDF is the constant "
            f"{'-' if n_in == 0 else '+'}{cap:.3g} (grid diagonal in SDF units)",
            stacklevel=2,
        )
        return np.full(mask.shape, cap if n_in else -cap)
    if method == "fmm":
        return _fmm_signed(mask, a, grid.periodic, order)
    if not HAVE_NUMBA:
        _warn_no_numba("the EDT")
    return _edt_signed(mask, a, grid.periodic, HAVE_NUMBA)


SORT_MIN_QUERIES = 16384
"""Batched lookups of at least this many poses on a field larger than ``SORT_MIN_FIELD_BYTES`` are evaluated in
(x, y, z)-cell order: the 64 corners of neighbouring queries then share cache lines. On the 21.6 M-cell dense grid
(86 MB) this turned random-pose lookups from cache-miss bound (~2 M/s) into ~4-8 M/s; small fields fit in cache and
skip the sort."""
SORT_MIN_FIELD_BYTES = 16 * 2**20


# =============================================================================================================
# the field
# =============================================================================================================
@dataclass(frozen=True)
class SDFParams:
    """Metric and generator settings of a field (see the module docstring)."""

    res_lin: float = 0.10
    res_rot: float = math.pi / 4
    r: float = 1.0
    method: str = "edt"
    order: int = 1

    def to_dict(self) -> dict[str, Any]:
        return {"res_lin": self.res_lin, "res_rot": self.res_rot, "r": self.r, "method": self.method, "order": self.order}


class ReachabilitySDF:
    """Signed distance (SDF units, positive = reachable) on a :class:`GridSpec`, with fast 6-D lookup.

    ``values`` has ``grid.shape``; stored as float32 by default (halves memory; ~1e-6 relative rounding), the
    interpolation always accumulates in float64. ``mask`` is the boolean reachability the field was built from
    (kept so obstacles can be embedded again with :meth:`with_obstacles`).
    """

    def __init__(
        self,
        values: NDArray[np.floating],
        grid: GridSpec,
        mask: NDArray[np.bool_],
        params: SDFParams = SDFParams(),
        dtype: type = np.float32,
    ) -> None:
        v = np.ascontiguousarray(values, dtype=dtype)
        if v.shape != tuple(grid.shape):
            raise ValueError(f"values shape {v.shape} does not match the grid shape {tuple(grid.shape)}")
        if not np.all(np.isfinite(v)):
            raise ValueError("values contain non-finite entries")
        self._values = v
        self._values.setflags(write=False)
        self._flat = self._values.reshape(-1)
        self.grid = grid
        self.mask = _check_mask(mask, grid)
        self.params = params
        self._a = metric_steps(grid, params.res_lin, params.res_rot, params.r)

    # -- construction ------------------------------------------------------------------------------------
    @classmethod
    def from_mask(
        cls,
        mask: NDArray[np.bool_],
        grid: GridSpec,
        res_lin: float = 0.10,
        res_rot: float = math.pi / 4,
        r: float = 1.0,
        method: Method = "edt",
        order: int = 1,
        dtype: type = np.float32,
    ) -> "ReachabilitySDF":
        """Build from a boolean mask of ``grid.shape`` (True = reachable)."""
        values = signed_distance_grid(mask, grid, res_lin, res_rot, r, method, order)
        return cls(values, grid, mask, SDFParams(float(res_lin), float(res_rot), float(r), method, int(order)), dtype)

    @classmethod
    def from_space(cls, space: Any, **kwargs: Any) -> "ReachabilitySDF":
        """Build from any object with ``.mask`` (bool, ``grid.shape``) and ``.grid`` (GridSpec), e.g. a ReachabilitySpace."""
        for attr in ("mask", "grid"):
            if not hasattr(space, attr):
                raise ValueError(f"space has no '{attr}' attribute (need .mask and .grid)")
        return cls.from_mask(np.asarray(space.mask), space.grid, **kwargs)

    # -- properties ------------------------------------------------------------------------------------
    @property
    def values(self) -> NDArray[np.floating]:
        """Read-only field at the grid cells, shape ``grid.shape``."""
        return self._values

    @property
    def metric_steps(self) -> NDArray[np.float64]:
        return self._a.copy()

    def __repr__(self) -> str:
        p = self.params
        return (
            f"ReachabilitySDF(shape={tuple(self.grid.shape)}, method={p.method!r}, res_lin={p.res_lin}, "
            f"res_rot={p.res_rot:.4g}, r={p.r}, reachable={int(self.mask.sum())}/{self.mask.size})"
        )

    # -- lookup ---------------------------------------------------------------------------------------
    def query(
        self, poses: ArrayLike, return_gradient: bool = False, backend: Literal["auto", "numba", "numpy"] = "auto"
    ) -> NDArray[np.float64] | tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Signed distance of poses in the robot base frame.

        ``poses``: N x 6 (x y z roll pitch yaw; m, rad), N x 7 (xyz + quaternion xyzw) or N x 4 x 4. Returns (N,)
        float64 in SDF units; with ``return_gradient`` also the (N, 6) gradient in SDF units per metre (x, y, z)
        and per radian (roll, pitch, yaw). 4x4 / quaternion inputs are converted to RPY with pitch in
        [-pi/2, pi/2].
        """
        from reachgrasp.rotations import as_pose6

        p = np.ascontiguousarray(as_pose6(poses), dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 6:
            raise ValueError(f"poses must be N x 6, N x 7 or N x 4 x 4, got shape {np.shape(poses)}")
        if not np.all(np.isfinite(p)):
            raise ValueError("poses contain non-finite values")
        use_numba = backend == "numba" or (backend == "auto" and HAVE_NUMBA)
        if backend == "numba" and not HAVE_NUMBA:
            raise RuntimeError("backend='numba' requested but numba is not installed")
        if backend == "auto" and not HAVE_NUMBA:
            _warn_no_numba("SDF lookup")
        shape = np.asarray(self.grid.shape, dtype=np.int64)
        mins = np.asarray(self.grid.mins, dtype=np.float64)
        steps = np.asarray(self.grid.steps, dtype=np.float64)
        per = np.asarray(self.grid.periodic, dtype=np.bool_)
        if use_numba:
            out = np.empty(len(p))
            grad = np.empty((len(p), 6)) if return_gradient else np.empty((0, 6))
            if len(p) >= SORT_MIN_QUERIES and self._flat.nbytes >= SORT_MIN_FIELD_BYTES:
                order = _xyz_bucket_order(p, mins, steps, shape)
                o_out, o_grad = np.empty(len(p)), np.empty_like(grad)
                _query_numba(self._flat, shape, mins, steps, self._a, per, _gather_rows(p, order), return_gradient, o_out, o_grad)
                _scatter_rows(o_out[:, None], order, out[:, None])
                if return_gradient:
                    _scatter_rows(o_grad, order, grad)
            else:
                _query_numba(self._flat, shape, mins, steps, self._a, per, p, return_gradient, out, grad)
        else:
            out, grad = _query_numpy(self._flat, shape, mins, steps, self._a, per, p, return_gradient)
        return (out, grad) if return_gradient else out

    def __call__(self, poses: ArrayLike) -> NDArray[np.float64]:
        return self.query(poses)  # type: ignore[return-value]

    # -- obstacles ------------------------------------------------------------------------------------
    def with_obstacles(self, obstacles: Sequence[Any], hand_radius: float = 0.0, mode: str = "paper", **kwargs: Any) -> "ReachabilitySDF":
        """New field from this field's mask with obstacles embedded (see :func:`embed_obstacles`), same settings."""
        mask = embed_obstacles(self.mask, self.grid, obstacles, hand_radius, mode, **kwargs)
        p = self.params
        return ReachabilitySDF.from_mask(mask, self.grid, p.res_lin, p.res_rot, p.r, p.method, p.order, self._values.dtype.type)  # type: ignore[arg-type]

    # -- persistence ----------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write a compressed .npz (values, packed mask, grid, params)."""
        path = Path(path)
        meta = {"format": _FORMAT, "grid": self.grid.to_dict(), "params": self.params.to_dict()}
        np.savez_compressed(
            path,
            values=self._values,
            mask_bits=np.packbits(self.mask.ravel()),
            meta=np.array(json.dumps(meta)),
        )
        return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")

    @classmethod
    def load(cls, path: str | Path) -> "ReachabilitySDF":
        """Read a file written by :meth:`save`; errors say what is wrong with the file."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"SDF file not found: {path}")
        try:
            z = np.load(path, allow_pickle=False)
        except Exception as e:
            raise ValueError(f"{path}: not a readable .npz file ({type(e).__name__})") from None
        with z:
            missing = [k for k in ("values", "mask_bits", "meta") if k not in z.files]
            if missing:
                raise ValueError(f"{path}: not a reachability SDF file (missing {missing})")
            try:
                meta = json.loads(str(z["meta"]))
                values = z["values"]
                bits = z["mask_bits"]
            except Exception as e:
                raise ValueError(f"{path}: corrupt SDF file ({e})") from None
        if meta.get("format") != _FORMAT:
            raise ValueError(f"{path}: unknown format {meta.get('format')!r}, expected {_FORMAT!r}")
        try:
            grid = GridSpec.from_dict(meta["grid"])
            mask = np.unpackbits(bits, count=grid.n_poses).astype(bool).reshape(grid.shape)
            params = SDFParams(**meta["params"])
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{path}: corrupt SDF metadata ({e})") from None
        return cls(values, grid, mask, params, values.dtype.type)

    def info(self) -> dict[str, Any]:
        """Summary numbers (JSON-friendly)."""
        v = self._values
        return {
            "shape": list(self.grid.shape),
            "cells": int(v.size),
            "reachable_cells": int(self.mask.sum()),
            "grid": self.grid.to_dict(),
            "periodic": list(self.grid.periodic),
            "params": self.params.to_dict(),
            "metric_steps": self._a.tolist(),
            "dtype": str(v.dtype),
            "min": float(v.min()),
            "max": float(v.max()),
            "positive_cells": int(np.count_nonzero(v > 0)),
            "bytes": int(v.nbytes),
        }


def classify(sdf: ReachabilitySDF, poses: ArrayLike) -> NDArray[np.bool_]:
    """(N,) True where the field says reachable (value > 0)."""
    return sdf.query(poses) > 0.0  # type: ignore[operator]


