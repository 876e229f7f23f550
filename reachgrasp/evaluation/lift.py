"""Lift test in MuJoCo: close the hand on the object, lift 10 cm, hold, and check the object came along.

The hand is **free-floating** (no arm is simulated): its palm is a free body welded to a mocap body that follows a
scripted trajectory; gravity is compensated on the hand bodies (``gravcomp``). Its links are the URDF collision
meshes of the hand links (``Hand.link_meshes``): a convex link as its hull, a link that is not convex (the Barrett's
curved fingertips, whose hull would fill their concave grasping face) as its V-HACD pieces
(``LiftSettings.hand_convex_pieces``; MuJoCo collides every mesh geom as its convex hull), on the hand's URDF joint
tree expressed in the palm frame. Each hand DOF is one force-limited position actuator on its driving joint; coupled joints (Fetch: the
second finger; Barrett: the second finger's spread, each finger's distal joint at 0.344 x proximal) follow through
joint equality constraints. Breakaway DOFs (Barrett fingers, ``LiftSettings.breakaway_fingers``) model the hand's
clutch: once the proximal link is blocked by a contact of its own (its joint 0.05 rad behind the motor's target while
the proximal link touches something), the coupling is released, the proximal joint is held where it stopped and the
distal joint closes on its own force-limited drive, as GraspIt!'s autograsp closes them. A finger stopped by its
fingertip alone stays coupled and stalls at its drive limit: the clutch slips only when the inner link is stopped
(BarrettHand BH8-262 manual, "TorqueSwitch Operation"; GraspIt! ``BreakAwayDOF``). The joints of breakaway fingers are
worm-driven and self-locking (``LiftSettings.self_locking_fingers``; the same manual: the inner link holds its
position while the clutch free-wheels): the drive closes them, a load on the finger cannot open them. DOFs that
GraspIt does not close (Barrett spread) are held at their pre-grasp value.

Hand link pairs that the robot's SRDF disables (never in contact, or adjacent) do not collide with each other
(``LiftSettings.srdf_excludes``): the links are convex hulls, which overlap where the real links do not.

World: the scene's obstacles and the robot's static environment (floor, table, walls) as static geoms (primitives;
mesh obstacles as their convex hull), the object as a free body with the given mass at its centre of mass
(inertia of its convex hull, scaled to the mass) and its collision geometry: the convex pieces of its collision mesh
(``collision_vhacd.stl``) where present, else the convex hull of its mesh (MuJoCo collides meshes as hulls anyway).

Sequence (timestep 2 ms, gravity on, elliptic friction cones, friction 1.0 sliding / 0.005 torsional / 1e-4 rolling):

1. settle 0.2 s: hand at the grasp's palm pose (``pose_in_base``) with the pre-grasp opening
   (``grasp.pregrasp_dofs`` if present, else fully open), object resting;
2. close: the closing DOFs' targets move to their closed limit at the driving joints' URDF velocity limits (Fetch
   0.05 m/s per finger, Barrett 2.0 rad/s; ``LiftSettings.velocity_limited_closing``), the fingers following with
   limited force, and on past the limit by the drive's force limit over its servo gain (Fetch 2 cm, Barrett 0.083
   rad; ``LiftSettings.stall_at_force_limit``): a finger stalled on the object pushes with its force limit wherever
   it stalls, as a gripper commanded closed with a maximum effort does (ROS ``control_msgs/GripperCommand``:
   ``position`` and ``max_effort``), not with a servo's pull towards its closed limit (on the Fetch's 3000 N/m, 42 N
   on a 2.8 cm handle). The closing ends when the targets arrived and the fingers stall (every hand joint slower
   than 5 mm/s or 5 mrad/s for 50 ms), at least 0.3 s, at most 1 s after the targets arrived;
3. lift: the mocap rises ``lift_height`` along world +z over 1 s (minimum-jerk profile);
4. hold ``hold_seconds``.

Success: the object rose by at least 80 % of the lift (``object_rise_m``) and touches the hand at the end.
``object_drop_m`` is the lift minus the rise (>= 0); ``slip_m`` is how far the object moved in the palm frame
between the end of closing and the end of the hold. MuJoCo is deterministic: ``seed`` does not change the run
(kept for a uniform evaluation API).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["LiftResult", "LiftSettings", "simulate_lift", "ycb_mass", "build_lift_model", "render_png"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class LiftSettings:
    """Simulation constants (SI units)."""

    timestep: float = 0.002
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)
    settle_s: float = 0.2
    close_min_s: float = 0.3
    close_max_s: float = 1.0
    lift_s: float = 1.0
    stall_speed: float = 0.005  # joint speed (rad/s or m/s) below which a finger has stalled
    stall_s: float = 0.05
    success_ratio: float = 0.8
    # force limits per DOF type: prismatic fingers (N), revolute finger joints (N m)
    finger_force: float = 60.0
    finger_torque: float = 2.5
    hold_torque: float = 5.0  # DOFs that do not close (Barrett spread)
    # hand link pairs the SRDF disables do not collide (their convex hulls overlap where the links do not)
    srdf_excludes: bool = True
    # breakaway fingers (Barrett): rigidly coupled until the proximal link is blocked; then the proximal joint is
    # held where it stopped and the distal joint closes on its own drive, as the hand's breakaway clutch does
    # (rigid coupling throughout otherwise)
    breakaway_fingers: bool = True
    blocked_rad: float = 0.05  # a driving joint this far behind its target is blocked (rad)
    # the clutch slips only while the proximal link itself touches something; False: whenever the driving joint lags
    # (a fingertip contact then releases the coupling too, which the hand's clutch does not do)
    breakaway_needs_proximal_contact: bool = True
    # breakaway fingers' joints cannot be opened by a load (worm drives): each joint's opening limit follows it
    self_locking_fingers: bool = True
    self_locking_slack_rad: float = 0.002
    # the closing targets move at the URDF's velocity limit of each driving joint (a step target otherwise)
    velocity_limited_closing: bool = True
    # a finger stalled on the object pushes with its drive's force limit wherever it stalls, as a gripper commanded
    # closed with a maximum effort does; False: the drives' targets stop at the closed limits, and a finger stalled
    # within (force limit / servo gain) of its closed limit pushes with only the servo's gain times that distance
    stall_at_force_limit: bool = True
    # the hand joints' limits (the URDF's, and the self-locking opening limits) are as stiff as the contacts (time
    # constant 2 timesteps); False: MuJoCo's default 20 ms, which a 60 N drive pushes about 1 cm past a hard stop
    stiff_joint_limits: bool = True
    # once the closing ends, each self-locking finger (``[hand.dofs] self_locking``) is stopped where it stalled: its
    # joints may close no further than ``self_locking_slack_rad``, as a BarrettHand finger whose motor the firmware
    # turns off or holds in place once it stalls (BH8-series manual, "Termination Conditions for Movement Commands").
    # Off by default: the rigid simulation keeps no squeeze in a finger so stopped (no compliance stores it), and
    # lifts the real hand holds are lost (README, the lift section); the drives then push on through the lift
    lock_stalled_fingers: bool = False
    # MuJoCo collides a mesh geom as its convex hull: a hand link that is not convex (the Barrett's curved distal
    # links, whose hull fills the concave grasping face) collides as its V-HACD pieces, as the object does; False:
    # every hand link as one hull
    hand_convex_pieces: bool = True


@dataclass
class LiftResult:
    success: bool
    object_rise_m: float
    object_drop_m: float
    slip_m: float
    details: dict[str, Any] = field(default_factory=dict)


# ----------------------------------------------------------------------------------------------------------
# masses
# ----------------------------------------------------------------------------------------------------------
def ycb_mass(object_id_or_path: str | Path) -> float:
    """Mass (kg) from an object's ``PROVENANCE.md`` ("Mass (kg): 0.411"). Accepts the object directory, any file in
    it (e.g. its mesh), the PROVENANCE.md itself, or a YCB id/name such as ``"003_cracker_box"`` (looked up in
    the bundled objects, :func:`reachgrasp.data.bundled_objects_dir`)."""
    p = Path(object_id_or_path)
    candidates = []
    if p.is_file():
        candidates.append(p if p.name == "PROVENANCE.md" else p.parent / "PROVENANCE.md")
    elif p.is_dir():
        candidates.append(p / "PROVENANCE.md")
    else:
        from reachgrasp.data import bundled_objects_dir

        root = bundled_objects_dir()
        candidates.append(root / str(object_id_or_path) / "PROVENANCE.md")
        if root.is_dir():
            candidates += sorted(root.glob(f"*{object_id_or_path}*/PROVENANCE.md"))
    for c in candidates:
        if c.is_file():
            m = re.search(r"Mass\s*\(kg\)\s*:\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)", c.read_text())
            if m:
                return float(m.group(1))
            raise ValueError(f"{c}: no 'Mass (kg): <value>' line")
    raise FileNotFoundError(f"no PROVENANCE.md found for {str(object_id_or_path)!r}")


# ----------------------------------------------------------------------------------------------------------
# MJCF
# ----------------------------------------------------------------------------------------------------------
def _quat_wxyz(R: F64) -> F64:
    from reachgrasp.rotations import matrix_to_quat

    q = matrix_to_quat(np.asarray(R, dtype=np.float64))  # (x, y, z, w)
    return np.array([q[3], q[0], q[1], q[2]])


def _pose_attr(T: F64) -> str:
    p, q = T[:3, 3], _quat_wxyz(T[:3, :3])
    return f'pos="{p[0]:.9g} {p[1]:.9g} {p[2]:.9g}" quat="{q[0]:.12g} {q[1]:.12g} {q[2]:.12g} {q[3]:.12g}"'


def _hull_vertices(mesh: Any) -> F64:
    import trimesh

    V = np.asarray(mesh.vertices, dtype=np.float64)
    try:
        h = trimesh.convex.convex_hull(mesh)
        V = np.asarray(h.vertices, dtype=np.float64)
    except Exception:  # qhull failures on degenerate pieces: MuJoCo hulls the raw vertices itself
        pass
    return V


def _link_pieces(mesh: Any, pieces: bool) -> list[F64]:
    """Vertices (n, 3) of the convex pieces a hand link collides as (link frame): its hull when the link is
    convex or ``pieces`` is off, else its V-HACD pieces (cached on disk, :func:`cached_decomposition_pieces`)."""
    if pieces and not mesh.is_convex:
        from reachgrasp.grasping.objects import cached_decomposition_pieces

        out = [v for v, _ in cached_decomposition_pieces(mesh)
               if len(v) >= 4 and np.linalg.matrix_rank(v - v.mean(0), tol=1e-6) == 3]  # fmt: skip
        if out:
            return out
    return [_hull_vertices(mesh)]


def _link_of(geom_name: str) -> str:
    """The hand link geom a piece's geom name belongs to (``g_<link>__<k>`` -> ``g_<link>``)."""
    return geom_name.split("__")[0]


