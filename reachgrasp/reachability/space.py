"""The offline 6-D reachability space: which grid poses of the ee (base frame) have a collision-free IK solution.

Build: the grid is split into chunks of consecutive flat (C-order) cell indices. A chunk is a pure
function of (robot hash, grid hash, chunk size, chunk index, IK settings hash) and is seeded by its
index, so it can run anywhere (:func:`build_chunk`) and is cached on disk under that key
(atomic temp-file + rename): a re-run skips finished chunks and an interrupted build resumes.
Inside a chunk, unsolved cells are seeded from already-solved neighbouring cells before random restarts.

File: one ``.npz`` (``FORMAT_VERSION``) with the mask bit-packed (``np.packbits``), the grid spec,
robot name + hash + planning joints, IK settings, project version, build time, per-cell reason
codes and the float32 joint solution of every reachable cell. A *labels-only* file
(``save(..., labels_only=True)``, meta ``labels_only``) keeps just the packed mask and the metadata: what the
reachability SDF needs, at 1 bit per pose (the dense Fetch grid: 2.7 MB instead of ~90 MB); its space has no
joint solutions (``has_solutions`` False) and no reason codes.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable

import numpy as np

from reachgrasp.errors import ReachgraspError
from numpy.typing import ArrayLike, NDArray

from reachgrasp import __version__
from reachgrasp.data import cache_dir as _data_cache_dir
from reachgrasp.reachability.grid import GridSpec
from reachgrasp.kinematics.ik import IKResult, IKSettings, IKSolver, Reason
from reachgrasp.rotations import as_pose6, as_transforms

if TYPE_CHECKING:  # pragma: no cover
    from reachgrasp.kinematics.robot import Robot

__all__ = [
    "FORMAT_VERSION",
    "ChunkResult",
    "ReachabilitySpace",
    "ReachabilityFileError",
    "build_chunk",
    "build_reachability",
    "chunk_key",
    "robot_hash",
    "default_chunk_size",
    "DEFAULT_BUILD_SETTINGS",
]

FORMAT_VERSION = 1
ALGO_VERSION = 2  # bump when build_chunk's algorithm changes (invalidates cached chunks)
DEFAULT_BUILD_SETTINGS = IKSettings()


def _chmod_default(path: str) -> None:
    """mkstemp creates files 0600; give them the usual umask-based mode."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


class ReachabilityFileError(ReachgraspError):
    """A reachability file is unreadable, of an unknown format version, or does not match the robot/grid."""

    def __init__(self, message: str, field: str = "space") -> None:
        super().__init__(field, message, message)


def robot_hash(robot: "Robot") -> str:
    """Alias of :attr:`reachgrasp.kinematics.robot.Robot.hash`, the robot hash spaces are keyed on (what decides
    reachability: URDF, SRDF, collision meshes, base/ee frame, planning joints, fixed joints, collision settings
    and the static environment)."""
    return robot.hash


def default_chunk_size(grid: GridSpec, target: int = 5000) -> int:
    """Chunks of whole orientation blocks (so neighbours in position share a chunk), about ``target`` cells."""
    inner = int(np.prod(grid.shape[2:]))  # whole z columns if they are not too long
    if inner > 1.5 * target:
        inner = int(np.prod(grid.shape[3:]))
    return inner * max(1, int(round(target / inner)))


def chunk_key(robot: "Robot", grid: GridSpec, chunk_size: int, chunk_index: int, settings: IKSettings) -> str:
    """Cache key of one chunk (also its file name stem)."""
    return f"{robot.name}-{robot_hash(robot)}-{grid.hash}-c{chunk_size}-{settings.hash}-a{ALGO_VERSION}-{chunk_index:06d}"


