"""Hand model: GraspIt virtual contacts on the URDF links, FK against GraspIt's own kinematics, eigengrasps."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from reachgrasp.kinematics.collision_world import CollisionWorld
from reachgrasp.grasping.hand import Hand, approach_frame
from reachgrasp.grasping.objects import GraspObject

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
from graspit_model import load_graspit_hand  # noqa: E402

ROBOTS = ["fetch", "staubli_barrett"]
GRASPIT_XML = {
    "fetch": ROOT / "robots/fetch/graspit/fetch_gripper/fetch_gripper.xml",
    "staubli_barrett": ROOT / "robots/staubli_barrett/graspit/hand/BarrettBH8_280/BarrettBH8_280.xml",
}


@pytest.fixture(scope="module", params=ROBOTS)
def hand(request) -> Hand:
    return Hand.load(request.param)


@pytest.fixture(scope="module")
def fetch() -> Hand:
    return Hand.load("fetch")


@pytest.fixture(scope="module")
def barrett() -> Hand:
    return Hand.load("staubli_barrett")


def test_contacts_on_link_surfaces_with_outward_normals(hand: Hand) -> None:
    meshes = hand.link_meshes()
    assert hand.n_contacts == len(hand.contact_mu) == len(hand.contact_edges) > 0
    for k in range(hand.n_contacts):
        m = meshes[hand.contact_links[k]]
        p, n = hand.contact_positions_link[k], hand.contact_normals_link[k]
        _, d, tri = trimesh.proximity.closest_point(m, p[None])
        assert d[0] < 2e-3, f"contact {k} on {hand.contact_links[k]} is {1000 * d[0]:.2f} mm off the surface"
        assert n @ m.face_normals[tri[0]] > 0.9  # along the outward face normal
        # a little way out along n is outside the link, a little way in is inside (watertight links)
        if m.is_watertight:
            assert not m.contains((p + 3e-3 * n)[None])[0]
            assert m.contains((p - 3e-3 * n)[None])[0]
        assert np.isclose(np.linalg.norm(n), 1.0)
        assert hand.contact_edges[k].shape[1] == 6


def test_contacts_match_graspit_kinematics(hand: Hand) -> None:
    """Hand.contacts at the URDF DOFs of GraspIt DOF d == GraspIt's FK of the same contacts (palm frames equal)."""
    G = load_graspit_hand(GRASPIT_XML[hand.robot_config.name])
    lim = G.dof_limits()
    rng = np.random.default_rng(0)
    for _ in range(5):
        d = lim[:, 0] + rng.random(G.n_dof) * (lim[:, 1] - lim[:, 0])
        P, N = hand.contacts(hand.dofs_from_graspit(d)[None])
        for k, c in enumerate(G.contacts):
            T = G.link_transform(c.finger, c.link, d)
            p = (T[:3, :3] @ c.location + T[:3, 3]) / 1000.0
            n = T[:3, :3] @ c.normal
            # URDF distal coupling 0.344 q vs GraspIt d/3 + 4.9 deg: distal contacts may differ by a few mm
            distal = hand.contact_links[k] in ("bh_finger_13_link", "bh_finger_23_link", "bh_finger_33_link")
            tol, ang = (8e-3, 0.97) if distal else (0.6e-3, 0.999)
            assert np.linalg.norm(P[0, k] - p) < tol, (k, hand.contact_links[k], P[0, k], p)
            assert N[0, k] @ n > ang


def test_graspit_barrett_fk_matches_spec_numbers() -> None:
    """Our GraspIt DH reader reproduces graspit_spec.md 5.2 (Barrett model, mm, GraspIt palm frame)."""
    G = load_graspit_hand(ROOT / "robots/staubli_barrett/graspit/hand/Barrett/Barrett.xml")
    tips = {c.finger: c for c in G.contacts if c.mu == 1.0}

    def tip(f: int, d) -> tuple[np.ndarray, np.ndarray]:
        c = tips[f]
        T = G.link_transform(c.finger, c.link, np.asarray(d, float))
        return T[:3, :3] @ c.location + T[:3, 3], T[:3, :3] @ c.normal

    p, n = tip(0, [0, 0, 0, 0])
    assert np.allclose(p, [25.6, 152.4, 51.6], atol=0.1) and np.allclose(n, [0, 0, 1], atol=1e-3)
    p, n = tip(2, [0, 0, 0, 0])
    assert np.allclose(p, [0, -152.5, 51.6], atol=0.1) and np.allclose(n, [0, -0.112, 0.994], atol=1e-3)
    p, n = tip(0, [1.13, 0.79, 0.79, 0.79])
    assert np.allclose(p, [89.1, 29.5, 104.2], atol=0.1) and np.allclose(n, [-0.786, -0.371, 0.495], atol=1e-3)