def _mesh_asset(name: str, V: F64) -> str:
    return f'<mesh name="{name}" vertex="{" ".join(f"{v:.7g}" for v in V.ravel())}"/>'


def _object_meshes(scene: Any) -> list[Any]:
    """Convex pieces of the object (trimesh, object frame)."""
    import trimesh

    from reachgrasp.grasping.objects import _split_components

    obj = scene.object
    coll = getattr(obj, "collision_mesh", None)
    if coll is None and getattr(scene, "object_collision_path", None):
        coll = trimesh.load(scene.object_collision_path, force="mesh", process=True)
    if coll is not None:
        # pieces flat to numerical precision (V-HACD emits some) have no volume: MuJoCo refuses their hull
        pieces = [p for p in _split_components(coll) if len(p.vertices) >= 4
                  and np.linalg.matrix_rank(np.asarray(p.vertices) - np.asarray(p.vertices).mean(0), tol=1e-6) == 3]
        if pieces:
            return pieces
    return [obj.mesh.convex_hull]


def _obstacle_geom(ob: Any, name: str, fr: str) -> tuple[str, str]:
    """(asset xml, geom xml) of a static obstacle."""
    from reachgrasp.obstacles import Box, Cylinder, Sphere

    T = np.asarray(ob.T_base_obstacle, dtype=np.float64)
    if isinstance(ob, Box):
        h = 0.5 * np.asarray(ob.size)
        return "", f'<geom name="{name}" type="box" size="{h[0]:.9g} {h[1]:.9g} {h[2]:.9g}" {_pose_attr(T)} {fr}/>'
    if isinstance(ob, Sphere):
        return "", f'<geom name="{name}" type="sphere" size="{ob.radius:.9g}" {_pose_attr(T)} {fr}/>'
    if isinstance(ob, Cylinder):
        return "", f'<geom name="{name}" type="cylinder" size="{ob.radius:.9g} {0.5 * ob.length:.9g}" {_pose_attr(T)} {fr}/>'
    m = ob.to_trimesh()  # base frame
    return _mesh_asset(f"{name}_mesh", _hull_vertices(m)), f'<geom name="{name}" type="mesh" mesh="{name}_mesh" {fr}/>'


