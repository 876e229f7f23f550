"""Shared, size-bounded, thread-safe caches of what planning loads once: robots, spaces, base SDFs, objects.

A :class:`Resources` replaces module-level dicts: a server or a worker keeps one per process and passes it down;
scripts use :func:`default_resources`. Every getter builds on a miss under a per-key lock, so concurrent callers
build a value once and share it. Cached values are treated as immutable by the core (a scene gets its own
posed copy of an object, an embedded SDF is a new field).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from pathlib import Path
from typing import Any, Callable, Hashable, TypeVar

__all__ = ["Resources", "default_resources", "load_robot", "LRUCache"]

T = TypeVar("T")
DEFAULT_SPACE_NAME = "paper"
"""File stem of a robot's shipped reachability space when its config names no grid (``robot.toml``
``[grids] default`` names it: ``robots/<name>/reachability/<default>.npz``)."""
BASE_SDF_CACHE = "reach_sdf"
"""Subdirectory of :func:`reachgrasp.data.cache_dir` holding base reachability SDFs built from shipped spaces."""


class LRUCache:
    """A thread-safe LRU map with build-once semantics (:meth:`get_or_build`)."""

    def __init__(self, max_items: int) -> None:
        if max_items < 1:
            raise ValueError("max_items must be >= 1")
        self.max_items = int(max_items)
        self._d: OrderedDict[Hashable, Any] = OrderedDict()
        self._lock = threading.Lock()
        self._key_locks: dict[Hashable, threading.Lock] = {}
        self.hits = 0
        self.misses = 0

    def get(self, key: Hashable) -> Any | None:
        with self._lock:
            if key in self._d:
                self._d.move_to_end(key)
                self.hits += 1
                return self._d[key]
            return None

    def put(self, key: Hashable, value: Any) -> None:
        with self._lock:
            self._d[key] = value
            self._d.move_to_end(key)
            while len(self._d) > self.max_items:
                self._d.popitem(last=False)

    def get_or_build(self, key: Hashable, build: Callable[[], T]) -> T:
        v = self.get(key)
        if v is not None:
            return v  # type: ignore[no-any-return]
        with self._lock:
            klock = self._key_locks.setdefault(key, threading.Lock())
        with klock:
            v = self.get(key)
            if v is not None:
                return v  # type: ignore[no-any-return]
            with self._lock:
                self.misses += 1
            v = build()
            self.put(key, v)
        with self._lock:
            self._key_locks.pop(key, None)
        return v

    def __contains__(self, key: Hashable) -> bool:
        with self._lock:
            return key in self._d

    def __len__(self) -> int:
        with self._lock:
            return len(self._d)

    def clear(self) -> None:
        with self._lock:
            self._d.clear()


class Resources:
    """Robots, reachability spaces, base SDFs and prepared objects, loaded once and shared.

    Args:
        max_robots: robot models kept (each holds a Pinocchio model and collision geometry).
        max_sdfs: reachability SDFs kept (base fields and obstacle-embedded ones; ~2.7 MB each on the paper grid).
        max_objects: prepared target objects kept (each holds its distance field, a few MB).
    """

    def __init__(self, max_robots: int = 8, max_sdfs: int = 32, max_objects: int = 64) -> None:
        self.robots = LRUCache(max_robots)
        self.spaces = LRUCache(max_robots)
        self.sdfs = LRUCache(max_sdfs)
        self.objects = LRUCache(max_objects)
        self.hands = LRUCache(max_robots)

    def robot(self, name: str, group: str | None = None) -> Any:
        """The robot model for a name (``robots/<name>``) or a ``robot.toml`` path."""
        from reachgrasp.kinematics.robot import Robot, find_robot_config

        key = (str(find_robot_config(name).resolve()), group)
        return self.robots.get_or_build(key, lambda: Robot.load(name, group=group))

    def hand(self, robot: Any) -> Any:
        """The robot's hand model (contacts and collision hulls loaded once)."""
        from reachgrasp.grasping.hand import Hand

        return self.hands.get_or_build((robot.name, id(robot)), lambda: Hand.load(robot))

    def space_path(self, robot: Any) -> Path:
        """``robots/<name>/reachability/<grid>.npz`` for the robot's default grid (``robot.toml`` ``[grids] default``)."""
        name = getattr(robot.config, "default_grid", None) or DEFAULT_SPACE_NAME
        return Path(robot.config.root) / "reachability" / f"{name}.npz"

    def space(self, robot: Any) -> Any:
        """The robot's shipped reachability space."""
        from reachgrasp.errors import ReachgraspError
        from reachgrasp.reachability.space import ReachabilitySpace

        path = self.space_path(robot)
        if not path.is_file():
            raise ReachgraspError("sdf", f"robot {robot.name!r} ships no reachability space ({path} not found); build one or pass an SDF file")
        return self.spaces.get_or_build(str(path.resolve()), lambda: ReachabilitySpace.load(path))

    def base_sdf(self, robot: Any) -> Any:
        """The SDF of the robot's shipped space (exact periodic EDT, the paper's metric), built once per process and
        kept on disk (:func:`base_sdf_from_disk`)."""
        path = self.space_path(robot)
        return self.sdfs.get_or_build(("base", str(path.resolve())), lambda: base_sdf_from_disk(path, lambda: self.space(robot)))
    def sdf(self, key: str, build: Callable[[], Any]) -> Any:
        """Any SDF by cache key (e.g. :func:`reachgrasp.reachability.scene_field.sdf_cache_key`)."""
        return self.sdfs.get_or_build(("key", key), build)

    def object(self, key: str, build: Callable[[], Any]) -> Any:
        """A prepared :class:`~reachgrasp.grasping.objects.GraspObject` by mesh reference."""
        return self.objects.get_or_build(key, build)