def test_barrett_palm_contacts_and_finger_mapping(barrett: Hand) -> None:
    """GraspIt palm frame = approach_tran: palm contacts at z = 0 with normal +z; finger 1 at +x, thumb at -y."""
    P, N = barrett.contacts(barrett.dofs_from_graspit([0.0, 0.0, 0.0, 0.0])[None])
    palm = [k for k, l in enumerate(barrett.contact_links) if l == "bh_base_link"]
    assert len(palm) == 4
    assert np.allclose(P[0, palm, 2], 0.0, atol=0.5e-3) and np.allclose(N[0, palm], [0, 0, 1], atol=1e-6)
    f1 = [k for k, l in enumerate(barrett.contact_links) if l == "bh_finger_12_link"]
    th = [k for k, l in enumerate(barrett.contact_links) if l == "bh_finger_32_link"]
    assert np.all(P[0, f1, 0] > 0.02) and np.all(P[0, f1, 1] > 0.05)  # finger 1: x = +25 mm, pointing +y open
    assert np.all(P[0, th, 1] < -0.05)


def test_fetch_mapping(fetch: Hand) -> None:
    """GraspIt d0 = 0 pads at y = -/+17.85 mm, x 154-176 mm; GraspIt's 'l' finger (+y) is the URDF r finger."""
    assert fetch.n_dof == 1 and fetch.n_eigen == 1
    P, N = fetch.contacts(fetch.dofs_from_graspit([0.0])[None])
    for k, link in enumerate(fetch.contact_links):
        if link == "r_gripper_finger_link":
            assert np.isclose(P[0, k, 1], 0.01785, atol=0.5e-3) and N[0, k, 1] < -0.99
        elif link == "l_gripper_finger_link":
            assert np.isclose(P[0, k, 1], -0.01785, atol=0.5e-3) and N[0, k, 1] > 0.99
        else:
            assert link == "gripper_link" and N[0, k, 0] > 0.99
    # approach frame: origin 135 mm along x, z = +x (graspit_spec 1.2)
    A = fetch.T_palm_approach
    assert np.allclose(A[:3, 3], [0.135, 0, 0]) and np.allclose(A[:3, 2], [1, 0, 0]) and np.allclose(A[:3, 0], [0, 1, 0])
    # one GraspIt DOF unit = 10 mm per finger
    q = fetch.joint_values(fetch.dofs_from_graspit([1.0]))[0]
    assert np.allclose(q, 0.01815 + 0.01)


def test_eigengrasps(hand: Hand) -> None:
    assert hand.eigengrasps.shape == (hand.n_eigen, hand.n_dof)
    assert np.allclose(np.linalg.norm(hand.eigengrasps, axis=1), 1.0)
    assert np.all(hand.amp_lower < 0) and np.all(hand.amp_upper > 0)
    rng = np.random.default_rng(1)
    a = hand.amp_lower + rng.random((500, hand.n_eigen)) * (hand.amp_upper - hand.amp_lower)
    d = hand.dofs_from_amplitudes(a)
    assert np.all(d >= hand.dof_lower - 1e-12) and np.all(d <= hand.dof_upper + 1e-12)
    q = hand.joint_values(d)
    assert np.all(q >= hand.kin.lower - 1e-9) and np.all(q <= hand.kin.upper + 1e-9)
    # round trip where nothing is clamped
    small = 0.05 * (hand.amp_upper - hand.amp_lower) * (rng.random((50, hand.n_eigen)) - 0.5)
    dd = hand.dofs_from_amplitudes(small)
    assert np.allclose(hand.amplitudes_from_dofs(dd), small, atol=1e-12)
    # origin maps to itself
    assert np.allclose(hand.dofs_from_amplitudes(np.zeros((1, hand.n_eigen)))[0], hand.eg_origin)


def test_barrett_eigengrasp_origin(barrett: Hand) -> None:
    assert np.allclose(barrett.eg_origin, [1.13, 0.79 - 0.0858, 0.79 - 0.0858, 0.79 - 0.0858])
    assert np.allclose(barrett.eigengrasps[1], [0, 1, 1, 1] / np.sqrt(3))
    assert np.allclose(barrett.amp_lower, -4) and np.allclose(barrett.amp_upper, 4)
    q = barrett.joint_values([[0.3, 1.0, 1.0, 1.0]])[0]
    names = barrett.joint_names
    assert np.isclose(q[names.index("bh_j21_joint")], 0.3) and np.isclose(q[names.index("bh_j13_joint")], 0.3442622950819672)