def _hand_body(kin: Any, link: str) -> str:
    """Name of the MuJoCo body that carries ``link``'s geoms (``palm`` for links fixed to the palm)."""
    j = int(kin.link_joint[kin.link_names.index(link)])
    return "palm" if j < 0 else f"b_{kin.joint_names[j]}"


def _hand_excludes(hand: Any, srdf_pairs: Sequence[tuple[str, str]]) -> list[str]:
    """``<exclude>`` elements for the hand link pairs the robot's SRDF disables (never in contact, or adjacent).

    The links are convex hulls here, larger than the links themselves (the Barrett palm's hull overlaps its
    proximal finger links by about 1 cm at full spread). MuJoCo already skips parent-child bodies; the SRDF's other
    hand pairs are the ones the real links cannot reach.
    """
    kin = hand.kin
    links = set(kin.link_names)
    out: set[tuple[str, str]] = set()
    for a, b in srdf_pairs:
        if a in links and b in links:
            ba, bb = sorted((_hand_body(kin, a), _hand_body(kin, b)))
            if ba != bb:
                out.add((ba, bb))
    return [f'<exclude body1="{a}" body2="{b}"/>' for a, b in sorted(out)]


def _hand_xml(hand: Any, s: LiftSettings, fr: str) -> tuple[list[str], str, list[str], list[str], dict[str, Any]]:
    """Assets, palm body xml (free joint, children), actuators, equalities and index info of the hand."""
    kin = hand.kin
    meshes = hand.link_meshes()  # link frame
    assets = []
    geoms_of: dict[int, list[str]] = {}
    for li, link in enumerate(kin.link_names):
        if link not in meshes:
            continue
        j = int(kin.link_joint[li])
        for q, V in enumerate(_link_pieces(meshes[link], s.hand_convex_pieces)):
            mname, gname = f"hand_{link}" + (f"__{q}" if q else ""), f"g_{link}" + (f"__{q}" if q else "")
            assets.append(_mesh_asset(mname, V))
            geoms_of.setdefault(j, []).append(
                f'<geom name="{gname}" type="mesh" mesh="{mname}" {_pose_attr(kin.T_joint_link[li])} {fr} '
                f'density="5000" rgba="0.3 0.3 0.35 1"/>')  # ~0.1 kg fingers; lighter ones chatter at 2 ms
    children: dict[int, list[int]] = {}
    for j in range(len(kin.joint_names)):
        children.setdefault(int(kin.parent[j]), []).append(j)

    def body(j: int) -> str:
        jn = kin.joint_names[j]
        ax = kin.axis[j]
        typ = "slide" if kin.prismatic[j] else "hinge"
        lo, hi = kin.lower[j], kin.upper[j]
        damp = 150.0 if kin.prismatic[j] else 0.4
        limit_ref = f' solreflimit="{2 * s.timestep:g} 1"' if s.stiff_joint_limits else ""
        inner = "".join(body(c) for c in children.get(j, []))
        return (f'<body name="b_{jn}" {_pose_attr(kin.T_parent_joint[j])} gravcomp="1">'
                f'<joint name="{jn}" type="{typ}" axis="{ax[0]:.9g} {ax[1]:.9g} {ax[2]:.9g}" range="{lo:.9g} {hi:.9g}" '
                f'limited="true"{limit_ref} damping="{damp}" armature="0.001"/>'
                + "".join(geoms_of.get(j, [])) + inner + "</body>")

    palm = ('<body name="palm" gravcomp="1"><freejoint name="palm_free"/>'
            '<inertial pos="0 0 0" mass="0.5" diaginertia="0.002 0.002 0.002"/>'
            + "".join(geoms_of.get(-1, [])) + "".join(body(c) for c in children.get(-1, [])) + "</body>")
    acts, eqs = [], []
    plan: list[tuple[int, float]] = []  # per actuator: its DOF and its target's ratio to the DOF's motor
    breaks: list[tuple[int, str]] = []  # (DOF, coupling equality) that breaks away when the DOF's drive is blocked
    locks: list[tuple[int, str]] = []  # (DOF, equality holding its drive joint where it broke away)
    overshoot: list[float] = []  # per DOF: how far past a position its drive's target must be to push at the limit
    for k, d in enumerate(hand.config.dofs):
        drive = d.drive
        j = kin.joint_names.index(drive)
        closing = hand.close_velocity[k] != 0
        if kin.prismatic[j]:
            f, kp = s.finger_force, 3000.0
        else:
            f, kp = (s.finger_torque if closing else s.hold_torque), 30.0
        overshoot.append(f / kp if closing else 0.0)
        acts.append(f'<position name="a_{d.name}" joint="{drive}" kp="{kp}" forcelimited="true" '
                    f'forcerange="{-f} {f}" ctrllimited="false"/>')
        plan.append((k, 1.0))
        for cj, ratio in d.coupled.items():
            eqs.append(f'<joint name="couple_{cj}" joint1="{cj}" joint2="{drive}" polycoef="0 {ratio:.12g} 0 0 0" '
                       f'solref="{2 * s.timestep:g} 1"/>')
            if s.breakaway_fingers and hand.breakaway[k] and closing:
                # its own drive, following the DOF's motor; it takes over when the coupling breaks away
                acts.append(f'<position name="a_{d.name}__{cj}" joint="{cj}" kp="{kp}" forcelimited="true" '
                            f'forcerange="{-f} {f}" ctrllimited="false"/>')
                plan.append((k, float(ratio)))
                breaks.append((k, f"couple_{cj}"))
        if any(b[0] == k for b in breaks):  # the clutch holds the proximal link once it broke away
            eqs.append(f'<joint name="lock_{drive}" joint1="{drive}" polycoef="0 0 0 0 0" active="false" '
                       f'solref="{2 * s.timestep:g} 1"/>')
            locks.append((k, f"lock_{drive}"))
    return assets, palm, acts, eqs, {"actuators": plan, "breakaway": breaks, "locks": locks, "stall_overshoot": overshoot}


