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
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.errors import ReachgraspError
# Re-exported for existing imports: numba, obstacle_cells, sdf_value_at_transform, the kernels tests call.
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
_BYTES_NAME = "reachgrasp.reachability.sdf-bytes"  # the "magic" entry of the blob's JSON header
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
    (kept so obstacles can be embedded again with :meth:`with_obstacles`). ``robot_name`` / ``robot_hash`` name the
    robot the field was built for (:attr:`reachgrasp.kinematics.robot.Robot.hash`); None when unknown.
    """

    def __init__(
        self,
        values: NDArray[np.floating],
        grid: GridSpec,
        mask: NDArray[np.bool_],
        params: SDFParams = SDFParams(),
        dtype: type = np.float32,
        *,
        robot_name: str | None = None,
        robot_hash: str | None = None,
    ) -> None:
        for name, val in (("robot_name", robot_name), ("robot_hash", robot_hash)):
            if val is not None and not isinstance(val, str):
                raise ValueError(f"{name} must be a string or None, got {val!r}")
        self.robot_name = robot_name
        self.robot_hash = robot_hash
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
        *,
        robot_name: str | None = None,
        robot_hash: str | None = None,
    ) -> "ReachabilitySDF":
        """Build from a boolean mask of ``grid.shape`` (True = reachable)."""
        values = signed_distance_grid(mask, grid, res_lin, res_rot, r, method, order)
        params = SDFParams(float(res_lin), float(res_rot), float(r), method, int(order))
        return cls(values, grid, mask, params, dtype, robot_name=robot_name, robot_hash=robot_hash)

    @classmethod
    def from_space(cls, space: Any, **kwargs: Any) -> "ReachabilitySDF":
        """Build from any object with ``.mask`` (bool, ``grid.shape``) and ``.grid`` (GridSpec), e.g. a ReachabilitySpace.

        The robot (``robot_name``, ``robot_hash``) is taken from the space when it has them (a
        :class:`~reachgrasp.reachability.space.ReachabilitySpace` does); ``kwargs`` go to :meth:`from_mask`.
        """
        for attr in ("mask", "grid"):
            if not hasattr(space, attr):
                raise ValueError(f"space has no '{attr}' attribute (need .mask and .grid)")
        kwargs.setdefault("robot_name", getattr(space, "robot_name", None))
        kwargs.setdefault("robot_hash", getattr(space, "robot_hash", None))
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
        [-pi/2, pi/2]. A pose with any NaN or infinite entry reads ``-inf`` (gradient 0): never reachable.
        """
        from reachgrasp.rotations import as_pose6

        raw = np.asarray(poses, dtype=np.float64)
        if raw.ndim == 1:
            raw = raw[None]
        if not ((raw.ndim == 2 and raw.shape[1] in (6, 7)) or (raw.ndim == 3 and raw.shape[1:] == (4, 4))):
            raise ValueError(f"poses must be N x 6, N x 7 or N x 4 x 4, got shape {np.shape(poses)}")
        bad = None  # (N,) rows with a NaN/inf entry; the per-row test only runs when the cheap global one fails
        if not np.isfinite(raw).all():
            bad = ~np.all(np.isfinite(raw), axis=tuple(range(1, raw.ndim)))
            if raw.shape[-1] != 6:  # N x 6 goes to the kernels as is (they give -inf)
                raw = raw.copy()
                raw[bad] = np.eye(4) if raw.ndim == 3 else (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
        p = np.ascontiguousarray(as_pose6(raw), dtype=np.float64)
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
        if bad is not None:
            out[bad] = -np.inf
            if return_gradient:
                grad[bad] = 0.0
        return (out, grad) if return_gradient else out

    def __call__(self, poses: ArrayLike) -> NDArray[np.float64]:
        return self.query(poses)  # type: ignore[return-value]

    # -- obstacles ------------------------------------------------------------------------------------
    def with_obstacles(self, obstacles: Sequence[Any], hand_radius: float = 0.0, mode: str = "paper", **kwargs: Any) -> "ReachabilitySDF":
        """New field from this field's mask with obstacles embedded (see :func:`embed_obstacles`), same settings."""
        mask = embed_obstacles(self.mask, self.grid, obstacles, hand_radius, mode, **kwargs)  # type: ignore[arg-type]
        p = self.params
        return ReachabilitySDF.from_mask(
            mask, self.grid, p.res_lin, p.res_rot, p.r, p.method, p.order, self._values.dtype.type,  # type: ignore[arg-type]
            robot_name=self.robot_name, robot_hash=self.robot_hash,
        )

    # -- persistence ----------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write a compressed .npz (values, packed mask, grid, params, robot name and hash); returns the path."""
        path = Path(path)
        meta = {
            "format": _FORMAT, "grid": self.grid.to_dict(), "params": self.params.to_dict(),
            "robot": {"name": self.robot_name, "hash": self.robot_hash},
        }  # fmt: skip
        np.savez_compressed(
            path,
            values=self._values,
            mask_bits=np.packbits(self.mask.ravel()),
            meta=np.array(json.dumps(meta)),
        )
        return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")

    @classmethod
    def load(cls, path: str | Path, robot: Any = None) -> "ReachabilitySDF":
        """Read a file written by :meth:`save`.

        Args:
            path: the .npz file.
            robot: if given (a :class:`~reachgrasp.kinematics.robot.Robot`), refuse a field recorded for another
                robot (name or :attr:`~reachgrasp.kinematics.robot.Robot.hash` differ). Files written before the
                robot was recorded load with ``robot_name = robot_hash = None`` and are not checked.

        Raises:
            ReachgraspError: field "sdf", the reason names the file and what is wrong with it.
        """
        path = Path(path)
        if not path.is_file():
            raise ReachgraspError("sdf", f"SDF file not found: {path}")
        try:
            z = np.load(path, allow_pickle=False)
        except Exception as e:
            raise ReachgraspError("sdf", f"{path}: not a readable .npz file ({type(e).__name__})") from None
        with z:
            missing = [k for k in ("values", "mask_bits", "meta") if k not in z.files]
            if missing:
                raise ReachgraspError("sdf", f"{path}: not a reachability SDF file (missing {missing})")
            try:
                meta = json.loads(str(z["meta"]))
                values = z["values"]
                bits = z["mask_bits"]
            except Exception as e:
                raise ReachgraspError("sdf", f"{path}: corrupt SDF file ({e})") from None
        if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
            got = meta.get("format") if isinstance(meta, dict) else None
            raise ReachgraspError("sdf", f"{path}: unknown format {got!r}, expected {_FORMAT!r}")
        try:
            grid = GridSpec.from_dict(meta["grid"])
            mask = np.unpackbits(bits, count=grid.n_poses).astype(bool).reshape(grid.shape)
            params = SDFParams(**meta["params"])
            rob = meta.get("robot") or {}
            name, rhash = rob.get("name"), rob.get("hash")
            sdf = cls(values, grid, mask, params, values.dtype.type, robot_name=name, robot_hash=rhash)
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise ReachgraspError("sdf", f"{path}: corrupt SDF metadata ({e})") from None
        sdf._check_robot(robot, f"{path}: ")
        return sdf

    def _check_robot(self, robot: Any, where: str = "") -> None:
        """ReachgraspError if ``robot`` is given and the field is recorded for another robot (name or hash)."""
        if robot is None:
            return
        name_bad = self.robot_name is not None and self.robot_name != robot.name
        hash_bad = self.robot_hash is not None and self.robot_hash != robot.hash
        if name_bad or hash_bad:
            raise ReachgraspError(
                "sdf",
                f"{where}the field was built for robot {self.robot_name!r} (hash {self.robot_hash}), not for "
                f"{robot.name!r} (hash {robot.hash}); rebuild it from that robot's reachability space",
            )

    def digest(self) -> str:
        """The base-field digest: sha256 hex of (bytes-format version, grid, SDF parameters, mask bits).

        The values follow from these, so equal digests mean equal fields (for cache keys). The robot is not
        covered: key on ``robot_hash`` as well where fields of several robots meet.
        """
        p = self.params
        head = {
            "version": BYTES_VERSION, "grid": self.grid.to_dict(),
            "params": {"res_lin": float(p.res_lin), "res_rot": float(p.res_rot), "r": float(p.r),
                       "method": str(p.method), "order": int(p.order)},
        }  # fmt: skip
        h = hashlib.sha256(json.dumps(head, sort_keys=True, separators=(",", ":")).encode())
        h.update(np.packbits(self.mask.ravel()).tobytes())
        return h.hexdigest()

    def to_bytes(self, level: int = 3) -> bytes:
        """The field as a compact pickle-free blob (for caches and the wire); read back with :meth:`from_bytes`.

        Layout: :data:`BYTES_MAGIC`, the header length (uint32 little-endian), a JSON header (magic, format
        version, grid, SDF parameters, robot name and hash, value dtype, shape, section sizes, sha256 of the
        payload), then the payload: one zstd frame (``level``) of the values (C order, the field's dtype, float32
        by default) followed by the mask as packed bits (``numpy.packbits``, C order). About 0.25 MB for the
        paper grid.
        """
        import zstandard

        vals = np.ascontiguousarray(self._values)
        bits = np.packbits(self.mask.ravel())
        raw = vals.tobytes() + bits.tobytes()
        payload = zstandard.ZstdCompressor(level=level).compress(raw)
        header = {
            "magic": _BYTES_NAME, "version": BYTES_VERSION, "grid": self.grid.to_dict(),
            "params": self.params.to_dict(), "robot_name": self.robot_name, "robot_hash": self.robot_hash,
            "dtype": vals.dtype.name, "shape": list(vals.shape), "values_bytes": vals.nbytes,
            "mask_bytes": bits.nbytes, "payload_bytes": len(payload),
            "payload_sha256": hashlib.sha256(payload).hexdigest(),
        }  # fmt: skip
        hb = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
        return BYTES_MAGIC + struct.pack("<I", len(hb)) + hb + payload

    @classmethod
    def from_bytes(cls, data: bytes | bytearray | memoryview, robot: Any = None) -> "ReachabilitySDF":
        """Read a blob written by :meth:`to_bytes`; values and mask come back bit-identical.

        Args:
            data: the blob.
            robot: if given, refuse a field recorded for another robot (as :meth:`load`).

        Raises:
            ReachgraspError: field "sdf": not such a blob, unknown format version, corrupt header or payload
                (sha256 mismatch), or built for another robot.
        """
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise ReachgraspError("sdf", f"expected bytes, got {type(data).__name__}")
        buf = memoryview(data).cast("B")
        n0 = len(BYTES_MAGIC) + 4
        if len(buf) < n0 or bytes(buf[: len(BYTES_MAGIC)]) != BYTES_MAGIC:
            raise ReachgraspError("sdf", "not a reachability SDF blob (bad magic)")
        (hlen,) = struct.unpack("<I", buf[len(BYTES_MAGIC) : n0])
        if len(buf) < n0 + hlen:
            raise ReachgraspError("sdf", "truncated SDF blob (header)")
        try:
            header = json.loads(bytes(buf[n0 : n0 + hlen]).decode())
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ReachgraspError("sdf", f"corrupt SDF blob header ({e})") from None
        if not isinstance(header, dict) or header.get("magic") != _BYTES_NAME:
            raise ReachgraspError("sdf", "not a reachability SDF blob (header magic)")
        if header.get("version") != BYTES_VERSION:
            raise ReachgraspError(
                "sdf", f"unknown SDF blob format version {header.get('version')!r} (this reader knows {BYTES_VERSION})"
            )
        payload = bytes(buf[n0 + hlen :])
        try:
            sizes_ok = len(payload) == int(header["payload_bytes"])
            digest_ok = hashlib.sha256(payload).hexdigest() == header["payload_sha256"]
        except (KeyError, TypeError, ValueError) as e:
            raise ReachgraspError("sdf", f"corrupt SDF blob header ({e})") from None
        if not (sizes_ok and digest_ok):
            raise ReachgraspError("sdf", "corrupt SDF blob payload (size or sha256 digest mismatch)")
        import zstandard

        try:
            grid = GridSpec.from_dict(header["grid"])
            dtype = np.dtype(header["dtype"])
            if dtype not in (np.float32, np.float64):
                raise ValueError(f"value dtype {dtype} is not float32 or float64")
            shape = tuple(int(x) for x in header["shape"])
            if shape != tuple(grid.shape):
                raise ValueError(f"shape {shape} does not match the grid shape {tuple(grid.shape)}")
            nv, nm = int(header["values_bytes"]), int(header["mask_bytes"])
            if nv != grid.n_poses * dtype.itemsize or nm != (grid.n_poses + 7) // 8:
                raise ValueError("section sizes do not match the grid")
            if zstandard.frame_content_size(payload) not in (-1, nv + nm):
                raise ValueError("the zstd frame's content size does not match the header")
            raw = zstandard.ZstdDecompressor().decompress(payload, max_output_size=nv + nm)
            if len(raw) != nv + nm:
                raise ValueError(f"payload holds {len(raw)} bytes, expected {nv + nm}")
            values = np.frombuffer(raw, dtype=dtype, count=grid.n_poses).reshape(shape)
            bits = np.frombuffer(raw, dtype=np.uint8, offset=nv, count=nm)
            mask = np.unpackbits(bits, count=grid.n_poses).astype(bool).reshape(shape)
            params = SDFParams(**header["params"])
            sdf = cls(values, grid, mask, params, dtype.type, robot_name=header.get("robot_name"),
                      robot_hash=header.get("robot_hash"))
        except (KeyError, TypeError, ValueError, zstandard.ZstdError) as e:
            raise ReachgraspError("sdf", f"corrupt SDF blob ({e})") from None
        sdf._check_robot(robot)
        return sdf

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
            "robot_name": self.robot_name,
            "robot_hash": self.robot_hash,
        }


def classify(sdf: ReachabilitySDF, poses: ArrayLike) -> NDArray[np.bool_]:
    """(N,) True where the field says reachable (value > 0)."""
    return sdf.query(poses) > 0.0  # type: ignore[operator]


