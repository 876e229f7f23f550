"""MuJoCo lift test with a free-floating hand: a pinch across a light box lifts it; a one-sided grasp does not."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import trimesh

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen snapshots; read when mujoco is first imported
pytest.importorskip("mujoco", reason="MuJoCo (the 'eval' extra: pip install 'reachgrasp[eval]') runs the lift test")

from reachgrasp.evaluation.ground_truth import grasp_from_palm  # noqa: E402
from reachgrasp.evaluation.lift import LiftSettings, build_lift_model, simulate_lift, ycb_mass  # noqa: E402
from reachgrasp.grasping.objects import GraspObject  # noqa: E402
from reachgrasp.obstacles import Box  # noqa: E402
from reachgrasp.resources import load_robot  # noqa: E402
from reachgrasp.scene import Scene  # noqa: E402

TABLE_TOP = 0.72
PADS = 0.167  # m from the Fetch palm (wrist_roll_link) to the finger pads' centre along the approach (+x)
FINGER = 0.014  # m, finger pad thickness
R_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # palm x (approach) = -z, fingers along y


def T(x: float, y: float, z: float) -> np.ndarray:
    M = np.eye(4)
    M[:3, 3] = (x, y, z)
    return M


@pytest.fixture(scope="module")
def fetch_scene():
    robot = load_robot("fetch")
    box = GraspObject(trimesh.creation.box((0.05, 0.05, 0.05)))
    table = Box(size=(0.6, 0.8, 0.04), T_base_obstacle=T(0.8, 0.0, TABLE_TOP - 0.02))
    return Scene(robot, box, T(0.75, 0.0, TABLE_TOP + 0.025), [table])


def _top_down(sc, dy: float = 0.0, dz: float = 0.01):
    """Fetch top-down pinch over the box centre, pads ``dz`` above it (fingertips clear the table), opened fully."""
    To = sc.T_base_object
    Tp = np.eye(4)
    Tp[:3, :3] = R_DOWN
    Tp[:3, 3] = To[:3, 3] + np.array([0.0, dy, PADS + dz])
    return grasp_from_palm(sc.robot, Tp, [0.025], pregrasp_dofs=[0.05], T_base_object=To, hand=sc.hand)


def test_pinch_across_a_light_box_lifts_it(fetch_scene, tmp_path):
    res = simulate_lift(fetch_scene, _top_down(fetch_scene), mass_kg=0.1, snapshot=tmp_path / "pinch.png")
    assert res.success
    assert res.object_rise_m > 0.09 and res.object_drop_m < 0.01 and res.slip_m < 0.01
    assert {"g_l_gripper_finger_link", "g_r_gripper_finger_link"} <= set(res.details["contacts_at_end"])
    assert res.details["free_floating_hand"]
    assert res.details["object_shift_close_m"] < 0.005 and res.details["other_contacts_after_close"] == []
    # the fingers stopped on the box faces (5 cm apart), not inside it
    j = res.details["final_joints"]
    assert 0.045 < j["l_gripper_finger_joint"] + j["r_gripper_finger_joint"] < 0.052
    if res.details["snapshot"]:  # only with an OpenGL backend (EGL / OSMesa)
        assert (tmp_path / "pinch.png").stat().st_size > 1000


def test_heavier_box_within_the_grip_force_still_lifts(fetch_scene):
    assert simulate_lift(fetch_scene, _top_down(fetch_scene), mass_kg=0.6).success


def test_fingers_stalled_on_a_thin_object_push_with_the_drive_force_limit():
    # a 2 cm slab: each finger stalls 1 cm from its closed limit, where the servo alone (3000 N/m) would pull 30 N
    robot = load_robot("fetch")
    slab = GraspObject(trimesh.creation.box((0.05, 0.02, 0.05)))
    table = Box(size=(0.6, 0.8, 0.04), T_base_obstacle=T(0.8, 0.0, TABLE_TOP - 0.02))
    sc = Scene(robot, slab, T(0.75, 0.0, TABLE_TOP + 0.025), [table])
    g = _top_down(sc)
    s = LiftSettings()
    at_limit = simulate_lift(sc, g, mass_kg=0.1)
    servo = simulate_lift(sc, g, mass_kg=0.1, settings=LiftSettings(stall_at_force_limit=False))
    assert at_limit.success and servo.success
    assert np.allclose(np.abs(at_limit.details["drive_forces_after_close"]), s.finger_force, rtol=0.02)
    assert np.all(np.abs(servo.details["drive_forces_after_close"]) < 0.6 * s.finger_force)
    for r in (at_limit, servo):  # both stalled on the slab's faces
        j = r.details["final_joints"]
        assert 0.017 < j["l_gripper_finger_joint"] + j["r_gripper_finger_joint"] < 0.021


def test_hand_beside_the_box_touching_one_side_fails(fetch_scene):
    # one finger's outer face rests on the box's +y side; the fingers close away from it, on air
    g = _top_down(fetch_scene, dy=0.025 + 0.05 + FINGER)
    res = simulate_lift(fetch_scene, g, mass_kg=0.1)
    assert not res.success
    assert res.object_rise_m < 0.01 and res.object_drop_m > 0.09
    assert res.details["contacts_at_end"] == []


def test_fingers_closing_above_the_box_fail(fetch_scene):
    res = simulate_lift(fetch_scene, _top_down(fetch_scene, dz=0.06), mass_kg=0.1)
    assert not res.success and res.object_rise_m < 0.01


def test_lift_failures_are_classed_by_the_phase_they_happen_in(fetch_scene):
    """scripts/lift_failures.py: a pinch that lifts is held, fingers closing on air never touched the object."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    import lift_failures

    held = simulate_lift(fetch_scene, _top_down(fetch_scene), mass_kg=0.1)
    above = simulate_lift(fetch_scene, _top_down(fetch_scene, dz=0.06), mass_kg=0.1)
    assert lift_failures.classify(held.success, held.details, 0.01) == "held"
    assert lift_failures.classify(above.success, above.details, 0.01) == "no contact"
    touched = {**above.details, "contacts_after_close": ["g_l_gripper_finger_link"]}
    assert lift_failures.classify(False, {**touched, "object_shift_close_m": 0.02}, 0.01) == "pushed"
    assert lift_failures.classify(False, {**touched, "object_shift_close_m": 0.002}, 0.01) == "lost in lift"