def build_lift_model(scene: Any, mass_kg: float, settings: LiftSettings | None = None) -> tuple[str, dict[str, Any]]:
    """The MJCF (string) of the lift test and name info: table/obstacles static, object free, hand on a mocap weld."""
    s = settings or LiftSettings()
    if not (mass_kg > 0 and math.isfinite(mass_kg)):
        raise ValueError(f"mass_kg must be positive, got {mass_kg!r}")
    mu = " ".join(f"{v:g}" for v in s.friction)
    fr = f'friction="{mu}" condim="4"'
    assets: list[str] = []
    world: list[str] = []
    statics = list(getattr(scene.robot, "environment", []) or []) + list(scene.obstacles)
    for i, ob in enumerate(statics):
        a, g = _obstacle_geom(ob, f"static_{i}", fr + ' rgba="0.6 0.5 0.4 1"')
        if a:
            assets.append(a)
        world.append(g)
    # object: convex pieces, explicit inertia (hull, scaled to the mass) at the object's centre of mass
    pieces = _object_meshes(scene)
    ogeoms = []
    for i, p in enumerate(pieces):
        assets.append(_mesh_asset(f"obj_{i}", _hull_vertices(p)))
        ogeoms.append(f'<geom name="obj_{i}" type="mesh" mesh="obj_{i}" {fr} rgba="0.8 0.2 0.2 1"/>')
    hull = scene.object.mesh.convex_hull
    com = np.asarray(scene.object.center_of_mass, dtype=np.float64)
    I = np.asarray(hull.moment_inertia, dtype=np.float64) * (mass_kg / max(hull.volume, 1e-12))
    I = 0.5 * (I + I.T)
    ev = np.linalg.eigvalsh(I)
    if ev.min() <= 1e-12:
        I = I + np.eye(3) * 1e-7
    full = f"{I[0, 0]:.9g} {I[1, 1]:.9g} {I[2, 2]:.9g} {I[0, 1]:.9g} {I[0, 2]:.9g} {I[1, 2]:.9g}"
    To = np.asarray(scene.T_base_object, dtype=np.float64)
    world.append(f'<body name="object" {_pose_attr(To)}><freejoint name="object_free"/>'
                 f'<inertial pos="{com[0]:.9g} {com[1]:.9g} {com[2]:.9g}" mass="{mass_kg:.9g}" fullinertia="{full}"/>'
                 + "".join(ogeoms) + "</body>")
    hassets, palm, acts, eqs, hinfo = _hand_xml(scene.hand, s, fr)
    assets += hassets
    world.append('<body name="target" mocap="true"><geom type="sphere" size="0.005" contype="0" conaffinity="0" '
                 'rgba="0 1 0 0.3"/></body>')
    world.append(palm)
    eqs.append('<weld body1="palm" body2="target" relpose="0 0 0 1 0 0 0" solref="0.01 1"/>')
    excludes = _hand_excludes(scene.hand, getattr(scene.robot, "srdf_pairs", None) or []) if s.srdf_excludes else []
    xml = (
        '<mujoco model="reachgrasp_lift">'
        f'<option timestep="{s.timestep}" gravity="0 0 -9.81" cone="elliptic" impratio="10" integrator="implicitfast"/>'
        '<compiler angle="radian" inertiafromgeom="auto" boundmass="0.001" boundinertia="1e-7"/>'
        '<visual><global offwidth="640" offheight="480"/></visual>'
        # stiff contacts (time constant 2 timesteps, impedance 0.95-0.99 within 1 mm): a 60 N pinch sinks ~1 mm
        f'<default><geom solref="{2 * s.timestep:g} 1" solimp="0.95 0.99 0.001 0.5 2"/></default>'
        "<asset>" + "".join(assets) + "</asset>"
        '<worldbody><light pos="0.5 0 3" dir="0 0 -1" directional="true"/>' + "".join(world) + "</worldbody>"
        "<equality>" + "".join(eqs) + "</equality>"
        "<actuator>" + "".join(acts) + "</actuator>"
        + ("<contact>" + "".join(excludes) + "</contact>" if excludes else "")
        + "</mujoco>"
    )
    return xml, {"n_object_pieces": len(pieces), "hand_pairs_excluded": len(excludes), **hinfo}


