"""Marginal grasps: force closure with a small epsilon counts as found only when nothing better turns up."""

from __future__ import annotations

from pathlib import Path

import pytest

import reachgrasp as rg

REPO = Path(__file__).resolve().parents[1]
MUSTARD = REPO / "objects" / "006_mustard_bottle" / "mesh.obj"
TABLE = {"type": "box", "size": [0.8, 1.6, 0.04], "pose": [0.82, 0.0, 0.70, 0, 0, 0, 1]}
SPEC = {"robot": "fetch", "object": {"mesh": str(MUSTARD), "pose": [0.6, -0.1, 0.8, 0, 0, 0, 1]}, "obstacles": [TABLE]}
QUICK = {"steps": 2000, "n_grasps": 6, "seed": 0, "rescue_rounds": 1, "antipodal_rescue": False, "reach_repair": False}


@pytest.fixture(scope="module")
def scene():
    return rg.Scene.from_spec(SPEC)


@pytest.fixture(scope="module")
def plans(scene):
    return {m: rg.plan(scene, "reachgrasp", min_epsilon=m, **QUICK) for m in (0.0, 0.02)}


def _pose_keys(grasps):
    return {tuple(round(v, 6) for v in g.pose_in_base.position) for g in grasps}


def test_marginal_grasps_follow_the_others_highest_epsilon_first(plans):
    res = plans[0.02]
    eps = [g.epsilon for g in res.grasps]
    assert all(g.force_closure for g in res.grasps)
    n_good = sum(e >= 0.02 for e in eps)
    assert 0 < n_good < len(eps), "the scene should give both kinds"
    assert all(e >= 0.02 for e in eps[:n_good])
    assert eps[n_good:] == sorted(eps[n_good:], reverse=True)
    assert res.shortfall_reason is None  # n grasps, one of them not marginal: nothing is missing


def test_the_threshold_only_reorders_and_extends_the_search(plans):
    off, on = plans[0.0], plans[0.02]
    assert "marginal" not in (off.shortfall_reason or "")
    assert any(g.epsilon < 0.02 for g in off.grasps[:-1]) and off.grasps[0].epsilon < 0.02  # search order: mixed
    good_off = _pose_keys(g for g in off.grasps if g.epsilon >= 0.02)
    assert good_off <= _pose_keys(on.grasps)  # the search goes on at least as far: every strong grasp is still found
    assert on.grasps[0].epsilon >= 0.02


def test_min_epsilon_is_validated():
    with pytest.raises(rg.ReachgraspError, match="min_epsilon"):
        rg.models.validate(rg.models.PlanRequest, {"min_epsilon": -0.1}, "request")


def test_n_marginal_grasps_do_not_stop_the_search(scene):
    """With every grasp marginal the rescue rounds all run, the grasps come back highest epsilon first."""
    quick = {**QUICK, "n_grasps": 2, "extra_rounds": 0, "rescue_rounds": 2}
    stopped = rg.plan(scene, "reachgrasp", min_epsilon=0.0, **quick)
    assert stopped.n_returned == 2 and len(stopped.stats) == 1  # two grasps that hold in the first round: done
    searched = rg.plan(scene, "reachgrasp", min_epsilon=1.0, **quick)
    assert len(searched.stats) == 1 + 2 and searched.n_returned == 2
    eps = [g.epsilon for g in searched.grasps]
    assert eps == sorted(eps, reverse=True) and eps[0] >= max(g.epsilon for g in stopped.grasps)
    assert "every returned grasp is marginal" in searched.shortfall_reason
