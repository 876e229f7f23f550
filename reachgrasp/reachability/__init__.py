"""The offline reachability space of a robot, its signed distance field and obstacle embedding."""

from reachgrasp._lazy import lazy_exports

_NAMES = {
    "GRID_PRESETS": "grid", "GridSpec": "grid",
    "ReachabilitySpace": "space", "build_reachability": "space",
    "ReachabilitySDF": "sdf", "embed_obstacles": "embedding",
}
__all__ = sorted(_NAMES)
__getattr__, __dir__ = lazy_exports(__name__, _NAMES)
