"""Property-based: random and adversarial inputs at the face give a ReachgraspError naming a field, or a valid
result -- never another exception, a crash or a hang."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner_fakes import make_scene
from reachgrasp.errors import ReachgraspError
from reachgrasp.grasping.planner import rank
from reachgrasp.models import PlanRequest, SceneSpec, validate
from reachgrasp.scene import Scene, parse_pose

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

weird_floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e300, -1e300, 1e-300, 0.75, 1.0, 2.0]),
    st.integers(min_value=-(10**30), max_value=10**30),
)
scalars = st.one_of(weird_floats, st.text(max_size=12), st.booleans(), st.none())
pose_like = st.one_of(
    st.lists(weird_floats, min_size=0, max_size=9),
    st.fixed_dictionaries({"position": st.lists(weird_floats, max_size=4), "quaternion_xyzw": st.lists(weird_floats, max_size=5)}),
    st.text(alphabet="0123456789.-+e pi*/,na", max_size=40),
    scalars,
    st.just([0.7, 0.0, 0.8, 0, 0, 0, 1]),
)
obstacle = st.fixed_dictionaries(
    {"type": st.sampled_from(["box", "sphere", "cylinder", "cone", 3]), "pose": pose_like},
    optional={"size": st.lists(weird_floats, max_size=4), "radius": weird_floats, "length": weird_floats, "name": scalars},
)
scene_dicts = st.fixed_dictionaries(
    {"robot": st.sampled_from(["fetch", "no_such", "", "../../etc", 5]), "object": st.fixed_dictionaries({"mesh": st.sampled_from(["box", "", 7]), "pose": pose_like})},
    optional={"obstacles": st.lists(obstacle, max_size=3), "embedding": st.sampled_from(["none", "paper", "x"]), "extra": scalars},
)


def _box(ref):
    import trimesh

    if ref != "box":
        raise ReachgraspError("mesh", f"unknown mesh {ref!r}")
    return trimesh.creation.box((0.06, 0.06, 0.12))


def _named(e: ReachgraspError) -> None:
    assert isinstance(e.field, str) and isinstance(e.reason, str) and e.reason


@FUZZ
@given(d=scene_dicts)
def test_scene_specs(d):
    try:
        scene = Scene.from_spec(d, meshes=_box)
    except ReachgraspError as e:
        _named(e)
        return
    assert np.all(np.isfinite(scene.T_base_object)) and scene.spec is not None


@FUZZ
@given(v=pose_like)
def test_pose_values(v):
    try:
        T = parse_pose(v, "object.pose")
    except ReachgraspError as e:
        assert e.field == "object.pose" and e.reason
        return
    R = T[:3, :3]
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.all(np.isfinite(T))


@FUZZ
@given(d=st.dictionaries(st.sampled_from(["planner", "steps", "n_grasps", "seed", "candidates", "weights", "timeout_s", "bogus"]), scalars, max_size=5))
def test_plan_requests(d):
    try:
        r = validate(PlanRequest, d)
    except ReachgraspError as e:
        _named(e)
        return
    assert r.steps >= 1 and r.n_grasps >= 1 and r.n_candidates >= r.n_grasps


@pytest.fixture(scope="module")
def fake_scene():
    return make_scene()


grasp_items = st.lists(
    st.one_of(
        st.fixed_dictionaries({"pose_in_object": pose_like}, optional={"dofs": st.lists(weird_floats, max_size=3), "amplitudes": st.lists(weird_floats, max_size=2)}),
        scalars,
    ),
    max_size=4,
)


@FUZZ
@given(items=grasp_items)
def test_grasp_lists(fake_scene, items):
    try:
        out = rank(fake_scene, items)
    except ReachgraspError as e:
        _named(e)
        return
    assert len(out) == len(items) and all(math.isfinite(r.energy) for r in out)
