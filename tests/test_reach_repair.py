"""The reach repair: closed grasps that hold but that the arm cannot reach, turned about their contacts to where it
does, and closed again."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import reachgrasp as rg
from reachgrasp.grasping import planner, verify

REPO = Path(__file__).resolve().parents[1]
MUSTARD = REPO / "objects" / "006_mustard_bottle" / "mesh.obj"
TABLE = {"type": "box", "size": [0.8, 1.6, 0.04], "pose": [0.82, 0.0, 0.70, 0, 0, 0, 1]}
SPEC = {"robot": "fetch", "object": {"mesh": str(MUSTARD), "pose": [0.75, 0.0, 0.8, 0, 0, 0, 1]}, "obstacles": [TABLE]}


@pytest.fixture(scope="module")
def scene():
    return rg.Scene.from_spec(SPEC)


def test_the_screen_accepts_a_pose_the_arm_reaches_and_rejects_one_beyond_it(scene):
    v = verify.GraspVerifier(scene)
    T_home = scene.robot.fk(scene.robot.home[None])[0]
    far = T_home.copy()
    far[:3, 3] += [3.0, 0.0, 0.0]
    assert v.screen_poses(np.stack([T_home, far])).tolist() == [True, False]


def _near_miss(scene):
    """One candidate and a stand-in for its closed hand (force closure, two contacts), in the object frame."""
    T_op = np.eye(4)
    T_op[:3, 3] = [-0.12, 0.0, 0.05]
    c = planner.score_poses(scene, T_op[None], scene.hand.open_dofs[None],
                            np.asarray(scene.hand.amplitudes_from_dofs(scene.hand.open_dofs[None])).reshape(1, -1),
                            planner._energy("sa-ours", rg.models.EnergyWeights()), rg.models.PlanRequest(), True)
    T_bo = np.asarray(scene.T_base_object)
    contacts = (T_bo[:3, :3] @ np.array([[0.0, 0.03, 0.05], [0.0, -0.03, 0.05]]).T).T + T_bo[:3, 3]  # base frame
    closed = SimpleNamespace(wrenches=None, epsilon=0.05, contact_points=contacts, n_contacts=2)
    return c, closed


def test_repaired_candidates_are_small_turns_about_the_contacts(scene):
    c, closed = _near_miss(scene)
    request = rg.models.PlanRequest()
    energy = planner._energy("sa-ours", request.weights)
    fake = SimpleNamespace(screen_poses=lambda T: np.ones(len(T), dtype=bool))
    out = planner._repaired(scene, energy, request, fake, [(c, 0, closed)])
    assert out is not None and len(out.T_op) == planner.REPAIR_PER_GRASP
    centre = np.array([0.0, 0.0, 0.05])  # the contacts' centroid, object frame
    for T in out.T_op:
        turn = T[:3, :3] @ c.T_op[0][:3, :3].T
        angle = np.arccos(np.clip(0.5 * (np.trace(turn) - 1.0), -1.0, 1.0))
        assert angle == pytest.approx(abs(planner.REPAIR_ANGLES[0]))  # the smallest turns come first
        assert np.allclose(turn @ (c.T_op[0][:3, 3] - centre) + centre, T[:3, 3])  # about the centroid
    assert np.array_equal(out.pre, np.repeat(c.pre[:1], len(out.T_op), axis=0))

    nothing = SimpleNamespace(screen_poses=lambda T: np.zeros(len(T), dtype=bool))
    assert planner._repaired(scene, energy, request, nothing, [(c, 0, closed)]) is None
    no_fc = SimpleNamespace(**{**vars(closed), "epsilon": -1.0})
    assert planner._repaired(scene, energy, request, fake, [(c, 0, no_fc)]) is None


def test_plan_returns_a_repaired_grasp_when_only_the_turned_pose_is_reachable(scene, monkeypatch):
    """Every pose the search finds is made unreachable and only the repair's turns reachable, so what the plan
    returns comes from the repair, closed and checked like any other grasp."""
    allowed: list[np.ndarray] = []

    def screen(self, T):
        allowed.extend(T)  # every turn passes the screen; the plan closes the smallest ones
        return np.ones(len(T), dtype=bool)

    def verify_pose(self, T, dofs):
        if any(np.allclose(T, A, atol=1e-6) for A in allowed):
            return verify.GraspIK(True, np.asarray(self.scene.robot.home, dtype=np.float64), "ok")
        return verify.GraspIK(False, None, "no_ik")

    monkeypatch.setattr(verify.GraspVerifier, "screen_poses", screen)
    monkeypatch.setattr(verify.GraspVerifier, "verify_pose", verify_pose)
    quick = dict(steps=1500, n_grasps=1, seed=2, extra_rounds=0, rescue_rounds=0, antipodal_rescue=False)
    assert rg.plan(scene, reach_repair=False, **quick).n_returned == 0
    res = rg.plan(scene, **quick)  # the repair is on by default
    assert res.n_returned == 1, res.shortfall_reason
    g = res.grasps[0]
    assert g.reachable and g.reachability_test == "ik" and g.force_closure
    assert any(np.allclose(g.ee_pose.matrix(), A, atol=1e-6) for A in allowed)