# ----------------------------------------------------------------------------------------------------------
# simulation
# ----------------------------------------------------------------------------------------------------------
def _palm_matrix(grasp: Any) -> F64:
    p = grasp.pose_in_base
    return p.matrix() if hasattr(p, "matrix") else np.asarray(p, dtype=np.float64)


def _dof_speed_limits(scene: Any, hand: Any) -> F64:
    """(n_dof,) the URDF velocity limit of each DOF's driving joint (rad/s or m/s); inf where the URDF gives none."""
    out = np.full(hand.n_dof, np.inf)
    model = getattr(scene.robot, "model_full", None)
    if model is None:
        return out
    for k, dof in enumerate(hand.config.dofs):
        if model.existJointName(dof.drive):
            j = model.joints[model.getJointId(dof.drive)]
            v = float(model.velocityLimit[j.idx_v])
            if math.isfinite(v) and v > 0:
                out[k] = v
    return out


def _min_jerk(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)


def simulate_lift(scene: Any, grasp: Any, mass_kg: float, lift_height: float = 0.10, hold_seconds: float = 1.0,
                  seed: int = 0, settings: LiftSettings | None = None, snapshot: str | Path | None = None) -> LiftResult:
    """Simulate closing the free-floating hand at ``grasp`` on the object, lifting and holding (module docstring).

    ``snapshot``: write a PNG of the end of the hold there (needs an OpenGL backend: ``MUJOCO_GL=egl`` or
    ``osmesa``; ``details["snapshot"]`` says whether it was written).
    """
    import sys

    if snapshot is not None and "mujoco" not in sys.modules:
        os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering; read when mujoco is first imported
    import mujoco

    s = settings or LiftSettings()
    hand = scene.hand
    xml, info = build_lift_model(scene, mass_kg, s)
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    T_palm = _palm_matrix(grasp)
    pre = getattr(grasp, "pregrasp_dofs", None)
    close_limit = hand.closed_dofs
    open_dofs = hand.open_dofs
    if pre is not None and len(pre) == hand.n_dof:
        d0 = hand.clamp(np.asarray(pre, dtype=np.float64))
    else:
        d0 = open_dofs
        if getattr(grasp, "dofs", None) is not None:  # keep the planned spread of DOFs that do not close
            d0 = np.where(hand.close_velocity == 0, hand.clamp(np.asarray(grasp.dofs, dtype=np.float64)), d0)
    # initial state
    palm_q = _quat_wxyz(T_palm[:3, :3])
    ja = m.joint("palm_free").qposadr[0]
    d.qpos[ja:ja + 3] = T_palm[:3, 3]
    d.qpos[ja + 3:ja + 7] = palm_q
    tid = m.body("target").mocapid[0]
    d.mocap_pos[tid] = T_palm[:3, 3]
    d.mocap_quat[tid] = palm_q
    qj = hand.joint_values(d0)[0]
    for jn, v in zip(hand.joint_names, qj):
        d.qpos[m.joint(jn).qposadr[0]] = v
    ctrl_open = d0.copy()
    act = info["actuators"]  # (DOF, ratio) per actuator
    act_dof = np.array([a[0] for a in act], dtype=np.int64)
    act_ratio = np.array([a[1] for a in act])

    def drive(motor: F64) -> None:
        """Actuator targets from the DOFs' motor positions (n_dof,)."""
        d.ctrl[:] = act_ratio * motor[act_dof]

    drive(ctrl_open)
    mujoco.mj_forward(m, d)

    obj_id = m.body("object").id
    hand_bodies = {m.body("palm").id} | {m.body(f"b_{jn}").id for jn in hand.joint_names}
    hand_dofadr = np.array([m.joint(jn).dofadr[0] for jn in hand.joint_names])

    def step(n: int) -> None:
        mujoco.mj_step(m, d, nstep=max(int(n), 1))

    def obj_pos() -> F64:
        return d.xipos[obj_id].copy()  # centre of mass, world

    def palm_T() -> F64:
        T = np.eye(4)
        T[:3, :3] = d.xmat[m.body("palm").id].reshape(3, 3)
        T[:3, 3] = d.xpos[m.body("palm").id]
        return T

    def hand_contacts() -> tuple[set[str], set[str]]:
        """(hand geoms touching the object, hand geom / other geom pairs touching: the table, obstacles, the hand)."""
        links, others = set(), set()
        for c in d.contact[: d.ncon]:
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            if b1 == obj_id and b2 in hand_bodies:
                links.add(_link_of(m.geom(c.geom2).name))  # a link's pieces count as the link
            elif b2 == obj_id and b1 in hand_bodies:
                links.add(_link_of(m.geom(c.geom1).name))
            elif obj_id not in (b1, b2) and {b1, b2} & hand_bodies:
                names = (_link_of(m.geom(c.geom1).name or f"geom{c.geom1}"),
                         _link_of(m.geom(c.geom2).name or f"geom{c.geom2}"))
                others.add("/".join(sorted(names)))
        return links, others

    dt = s.timestep
    step(s.settle_s / dt)
    p_rest = obj_pos()
    # close until stall: the targets ramp from the opening to the closed limits (with stall_at_force_limit: past
    # them, by the drive's force limit over its servo gain) at the joints' speed limits
    closing = hand.close_velocity != 0
    over = np.asarray(info["stall_overshoot"]) if s.stall_at_force_limit else 0.0
    close_target = close_limit + np.sign(close_limit - ctrl_open) * over
    vmax = _dof_speed_limits(scene, hand) if s.velocity_limited_closing else np.full(hand.n_dof, np.inf)
    span = np.abs(close_target - ctrl_open)
    ramp_s = float(np.max(np.where(closing, span / vmax, 0.0), initial=0.0))
    t, still = 0.0, 0.0
    chunk = 5
    motor = ctrl_open.copy()
    advance = np.where(closing, np.sign(close_target - ctrl_open) * np.minimum(vmax * chunk * dt, span), 0.0)
    drive_qadr = np.array([m.jnt_qposadr[m.joint(dd.drive).id] for dd in hand.config.dofs], dtype=np.int64)
    breaks = [(k, m.equality(name).id) for k, name in info["breakaway"]]
    locks = [(k, m.equality(name).id) for k, name in info["locks"]]
    drive_body = np.array([m.body(f"b_{dd.drive}").id for dd in hand.config.dofs], dtype=np.int64)
    close_sign = np.sign(close_target - ctrl_open)
    locking = [(m.joint(jn).id, close_sign[k]) for k, dd in enumerate(hand.config.dofs)
               if s.self_locking_fingers and hand.breakaway[k] and closing[k] for jn in (dd.drive, *dd.coupled)]  # fmt: skip

    def self_lock() -> None:
        """Move each self-locking joint's opening limit up to where the joint is (less the slack)."""
        for j, sg in locking:
            q = float(d.qpos[m.jnt_qposadr[j]])
            if sg > 0:
                m.jnt_range[j, 0] = max(m.jnt_range[j, 0], q - s.self_locking_slack_rad)
            elif sg < 0:
                m.jnt_range[j, 1] = min(m.jnt_range[j, 1], q + s.self_locking_slack_rad)
    broke_away: list[int] = []

    def proximal_touching() -> NDArray[np.bool_]:
        """(n_dof,) the driving joint's link of each DOF touches another body."""
        if not s.breakaway_needs_proximal_contact:
            return np.ones(hand.n_dof, dtype=bool)
        if not d.ncon:
            return np.zeros(hand.n_dof, dtype=bool)
        return np.isin(drive_body, m.geom_bodyid[d.contact.geom[: d.ncon]].ravel())
    while t < ramp_s + s.close_max_s:
        motor = np.where(close_target >= ctrl_open, np.minimum(motor + advance, close_target),
                         np.maximum(motor + advance, close_target))
        drive(motor)
        reached = np.where(close_limit >= ctrl_open, np.minimum(motor, close_limit), np.maximum(motor, close_limit))
        lag = np.abs(reached - d.qpos[drive_qadr]) > s.blocked_rad  # the finger is blocked
        if breaks and lag.any():
            lag &= proximal_touching()  # by its proximal link
        for k, e in breaks:
            if lag[k] and d.eq_active[e]:
                d.eq_active[e] = 0
                if k not in broke_away:
                    broke_away.append(k)
        for k, e in locks:
            if lag[k] and not d.eq_active[e]:
                m.eq_data[e, 0] = d.qpos[drive_qadr[k]]
                d.eq_active[e] = 1
        step(chunk)
        self_lock()
        t += chunk * dt
        v = np.abs(d.qvel[hand_dofadr])
        still = still + chunk * dt if np.all(v < s.stall_speed) else 0.0
        if t >= max(s.close_min_s, ramp_s) and still >= s.stall_s:
            break
    close_time = t
    def joints() -> dict[str, float]:
        return {jn: float(d.qpos[m.joint(jn).qposadr[0]]) for jn in hand.joint_names}

    joints_closed = joints()
    if s.lock_stalled_fingers:
        for k, dd in enumerate(hand.config.dofs):
            if not (hand.self_locking[k] and closing[k]):
                continue
            for jn in (dd.drive, *dd.coupled):
                j = m.joint(jn).id
                q = float(d.qpos[m.jnt_qposadr[j]])
                if close_sign[k] > 0:
                    m.jnt_range[j, 1] = min(m.jnt_range[j, 1], q + s.self_locking_slack_rad)
                elif close_sign[k] < 0:
                    m.jnt_range[j, 0] = max(m.jnt_range[j, 0], q - s.self_locking_slack_rad)
    drive_forces = [float(v) for v in d.actuator_force]
    contacts_closed, others_closed = hand_contacts()
    p0 = obj_pos()
    T0 = palm_T()
    p_in_palm0 = np.linalg.inv(T0) @ np.r_[p0, 1.0]
    # lift
    n_lift = int(round(s.lift_s / dt))
    base = T_palm[:3, 3].copy()
    for k in range(0, n_lift, chunk):
        d.mocap_pos[tid] = base + np.array([0.0, 0.0, lift_height * _min_jerk((k + chunk) / n_lift)])
        step(chunk)
        self_lock()
    d.mocap_pos[tid] = base + np.array([0.0, 0.0, lift_height])
    step(hold_seconds / dt)
    p1 = obj_pos()
    T1 = palm_T()
    p_in_palm1 = np.linalg.inv(T1) @ np.r_[p1, 1.0]
    rise = float(p1[2] - p0[2])
    contacts_end, _ = hand_contacts()
    ok = rise >= s.success_ratio * lift_height and len(contacts_end) > 0
    details: dict[str, Any] = {
        "free_floating_hand": True,
        "close_seconds": close_time,
        "settle_drop_m": float(p_rest[2] - p0[2]),
        "contacts_after_close": sorted(contacts_closed),
        "other_contacts_after_close": sorted(others_closed),
        "object_shift_close_m": float(np.linalg.norm(p0 - p_rest)),
        "contacts_at_end": sorted(contacts_end),
        "hand_rise_m": float(T1[2, 3] - T0[2, 3]),
        "final_dofs": [float(d.qpos[m.joint(dd.drive).qposadr[0]]) for dd in hand.config.dofs],
        "joints_after_close": joints_closed,
        "final_joints": joints(),
        "broke_away": [hand.config.dofs[k].name for k in sorted(broke_away)],
        "drive_forces_after_close": drive_forces,  # per actuator (N or N m; info["actuators"] names its DOF)
        "max_penetration_m": float(max([-c.dist for c in d.contact[: d.ncon]], default=0.0)),
        "mass_kg": float(mass_kg),
        **info,
    }
    if snapshot is not None:
        details["snapshot"] = render_png(m, d, snapshot)
    return LiftResult(bool(ok), rise, float(max(0.0, lift_height - rise)),
                      float(np.linalg.norm(p_in_palm1[:3] - p_in_palm0[:3])), details)


def render_png(model: Any, data: Any, path: str | Path, width: int = 640, height: int = 480,
               lookat: Sequence[float] | None = None) -> bool:
    """Render the current state to a PNG (offscreen; needs MUJOCO_GL=egl/osmesa). Returns False if no GL backend."""
    try:
        import mujoco

        r = mujoco.Renderer(model, height, width)
        cam = mujoco.MjvCamera()
        cam.lookat[:] = data.xipos[model.body("object").id] if lookat is None else lookat
        cam.distance, cam.azimuth, cam.elevation = 0.6, 135.0, -25.0
        r.update_scene(data, camera=cam)
        img = r.render()
        r.close()
    except Exception:
        return False
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    plt.imsave(str(path), img)
    return True