def test_coupling_matches_urdf_mimic(hand: Hand) -> None:
    import xml.etree.ElementTree as ET

    root = ET.parse(hand.robot_config.urdf).getroot()
    for j in root.iter("joint"):
        m = j.find("mimic")
        if m is None or j.get("name") not in hand.joint_names:
            continue
        i, src = hand.joint_names.index(j.get("name")), hand.joint_names.index(m.get("joint"))
        k = int(np.argmax(hand.coupling[src]))
        assert np.isclose(hand.coupling[i, k], float(m.get("multiplier", 1.0)) * hand.coupling[src, k])


def test_fk_matches_pinocchio(hand: Hand) -> None:
    import pinocchio as pin

    from reachgrasp.grasping.hand import build_hand_kinematics

    cfg = hand.robot_config
    _, model, _, T_world_palm = build_hand_kinematics(cfg, hand.joint_names, hand.link_names)
    data = model.createData()
    rng = np.random.default_rng(2)
    d = hand.dof_lower + rng.random(hand.n_dof) * (hand.dof_upper - hand.dof_lower)
    q = pin.neutral(model)
    for j, v in zip(hand.joint_names, hand.joint_values(d)[0]):
        q[model.joints[model.getJointId(j)].idx_q] = v
    pin.framesForwardKinematics(model, data, q)
    T = hand.link_transforms(d[None])[0]
    for i, name in enumerate(hand.link_names):
        ref = np.linalg.inv(T_world_palm) @ data.oMf[model.getFrameId(name)].homogeneous
        assert np.allclose(T[i], ref, atol=1e-9), name


def test_approach_frame_rule() -> None:
    assert np.allclose(approach_frame([0, 0, 0], [0, 0, 1]), np.eye(4))


def test_in_collision_box(hand: Hand) -> None:
    box = GraspObject(trimesh.creation.box([0.3, 0.3, 0.3]), name="big")
    world = CollisionWorld()
    world.add_object(box)
    d = hand.eg_origin
    assert hand.in_collision(np.eye(4), d, world)  # hand inside the box
    T = np.eye(4)
    T[:3, 3] = [2.0, 0.0, 0.0]
    assert not hand.in_collision(T, d, world)
    assert len(hand.collision_objects(d)) == len(hand.geometries)


def test_fetch_autograsp_box_between_fingers(fetch: Hand) -> None:
    T = np.eye(4)
    T[:3, 3] = [0.175, 0.0, 0.0]  # between the pads (palm frame = world here)
    obj = GraspObject(trimesh.creation.box([0.03, 0.04, 0.04]), name="box", T_base_object=T)
    world = CollisionWorld()
    world.add_object(obj)
    start = fetch.dof_upper.copy()
    assert not fetch.in_collision(np.eye(4), start, world)
    r = fetch.autograsp(np.eye(4), start, world, obj)
    assert not r.in_collision
    # stopped at contact: the pads' inner faces (y = +-(q - 0.3 mm)) are at the box faces y = +-20 mm
    assert 0.0200 < r.dofs[0] < 0.0206
    assert not fetch.in_collision(np.eye(4), r.dofs, world)
    assert fetch.in_collision(np.eye(4), r.dofs - 0.0005, world)
    links = set(r.contact_links)
    assert links == {"l_gripper_finger_link", "r_gripper_finger_link"}
    P, N = r.contact_points_world, r.contact_normals_world
    yl = P[np.array(r.contact_links) == "l_gripper_finger_link", 1]
    yr = P[np.array(r.contact_links) == "r_gripper_finger_link", 1]
    assert np.allclose(yl, -0.02, atol=1e-4) and np.allclose(yr, 0.02, atol=1e-4)  # opposite faces
    assert np.all(N[:, 1] * P[:, 1] >= -1e-9)  # outward normals
    assert np.all(np.abs(N[:, 1]) > 0.95)  # one patch per pad: its normal across the closing direction


def test_fetch_autograsp_stopped_beside_the_object_reports_no_contact(fetch: Hand) -> None:
    """A thin wall 1.5 mm beside a box's vertical edge stops the left pad 3.5 mm short of the box: that pad reports no
    contact (the near-sample fallback is for a link whose hull touches the object); the right pad closes onto it."""
    import coal
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", 45, degrees=True).as_matrix()  # an edge towards each pad, at y = +-21.2 mm
    T[:3, 3] = [0.175, 0.0, 0.0]
    obj = GraspObject(trimesh.creation.box([0.03, 0.03, 0.04]), name="box", T_base_object=T)
    edge = 0.015 * np.sqrt(2.0)
    world = CollisionWorld()
    world.add_object(obj)
    T_wall = np.eye(4)
    T_wall[:3, 3] = [0.175, -edge - 0.0025, 0.0]  # 2 mm thick, 1.5 mm from the edge
    world.add("wall", coal.Box(0.06, 0.002, 0.04), T_wall)
    start = fetch.dof_upper.copy()
    assert not fetch.in_collision(np.eye(4), start, world)
    r = fetch.autograsp(np.eye(4), start, world, obj)
    assert not r.in_collision
    left, right = r.joint_values
    assert edge + 0.0033 < left < edge + 0.0040 and edge < right < edge + 0.0006  # the left pad stopped by the wall
    assert set(r.contact_links) == {"r_gripper_finger_link"}
    assert np.all(np.abs(r.contact_points_world[:, 1] - edge) < 1.5e-3)  # on the faces at the edge, within 1 mm
    T_g = fetch._geometry_transforms_q(np.asarray(r.joint_values))
    g_left = [i for i, li in enumerate(fetch.geom_link) if fetch.kin.link_names[li] == "l_gripper_finger_link"]
    left_pad = [fetch.geometries[i] for i in g_left]
    assert world.geometries_near(left_pad, T_g[g_left], 1e-3, "wall")
    assert not world.geometries_near(left_pad, T_g[g_left], 1e-3, "object")
    assert world.geometries_near(left_pad, T_g[g_left], 5e-3, "object")  # within the fallback's 5 mm