def test_simulation_is_deterministic(fetch_scene):
    a = simulate_lift(fetch_scene, _top_down(fetch_scene), mass_kg=0.2, seed=0)
    b = simulate_lift(fetch_scene, _top_down(fetch_scene), mass_kg=0.2, seed=1)
    assert a.object_rise_m == b.object_rise_m and a.slip_m == b.slip_m


def test_barrett_top_down_grasp_of_a_box_lifts_it():
    robot = load_robot("staubli_barrett")  # its environment has a work table, top at z = -0.425
    box = GraspObject(trimesh.creation.box((0.06, 0.06, 0.08)))
    To = T(-0.6, 0.0, -0.425 + 0.04)
    sc = Scene(robot, box, To, [])
    Tp = T(-0.6, 0.0, To[2, 3] + 0.10)
    Tp[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach (palm z) down
    g = grasp_from_palm(robot, Tp, [0.0, 1.0, 1.0, 1.0], pregrasp_dofs=[0.0, 0.0, 0.0, 0.0], T_base_object=To,
                        hand=sc.hand)
    res = simulate_lift(sc, g, mass_kg=0.3)
    assert res.success and res.object_rise_m > 0.08


def test_model_uses_the_objects_convex_pieces_and_mass():
    import mujoco

    robot = load_robot("fetch")
    root = os.path.join(os.path.dirname(__file__), "..", "objects", "005_tomato_soup_can")
    sc = Scene.from_dict({"robot": "fetch", "object": {"mesh": os.path.join(root, "mesh.obj"),
                                                        "pose": [0.7, 0, 0.8, 0, 0, 0, 1]}, "sdf": None})
    mass = ycb_mass(root)
    xml, info = build_lift_model(sc, mass)
    m = mujoco.MjModel.from_xml_string(xml)
    assert info["n_object_pieces"] > 1  # collision_vhacd.stl pieces, not one hull
    assert m.body("object").mass[0] == pytest.approx(mass)
    assert robot.name == "fetch"


def test_ycb_mass_reads_provenance():
    assert ycb_mass("003_cracker_box") == pytest.approx(0.411)
    assert ycb_mass("005_tomato_soup_can") == pytest.approx(0.349)
    with pytest.raises(FileNotFoundError):
        ycb_mass("999_no_such_object")


def test_srdf_disabled_hand_pairs_do_not_collide():
    """The Barrett's palm hull overlaps its proximal links' hulls at full spread; the SRDF says they never touch."""
    import mujoco

    from reachgrasp.evaluation.lift import LiftSettings

    robot = load_robot("staubli_barrett")
    sc = Scene(robot, GraspObject(trimesh.creation.box((0.04, 0.04, 0.04))), T(-0.6, 0.0, -0.405), [])
    hand = sc.hand

    def hand_pairs(settings):
        xml, info = build_lift_model(sc, 0.1, settings)
        m = mujoco.MjModel.from_xml_string(xml)
        d = mujoco.MjData(m)
        ja = m.joint("palm_free").qposadr[0]
        d.qpos[ja:ja + 3] = (-0.6, 0.0, 0.0)  # well above the box and the table
        for jn, v in zip(hand.joint_names, hand.joint_values(np.array([np.pi, 1.0, 1.0, 1.0]))[0]):
            d.qpos[m.joint(jn).qposadr[0]] = v
        mujoco.mj_forward(m, d)
        names = {(m.geom(c.geom1).name.split("__")[0], m.geom(c.geom2).name.split("__")[0])
                 for c in d.contact[: d.ncon]}  # fmt: skip
        return info["hand_pairs_excluded"], {p for p in names if p[0].startswith("g_") and p[1].startswith("g_")}

    n_off, hulls = hand_pairs(LiftSettings(srdf_excludes=False, hand_convex_pieces=False))
    n_on, none = hand_pairs(LiftSettings())
    assert n_off == 0 and n_on > 10
    assert ("g_bh_base_link", "g_bh_finger_12_link") in hulls  # the hull overlap the SRDF rules out
    assert not none


def test_a_hand_link_that_is_not_convex_collides_as_its_pieces_not_its_hull():
    """The Barrett's fingertip is curved: its hull fills the concave face it grasps with. The Fetch's links are
    convex and stay one hull each."""
    import mujoco

    def link_geoms(robot_name, link, **kw):
        robot = load_robot(robot_name)
        To = T(-0.6, 0.0, -0.405) if robot_name == "staubli_barrett" else T(0.75, 0.0, TABLE_TOP + 0.025)
        sc = Scene(robot, GraspObject(trimesh.creation.box((0.04, 0.04, 0.04))), To, [])
        m = mujoco.MjModel.from_xml_string(build_lift_model(sc, 0.1, LiftSettings(**kw))[0])
        ids = [g for g in range(m.ngeom) if m.geom(g).name.split("__")[0] == f"g_{link}"]
        hull_volume = sc.hand.link_meshes()[link].convex_hull.volume
        def volume(g):
            k = m.geom_dataid[g]
            return trimesh.convex.convex_hull(m.mesh_vert[m.mesh_vertadr[k]:m.mesh_vertadr[k] + m.mesh_vertnum[k]]).volume

        return len(ids), sum(volume(g) for g in ids) / hull_volume

    n, vol = link_geoms("staubli_barrett", "bh_finger_13_link")
    assert n > 1 and vol < 0.95  # the pieces leave the concave face open (the link is 0.80 of its hull)
    assert link_geoms("staubli_barrett", "bh_finger_13_link", hand_convex_pieces=False) == (1, pytest.approx(1.0, rel=1e-3))
    assert link_geoms("fetch", "l_gripper_finger_link") == (1, pytest.approx(1.0, rel=1e-3))


def _barrett_top_down(w: float, h: float, gap: float):
    """Barrett above a ``w`` x ``w`` x ``h`` box on its table, palm ``gap`` above the box top, closed by the
    planner's autograsp from open; (scene, grasp, the planner's closed joint values by name)."""
    from reachgrasp.grasping.closing import GridClosest, close_one

    robot = load_robot("staubli_barrett")
    To = T(-0.6, 0.0, -0.425 + h / 2)
    sc = Scene(robot, GraspObject(trimesh.creation.box((w, w, h))), To, [])
    Tp = T(-0.6, 0.0, To[2, 3] + h / 2 + gap)
    Tp[:3, :3] = np.diag([1.0, -1.0, -1.0])
    c = close_one(sc, Tp, np.zeros(4), GridClosest(sc.object))
    assert not c.in_collision
    g = grasp_from_palm(robot, Tp, list(c.dofs), pregrasp_dofs=[0.0] * 4, T_base_object=To, hand=sc.hand)
    return sc, g, dict(zip(sc.hand.joint_names, c.joint_values))


FINGERS = (("bh_j12_joint", "bh_j13_joint"), ("bh_j22_joint", "bh_j23_joint"), ("bh_j32_joint", "bh_j33_joint"))


def test_barrett_fingers_break_away_when_the_proximal_links_are_stopped():
    """A wide box just below the palm stops each proximal link; the clutch slips and the distal link closes on."""
    sc, g, planned = _barrett_top_down(0.12, 0.12, 0.03)
    r = simulate_lift(sc, g, mass_kg=0.3)
    j = r.details["final_joints"]
    assert r.details["broke_away"] == ["finger1", "finger2", "thumb"]
    for prox, dist in FINGERS:
        assert j[dist] > 0.344 * j[prox] + 0.1  # off the coupling: the distal joint went on alone
        assert abs(j[prox] - planned[prox]) < 0.05 and abs(j[dist] - planned[dist]) < 0.05


def test_barrett_finger_stopped_by_its_tip_stays_coupled_and_holds():
    """Fingertips on the edges of a narrow tall box: the clutch does not slip (the hand's TorqueSwitch slips only
    when the inner link is stopped) and the self-locking worm drives keep the two fingers from pushing the thumb
    open, so the hand ends where the planner's autograsp closed it."""
    from reachgrasp.evaluation.lift import LiftSettings

    sc, g, planned = _barrett_top_down(0.06, 0.16, 0.05)
    r = simulate_lift(sc, g, mass_kg=0.3)
    j = r.details["final_joints"]
    assert r.success and r.details["broke_away"] == []
    for prox, dist in FINGERS:
        assert abs(j[dist] - 0.344 * j[prox]) < 0.02
        assert abs(j[prox] - planned[prox]) < 0.1
    assert r.details["object_shift_close_m"] < 0.005
    lag = simulate_lift(sc, g, mass_kg=0.3, settings=LiftSettings(breakaway_needs_proximal_contact=False))
    assert lag.details["broke_away"]  # the earlier rule: any blocked finger let its distal link go on
    free = simulate_lift(sc, g, mass_kg=0.3, settings=LiftSettings(self_locking_fingers=False)).details
    assert free["final_joints"]["bh_j32_joint"] < free["final_joints"]["bh_j12_joint"] - 0.3  # thumb pushed open


def test_self_locking_fingers_stopped_where_they_stalled_close_no_further():
    """LiftSettings.lock_stalled_fingers (off by default): once the closing ends, a self-locking finger's joints
    close at most the slack further, also when the object falls out (20 kg: too heavy for the grip); without it the
    drives push on and the fingers close on the empty space."""
    from reachgrasp.evaluation.lift import LiftSettings

    assert LiftSettings().lock_stalled_fingers is False
    sc, g, _ = _barrett_top_down(0.06, 0.16, 0.05)
    s = LiftSettings(lock_stalled_fingers=True)
    locked = simulate_lift(sc, g, mass_kg=20.0, settings=s)
    driven = simulate_lift(sc, g, mass_kg=20.0)
    assert not locked.success and not driven.success
    for prox, dist in FINGERS:  # the Barrett's fingers close with increasing joint values
        for jn in (prox, dist):
            a, b = locked.details["joints_after_close"][jn], locked.details["final_joints"][jn]
            assert b <= a + s.self_locking_slack_rad + 0.002  # the joint limits are soft by a few mrad
        assert driven.details["final_joints"][prox] > driven.details["joints_after_close"][prox] + 0.5


def test_lift_failures_settings_overrides_are_parsed_and_bad_ones_named():
    """scripts/lift_failures.py --set FIELD=VALUE: booleans and numbers; an unknown field or a bad value is named."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    import lift_failures

    s = lift_failures.lift_settings(["self_locking_fingers=false", "finger_force=30"])
    assert s.self_locking_fingers is False and s.finger_force == 30.0
    assert lift_failures.lift_settings([]) == LiftSettings()
    for bad, word in [("nope=1", "nope"), ("self_locking_fingers=maybe", "self_locking_fingers"),
                      ("finger_force=strong", "finger_force"), ("friction=1", "friction")]:
        with pytest.raises(ValueError, match=word):
            lift_failures.lift_settings([bad])