@dataclass
class ChunkResult:
    """Result of one chunk: cells ``[start, stop)``; ``q`` (n_reachable, n_dof) float32 for the True cells in order."""

    chunk_index: int
    start: int
    stop: int
    reachable: NDArray[np.bool_]
    reason: NDArray[np.int8]
    q: NDArray[np.float32]
    seconds: float = 0.0
    n_iterations: int = 0

    def save(self, path: Path) -> None:
        """Atomic write (temp file in the same directory, then rename)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp.npz")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, chunk_index=self.chunk_index, start=self.start, stop=self.stop,
                         reachable=np.packbits(self.reachable), n=len(self.reachable), reason=self.reason,
                         q=self.q, seconds=self.seconds, n_iterations=self.n_iterations)  # fmt: skip
            _chmod_default(tmp)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise

    @classmethod
    def load(cls, path: Path) -> "ChunkResult":
        with np.load(path, allow_pickle=False) as z:
            n = int(z["n"])
            return cls(int(z["chunk_index"]), int(z["start"]), int(z["stop"]),
                       np.unpackbits(z["reachable"], count=n).astype(bool), z["reason"].copy(), z["q"].copy(),
                       float(z["seconds"]), int(z["n_iterations"]))  # fmt: skip


# -- one chunk -------------------------------------------------------------------------------------
def _neighbours(grid: GridSpec, flat: NDArray[np.int64]) -> NDArray[np.int64]:
    """(n, 12) flat indices of the +-1 neighbours along each axis (periodic axes wrap; -1 outside)."""
    shape = np.asarray(grid.shape)
    sub = np.stack(np.unravel_index(flat, grid.shape), axis=1)
    out = np.full((len(flat), 12), -1, dtype=np.int64)
    col = 0
    for ax in (2, 5, 4, 1, 0, 3):  # z and yaw first: usually the closest joint solutions
        for d in (-1, 1):
            s = sub.copy()
            s[:, ax] += d
            if grid.periodic[ax]:
                s[:, ax] %= shape[ax]
            ok = (s[:, ax] >= 0) & (s[:, ax] < shape[ax])
            out[ok, col] = np.ravel_multi_index(tuple(s[ok].T), grid.shape)
            col += 1
    return out


def _neighbour_seeds(
    nb: NDArray[np.int64], start: int, stop: int, res: IKResult, fresh: NDArray[np.bool_], todo: NDArray[np.int64]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """For unsolved cells in ``todo`` (local indices), the solution of a neighbour solved in the last round."""
    idx = todo[~res.success[todo]]
    if len(idx) == 0:
        return idx, np.zeros((0, res.q.shape[1]))
    loc = nb[idx] - start
    inside = (nb[idx] >= start) & (nb[idx] < stop)
    locc = np.where(inside, loc, 0)
    usable = inside & fresh[locc]
    has = usable.any(axis=1)
    first = np.argmax(usable, axis=1)
    src = locc[np.arange(len(idx)), first]
    return idx[has], res.q[src[has]]


def solve_cells(
    solver: IKSolver, grid: GridSpec, start: int, stop: int, rng: np.random.Generator, neighbour_rounds: int = 2
) -> IKResult:
    """Collision-free IK of grid cells ``[start, stop)``: mid-range start, neighbour seeds, random restarts."""
    flat = np.arange(start, stop, dtype=np.int64)
    T = as_transforms(grid.poses(flat))
    n = len(flat)
    res = IKResult.empty(n, solver.n_dof)
    reach = solver.in_reach(T)
    res.reason[~reach] = Reason.OUT_OF_REACH
    todo = np.flatnonzero(reach)
    nb = _neighbours(grid, flat[todo]) if neighbour_rounds else None
    nb_full = np.full((n, 12), -1, dtype=np.int64)
    if nb is not None:
        nb_full[todo] = nb

    def neighbour_pass(before: NDArray[np.bool_]) -> None:
        for _ in range(neighbour_rounds):
            fresh = res.success & ~before
            if not fresh.any():
                return
            before = res.success.copy()
            idx, seeds = _neighbour_seeds(nb_full, start, stop, res, fresh, todo)
            solver.attempt(T, seeds, res, idx)

    before = res.success.copy()
    solver.attempt(T, np.broadcast_to(solver.mid_seed(), (len(todo), solver.n_dof)).copy(), res, todo)
    if neighbour_rounds:
        neighbour_pass(before)
    for _ in range(solver.settings.restarts):
        idx = todo[~res.success[todo]]
        if len(idx) == 0:
            break
        before = res.success.copy()
        solver.attempt(T, solver.random_seeds(len(idx), rng), res, idx)
        if neighbour_rounds:
            neighbour_pass(before)
    return res


def _robot(robot_or_name: "Robot | str", group: str | None) -> "Robot":
    from reachgrasp.kinematics.robot import Robot

    if not isinstance(robot_or_name, str):
        return robot_or_name
    return Robot.load(robot_or_name, group=group)


def build_chunk(
    robot: "Robot | str",
    grid: GridSpec,
    chunk_index: int,
    settings: IKSettings | None = None,
    chunk_size: int | None = None,
    group: str | None = None,
    neighbour_rounds: int = 2,
) -> ChunkResult:
    """Compute one chunk from scratch (no cache). Deterministic: seeded by (settings.seed, chunk_index).

    ``robot`` may be a :class:`Robot` or a robot name / config path (loaded once per process).
    """
    rb = _robot(robot, group)
    settings = settings or DEFAULT_BUILD_SETTINGS
    chunk_size = chunk_size or default_chunk_size(grid)
    start = chunk_index * chunk_size
    stop = min(start + chunk_size, grid.n_poses)
    if not 0 <= start < grid.n_poses:
        raise ValueError(f"chunk_index {chunk_index} out of range for {grid.n_poses} cells in chunks of {chunk_size}")
    t0 = time.perf_counter()
    solver = _solver(rb, settings)
    rng = np.random.default_rng([settings.seed, chunk_index])
    res = solve_cells(solver, grid, start, stop, rng, neighbour_rounds)
    q32 = float32_within_limits(res.q[res.success], rb.lower, rb.upper)
    return ChunkResult(chunk_index, start, stop, res.success.copy(), res.reason.copy(), q32,
                       time.perf_counter() - t0, res.n_iterations)  # fmt: skip


def float32_within_limits(q: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64]) -> NDArray[np.float32]:
    """Round joint values to float32 without leaving the limits (a joint at its limit could round past it)."""
    q32 = q.astype(np.float32)
    hi32, lo32 = np.float32(np.inf), np.float32(-np.inf)
    over = q32.astype(np.float64) > upper
    q32[over] = np.nextafter(q32[over], lo32)
    under = q32.astype(np.float64) < lower
    q32[under] = np.nextafter(q32[under], hi32)
    return q32


def _solver(robot: "Robot", settings: IKSettings) -> IKSolver:
    from reachgrasp.kinematics.ik import _solver as ik_solver

    return ik_solver(robot, settings)


def _worker_chunk(args: tuple) -> tuple[ChunkResult, str]:
    """Process-pool task: build one chunk, write it to the cache, return it."""
    config_path, group, rhash, grid_dict, idx, settings_dict, chunk_size, cache_file = args
    rb = _robot(config_path, group)
    if robot_hash(rb) != rhash:
        raise RuntimeError(f"robot files changed during the build (hash {robot_hash(rb)} != {rhash})")
    r = build_chunk(rb, GridSpec.from_dict(grid_dict), idx, IKSettings(**settings_dict), chunk_size)
    if cache_file:
        r.save(Path(cache_file))
    return r, cache_file


# -- the space ------------------------------------------------------------------------------------
@dataclass
class ReachabilitySpace:
    """Boolean reachability of every cell of ``grid`` (True = collision-free IK exists), with joint solutions.

    ``solution_index`` (M,) int64: flat indices of the reachable cells (ascending); ``solution_q`` (M, n_dof)
    float32: their joint values (config order of ``joint_names``). ``reason`` (grid.shape) int8: :class:`Reason`.
    """

    mask: NDArray[np.bool_]
    grid: GridSpec
    solution_index: NDArray[np.int64]
    solution_q: NDArray[np.float32]
    robot_name: str
    robot_hash: str
    joint_names: tuple[str, ...]
    ik_settings: dict[str, Any]
    reason: NDArray[np.int8] | None = None
    version: str = __version__
    build_seconds: float = 0.0
    group: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    licence: str = "unknown"  # the robot data's licence (robot.toml ``licence``): a space is derived from them

    @property
    def joint_solutions(self) -> tuple[NDArray[np.int64], NDArray[np.float32]]:
        """(flat indices of reachable cells, float32 joint values), compact."""
        return self.solution_index, self.solution_q

    @property
    def n_reachable(self) -> int:
        return int(self.mask.sum())

    @property
    def has_solutions(self) -> bool:
        """Whether the joint solution of every reachable cell is stored (False for a labels-only file)."""
        return len(self.solution_index) == self.n_reachable and (self.n_reachable == 0 or len(self.solution_q) > 0)

    def labels_only(self) -> "ReachabilitySpace":
        """This space without joint solutions and reason codes (what a labels-only file holds)."""
        return ReachabilitySpace(self.mask, self.grid, np.zeros(0, np.int64), np.zeros((0, len(self.joint_names)), np.float32),
                                 self.robot_name, self.robot_hash, self.joint_names, self.ik_settings, None, self.version,
                                 self.build_seconds, self.group, dict(self.extra, labels_only=True), self.licence)  # fmt: skip

    # -- queries -----------------------------------------------------------------------------
    def cells(self, poses: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """(flat index of the nearest cell, inside grid) of N x 6 / N x 7 / N x 4 x 4 base-frame poses."""
        return self.grid.nearest_index(as_pose6(poses))

    def is_reachable(self, poses: ArrayLike) -> NDArray[np.bool_]:
        """(N,) stored label of the nearest grid cell of each pose; False outside the grid."""
        flat, inside = self.cells(poses)
        out = np.zeros(len(flat), bool)
        out[inside] = self.mask.reshape(-1)[flat[inside]]
        return out

    def joint_solution(self, poses: ArrayLike) -> NDArray[np.float64]:
        """(N, n_dof) stored joint solution of each pose's nearest cell; NaN where unreachable or outside."""
        flat, inside = self.cells(poses)
        return self.solution_of_cells(np.where(inside, flat, -1))

    def solution_of_cells(self, flat: ArrayLike) -> NDArray[np.float64]:
        """(M, n_dof) joint solution of flat cell indices; NaN where the cell is unreachable (or index < 0)."""
        flat = np.asarray(flat, dtype=np.int64)
        out = np.full((len(flat), len(self.joint_names)), np.nan)
        k = np.searchsorted(self.solution_index, flat)
        k = np.clip(k, 0, max(len(self.solution_index) - 1, 0))
        hit = (flat >= 0) & (len(self.solution_index) > 0)
        hit &= self.solution_index[k] == flat if len(self.solution_index) else False
        out[hit] = self.solution_q[k[hit]]
        return out

    def info(self) -> dict[str, Any]:
        return {
            "robot": self.robot_name,
            "robot_hash": self.robot_hash,
            "group": self.group,
            "joint_names": list(self.joint_names),
            "grid": self.grid.to_dict(),
            "grid_shape": list(self.grid.shape),
            "n_poses": int(self.grid.n_poses),
            "n_reachable": self.n_reachable,
            "build_seconds": float(self.build_seconds),
            "version": self.version,
            "format_version": FORMAT_VERSION,
            "ik_settings": self.ik_settings,
            "licence": self.licence,
            "has_solutions": self.has_solutions,
        }

    # -- file -------------------------------------------------------------------------------
    def save(self, path: str | Path, labels_only: bool = False) -> Path:
        """Write one compressed ``.npz`` (atomic); ``labels_only``: the packed mask and metadata only."""
        if labels_only:
            return self.labels_only().save(path)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {
            "format_version": FORMAT_VERSION,
            "robot_name": self.robot_name,
            "robot_hash": self.robot_hash,
            "group": self.group,
            "joint_names": list(self.joint_names),
            "grid": self.grid.to_dict(),
            "ik_settings": self.ik_settings,
            "version": self.version,
            "build_seconds": self.build_seconds,
            "extra": self.extra,
            "licence": self.licence,
            "labels_only": not self.has_solutions,
        }
        arrays = dict(
            format_version=np.int64(FORMAT_VERSION),
            meta=np.array(json.dumps(meta)),
            mask=np.packbits(self.mask.reshape(-1)),
            solution_index=self.solution_index.astype(np.int64),
            solution_q=self.solution_q.astype(np.float32),
        )
        if self.reason is not None:
            arrays["reason"] = self.reason.reshape(-1).astype(np.int8)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez_compressed(f, **arrays)
            _chmod_default(tmp)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        return path

    @classmethod
    def load(cls, path: str | Path, robot: "Robot | None" = None, grid: GridSpec | None = None) -> "ReachabilitySpace":
        """Read a file. With ``robot`` (and/or ``grid``), fail unless it was built for exactly that robot / grid."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"reachability space not found: {path}")
        try:
            z = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise ReachabilityFileError(f"{path}: not a reachability space file ({e})") from None
        with z:
            if "format_version" not in z or "meta" not in z:
                raise ReachabilityFileError(f"{path}: not a reachability space file (no format_version / meta)")
            fv = int(z["format_version"])
            if fv != FORMAT_VERSION:
                raise ReachabilityFileError(
                    f"{path}: unknown reachability format version {fv} (this reachgrasp reads version {FORMAT_VERSION})"
                )
            meta = json.loads(str(z["meta"]))
            g = GridSpec.from_dict(meta["grid"])
            mask = np.unpackbits(z["mask"], count=g.n_poses).astype(bool).reshape(g.shape)
            reason = z["reason"].reshape(g.shape).copy() if "reason" in z else None
            space = cls(mask, g, z["solution_index"].copy(), z["solution_q"].copy(), meta["robot_name"],
                        meta["robot_hash"], tuple(meta["joint_names"]), meta["ik_settings"], reason,
                        meta["version"], float(meta["build_seconds"]), meta.get("group", ""), meta.get("extra", {}),
                        str(meta.get("licence", "unknown")))  # fmt: skip
        if robot is not None:
            if robot.name != space.robot_name:
                raise ReachabilityFileError(f"{path}: built for robot {space.robot_name!r}, not {robot.name!r}")
            if robot_hash(robot) != space.robot_hash:
                raise ReachabilityFileError(
                    f"{path}: built for robot {space.robot_name!r} with hash {space.robot_hash}, but the loaded robot "
                    f"(files or planning group {robot.config.group!r}) has hash {robot_hash(robot)}; rebuild the space"
                )
        if grid is not None and grid.hash != space.grid.hash:
            raise ReachabilityFileError(f"{path}: built on grid {space.grid.to_dict()}, not the requested {grid.to_dict()}")
        return space


# -- the build ------------------------------------------------------------------------------------
def default_cache_dir() -> Path | None:
    """:func:`reachgrasp.data.cache_dir` (``$REACHGRASP_CACHE``, ``$XDG_CACHE_HOME/reachgrasp`` or
    ``~/.cache/reachgrasp``); ``None`` when ``REACHGRASP_CACHE=""`` disables caching."""
    return _data_cache_dir()


def build_reachability(
    robot: "Robot",
    grid: GridSpec,
    workers: int = 1,
    chunk_size: int | None = None,
    cache_dir: str | Path | None = None,
    progress: bool = True,
    settings: IKSettings | None = None,
    chunks: Iterable[int] | None = None,
    use_cache: bool = True,
) -> ReachabilitySpace:
    """Build (or resume) the reachability space of ``robot`` on ``grid``.

    Chunks found in ``cache_dir/chunks`` (default :func:`default_cache_dir`) under their key are
    reused; new ones are written there as they finish. ``use_cache=False`` (or no default cache
    directory) neither reads nor writes. ``workers`` > 1 runs chunks in local processes. ``chunks``
    restricts the build to some chunk indices (the others stay unreachable; for tests and
    distributed workers).

    The space's ``extra`` says where its chunks came from: ``chunks_from_cache``, ``chunks_computed``
    and ``poses_computed`` (by this call), ``from_cache`` (every chunk read from the cache, nothing
    computed) and ``wall_seconds`` (this call). ``build_seconds`` is ``wall_seconds`` plus the compute
    time recorded in the reused chunks, so a space read back from the cache does not give its load
    time as its build time.
    """
    from tqdm import tqdm

    settings = settings or DEFAULT_BUILD_SETTINGS
    chunk_size = chunk_size or default_chunk_size(grid)
    n_chunks = -(-grid.n_poses // chunk_size)
    wanted = list(range(n_chunks)) if chunks is None else sorted(set(int(c) for c in chunks))
    for c in wanted:
        if not 0 <= c < n_chunks:
            raise ValueError(f"chunk index {c} out of range [0, {n_chunks})")
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    cdir = root / "chunks" if use_cache and root is not None else None
    t0 = time.perf_counter()
    results: dict[int, ChunkResult] = {}
    pending = []
    for c in wanted:
        f = cdir / f"{chunk_key(robot, grid, chunk_size, c, settings)}.npz" if cdir else None
        if f is not None and f.is_file():
            try:
                results[c] = ChunkResult.load(f)
                continue
            except (OSError, ValueError, KeyError):
                f.unlink(missing_ok=True)  # damaged: recompute
        pending.append((c, f))
    from_cache = sorted(results)
    cached_seconds = sum(results[c].seconds for c in from_cache)
    done_poses = sum(r.stop - r.start for r in results.values())
    total = sum(min((c + 1) * chunk_size, grid.n_poses) - c * chunk_size for c in wanted)
    bar = tqdm(total=total, initial=done_poses, unit="pose", unit_scale=True, disable=not progress,
               desc=f"reachability {robot.name}", smoothing=0.1)  # fmt: skip
    try:
        if workers <= 1 or len(pending) <= 1:
            for c, f in pending:
                r = build_chunk(robot, grid, c, settings, chunk_size)
                if f is not None:
                    r.save(f)
                results[c] = r
                bar.update(r.stop - r.start)
        else:
            args = [
                (str(robot.config.path), robot.config.group, robot_hash(robot), grid.to_dict(), c, settings.to_dict(),
                 chunk_size, str(f) if f else "")  # fmt: skip
                for c, f in pending
            ]
            with ProcessPoolExecutor(max_workers=workers) as ex:
                futs = [ex.submit(_worker_chunk, a) for a in args]
                for fut in as_completed(futs):
                    r, _ = fut.result()
                    results[r.chunk_index] = r
                    bar.update(r.stop - r.start)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    space = assemble(robot, grid, settings, [results[c] for c in wanted], wall + cached_seconds)
    space.extra.update(chunk_size=chunk_size, algo_version=ALGO_VERSION, chunks_built=len(wanted), n_chunks=n_chunks,
                       chunks_from_cache=len(from_cache), chunks_computed=len(pending),
                       poses_computed=sum(results[c].stop - results[c].start for c, _ in pending),
                       from_cache=bool(wanted) and not pending, wall_seconds=wall)  # fmt: skip
    return space


def assemble(
    robot: "Robot", grid: GridSpec, settings: IKSettings, results: list[ChunkResult], seconds: float
) -> ReachabilitySpace:
    """Combine chunk results into a space (cells of missing chunks are unreachable, reason NO_IK)."""
    mask = np.zeros(grid.n_poses, bool)
    reason = np.full(grid.n_poses, Reason.NO_IK, dtype=np.int8)
    idx_parts, q_parts = [], []
    for r in sorted(results, key=lambda r: r.start):
        mask[r.start : r.stop] = r.reachable
        reason[r.start : r.stop] = r.reason
        idx_parts.append(r.start + np.flatnonzero(r.reachable))
        q_parts.append(r.q)
    idx = np.concatenate(idx_parts) if idx_parts else np.zeros(0, np.int64)
    q = np.concatenate(q_parts) if q_parts else np.zeros((0, robot.n_dof), np.float32)
    return ReachabilitySpace(
        mask=mask.reshape(grid.shape), grid=grid, solution_index=idx.astype(np.int64), solution_q=q.astype(np.float32),
        robot_name=robot.name, robot_hash=robot_hash(robot), joint_names=tuple(robot.joint_names),
        ik_settings=settings.to_dict(), reason=reason.reshape(grid.shape), build_seconds=float(seconds),
        group=robot.config.group, licence=robot.config.licence,
    )  # fmt: skip