def test_barrett_autograsp_cylinder(barrett: Hand) -> None:
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]  # axis along palm x, across the fingers' closing plane
    T[:3, 3] = [0.0, 0.0, 0.1]
    obj = GraspObject(trimesh.creation.cylinder(radius=0.03, height=0.15), name="cyl", T_base_object=T)
    world = CollisionWorld()
    world.add_object(obj)
    start = np.array([0.0, 0.0, 0.0, 0.0])
    r = barrett.autograsp(np.eye(4), start, world, obj)
    assert not r.in_collision and r.dofs[0] == 0.0  # spread does not move
    assert np.all(r.dofs[1:] > 0.3)
    assert not barrett.in_collision(np.eye(4), r.dofs, world)
    assert len(r.contact_points_world) >= 3 and len({l[:12] for l in r.contact_links}) == 3  # all three fingers
    d = np.linalg.norm(r.contact_points_world[:, [1, 2]] - [0.0, 0.1], axis=1)
    assert np.allclose(d, 0.03, atol=1e-3)  # on the cylinder surface


def test_bad_hand_config(tmp_path: Path) -> None:
    from reachgrasp.grasping.hand import HandConfigError
    from reachgrasp.kinematics.robot import RobotConfig

    cfg = RobotConfig.load("fetch")
    raw = {**cfg.raw, "hand": {**cfg.raw["hand"], "eigengrasps": [[1.0, 2.0]]}}
    bad = RobotConfig.from_dict(raw, cfg.path)
    with pytest.raises(HandConfigError, match="eigengrasps"):
        Hand.load(bad)


def test_split_modules_are_re_exported_from_hand():
    """hand.py keeps exporting what moved to hand_config.py and autograsp.py (same objects)."""
    from reachgrasp.grasping import autograsp as A
    from reachgrasp.grasping import hand as H
    from reachgrasp.grasping import hand_config as C

    for name in ("HandConfig", "DofSpec", "HandContact", "HandConfigError", "load_hand_contacts"):
        assert getattr(H, name) is getattr(C, name)
    for name in ("AutograspResult", "autograsp"):
        assert getattr(H, name) is getattr(A, name)


def test_contact_search_over_near_samples_only_finds_the_same_contacts(barrett: Hand, monkeypatch) -> None:
    """Closing on a concave object from random poses: the contacts found from the link samples near the object's box
    are those found from all samples."""
    from scipy.spatial.transform import Rotation

    from reachgrasp.grasping import autograsp as A

    mug = trimesh.creation.annulus(r_min=0.03, r_max=0.04, height=0.09, sections=24)
    rng = np.random.default_rng(2)
    closed = []
    for k in range(24):
        T = np.eye(4)
        T[:3, :3] = Rotation.random(random_state=k).as_matrix()
        T[:3, 3] = rng.normal([0.0, 0.0, 0.11], 0.03)
        obj = GraspObject(mug, name="mug", T_base_object=T)
        world = CollisionWorld()
        world.add_object(obj)
        start = np.array([rng.uniform(0, np.pi), 0.0, 0.0, 0.0])
        closed.append((obj, world, barrett.autograsp(np.eye(4), start, world, obj)))
    touching = [(o, w, r) for o, w, r in closed if not r.in_collision and len(r.contact_points_world)]
    assert len(touching) >= 6
    monkeypatch.setattr(A, "_sample_reach", lambda obj: np.inf)  # every sample
    for obj, world, r in touching:
        hull_touches = A.touching_links(barrett, np.eye(4), r.joint_values, world, "object", 1e-3)
        P, N, links = A._object_contacts(barrett, np.eye(4), r.joint_values, obj, 1e-3, hull_touches)
        assert links == r.contact_links
        assert np.array_equal(P, r.contact_points_world) and np.array_equal(N, r.contact_normals_world)