def base_sdf_from_disk(space_path: Path, load_space: Callable[[], Any]) -> Any:
    """The default SDF of a space file, read from the on-disk cache or built and written there.

    The cache file (``<cache_dir>/reach_sdf/<key>.npz``) is named by the space file's sha256, the SDF's default
    parameters and the package version, so a rebuilt space, changed defaults or another release miss it. No cache directory (``REACHGRASP_CACHE=""``):
    always built. A damaged cache file is rebuilt.
    """
    import hashlib
    import json
    import os
    import tempfile

    from reachgrasp.data import cache_dir
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.reachability.sdf import ReachabilitySDF, SDFParams

    root = cache_dir()
    if root is None:
        return ReachabilitySDF.from_space(load_space())
    from reachgrasp import __version__

    h = hashlib.sha256(Path(space_path).read_bytes())
    h.update(json.dumps([SDFParams().to_dict(), __version__], sort_keys=True).encode())
    f = root / BASE_SDF_CACHE / f"{Path(space_path).stem}-{h.hexdigest()[:24]}.npz"
    if f.is_file():
        try:
            return ReachabilitySDF.load(f)
        except (ReachgraspError, OSError, ValueError, KeyError):
            f.unlink(missing_ok=True)
    sdf = ReachabilitySDF.from_space(load_space())
    try:
        f.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=f.parent, prefix=f.stem, suffix=".tmp.npz")
        os.close(fd)
        sdf.save(tmp)
        os.replace(tmp, f)
    except OSError:
        pass  # a read-only cache only costs the rebuild
    return sdf


_DEFAULT: Resources | None = None
_DEFAULT_LOCK = threading.Lock()


def default_resources() -> Resources:
    """The process-wide :class:`Resources` used when a caller passes none."""
    global _DEFAULT
    with _DEFAULT_LOCK:
        if _DEFAULT is None:
            _DEFAULT = Resources()
        return _DEFAULT


def load_robot(name_or_path: str | Path, group: str | None = None) -> Any:
    """The :class:`~reachgrasp.kinematics.robot.Robot` for a name or ``robot.toml`` path, loaded once per process
    (through :func:`default_resources`; pass a :class:`Resources` around where the caller owns the cache)."""
    return default_resources().robot(str(name_or_path), group)
