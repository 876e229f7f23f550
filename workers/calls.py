"""The short synchronous tasks a job runner answers for the API (both backends): rank, a reachability slice, a
finished plan's scene as glTF, base placement. Each takes the runner's own scene builder / resources, so the
embedded runner (``service.jobs.runner``) and the Dramatiq worker (``workers.tasks``) run the same code."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any, Callable

__all__ = ["rank", "reachability_png", "scene_glb", "base_placement"]

SceneFn = Callable[[Any], tuple[Any, dict[str, Any]]]
"""SceneSpec -> (Scene, timings), as the runner builds it (its caches, its mesh resolver)."""


def rank(scene_fn: SceneFn, spec_json: dict[str, Any], rank_json: dict[str, Any]) -> dict[str, Any]:
    """``{"ranked": [...]}``: the given grasps ranked on the scene."""
    import reachgrasp
    from reachgrasp.models import RankRequest, SceneSpec

    scene, _ = scene_fn(SceneSpec.model_validate(spec_json))
    ranked = reachgrasp.rank(scene, RankRequest.model_validate(rank_json))
    return {"ranked": [r.model_dump(mode="json") for r in ranked]}


def reachability_png(scene_fn: SceneFn, spec_json: dict[str, Any], z: float, roll: float, pitch: float,
                     yaw: float) -> dict[str, Any]:  # fmt: skip
    """``{"png": bytes}``: the paper's Fig. 1 cross-section of the scene's field at height ``z`` (m)."""
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.models import SceneSpec
    from reachgrasp.reachability.plotting import plot_cross_sections

    scene, _ = scene_fn(SceneSpec.model_validate(spec_json))
    sdf = scene.sdf
    if sdf is None:
        raise ReachgraspError("sdf", "the scene has no reachability field (sdf is null)")
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "slice.png"
        plot_cross_sections(sdf.mask, sdf.grid, sdf, z, [(float(roll), float(pitch), float(yaw))], p)
        return {"png": p.read_bytes()}


def scene_glb(scene_fn: SceneFn, spec_json: dict[str, Any], result_json: dict[str, Any]) -> dict[str, Any]:
    """``{"glb": bytes}``: a finished plan's scene (:func:`reachgrasp.export.scene_glb`)."""
    from reachgrasp.export import scene_glb as export_glb
    from reachgrasp.models import PlanResult, SceneSpec

    scene, _ = scene_fn(SceneSpec.model_validate(spec_json))
    return {"glb": export_glb(scene, PlanResult.model_validate(result_json))}


def base_placement(resources: Any, mesh_source: Callable[[str], Any], request_json: dict[str, Any],
                   overlay: bool = False) -> dict[str, Any]:  # fmt: skip
    """``{"result": BasePlacementResult JSON, "png": heat map}`` (:mod:`reachgrasp.base_placement`); ``overlay``:
    the map as the viewer's transparent floor texture."""
    from reachgrasp.base_placement import BasePlacementRequest, heatmap_png, plan_base_placement

    res = plan_base_placement(BasePlacementRequest.model_validate(request_json), resources=resources, meshes=mesh_source)
    return {"result": res.model_dump(mode="json"), "png": heatmap_png(res, overlay=overlay)}
