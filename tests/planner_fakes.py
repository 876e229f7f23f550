"""Small analytic stand-ins for Hand / GraspObject / CollisionWorld / Robot, following the hand.py contract.

A parallel-jaw gripper (approach +x from the palm, like GraspIt's Fetch gripper) and a box object with exact
closest points, so energy, annealing and planner tests do not depend on the real hand models.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np

from reachgrasp.grasping.quality import point_contact_edges


@dataclass
class AutograspResult:
    dofs: np.ndarray
    contact_points_world: np.ndarray
    contact_normals_world: np.ndarray
    in_collision: bool


def _tf(T):
    return coal.Transform3s(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def _T(t=(0.0, 0.0, 0.0)):
    T = np.eye(4)
    T[:3, 3] = t
    return T


class FakeWorld:
    """CollisionWorld contract: add(name, geometry, T_world); collides([(geom, T_world_geom)]) -> bool."""

    def __init__(self):
        self.items = []
        self._req = coal.CollisionRequest()
        self._res = coal.CollisionResult()

    def add(self, name, geometry, T_world):
        self.items.append((name, geometry, _tf(np.asarray(T_world, dtype=float))))

    def add_object(self, obj, name="object", T_world_object=None):
        self.add(name, obj.geometry, obj.T_base_object if T_world_object is None else T_world_object)

    def collides(self, geoms_with_T, names=None):
        for g, T in geoms_with_T:
            tf = _tf(T)
            for name, wg, wtf in self.items:
                if names is not None and name not in names:
                    continue
                self._res.clear()
                if coal.collide(g, tf, wg, wtf, self._req, self._res):
                    return True
        return False


class FakeBoxObject:
    """GraspObject contract for a box of full ``size`` (m) centred on its frame."""

    def __init__(self, size=(0.06, 0.06, 0.12)):
        import trimesh

        self.size = np.asarray(size, dtype=float)
        self.half = self.size / 2
        self.mesh = trimesh.creation.box(self.size)
        self.center_of_mass = np.zeros(3)
        self.max_radius = float(np.linalg.norm(self.half))
        self.geometry = coal.Box(*self.size)

    def closest_points(self, points):
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        h = self.half
        q = np.clip(p, -h, h)
        inside = np.all(np.abs(p) < h, axis=1)
        n = np.zeros_like(p)
        out = p - q
        d = np.linalg.norm(out, axis=1)
        ok = d > 1e-12
        n[ok] = out[ok] / d[ok, None]
        if np.any(inside | ~ok):
            idx = np.where(inside | ~ok)[0]
            gap = h - np.abs(p[idx])
            ax = np.argmin(gap, axis=1)
            s = np.sign(p[idx, ax])
            s[s == 0] = 1.0
            q[idx] = p[idx]
            q[idx, ax] = s * h[ax]
            n[idx] = 0.0
            n[idx, ax] = s
            d[idx] = -gap[np.arange(len(idx)), ax]
        return q, d, n


class FakeGripper:
    """Hand contract: 1 DOF = half gap w (m) in [0, 0.05]; palm box x in [0, 0.1]; fingers x in [0.1, 0.16].

    Approach frame at (0.1, 0, 0) with z = +x (GraspIt's rule gives x_A = y, y_A = z). Virtual contacts: two per
    finger pad (x = 0.12, 0.15; y = +-w; normals facing each other) and one on the palm front (normal +x).
    """

    name = "fake_gripper"
    n_dof = 1
    n_eigen = 1
    joint_names = ("finger_joint",)

    def __init__(self, mu=0.3):
        self.dof_lower = np.array([0.0])
        self.dof_upper = np.array([0.05])
        self.eigengrasps = np.array([[1.0]])
        self.eg_origin = np.array([0.025])
        self.amp_lower = np.array([-0.04])
        self.amp_upper = np.array([0.04])
        A = np.eye(4)
        A[:3, 0] = [0, 1, 0]
        A[:3, 1] = [0, 0, 1]
        A[:3, 2] = [1, 0, 0]
        A[:3, 3] = [0.1, 0, 0]
        self.T_palm_approach = A
        self.n_contacts = 5
        self.contact_mu = np.full(5, mu)
        self.contact_edges = [point_contact_edges(8) for _ in range(5)]
        self.palm = coal.Box(0.1, 0.06, 0.04)
        self.finger = coal.Box(0.06, 0.01, 0.02)

    def dofs_from_amplitudes(self, a):
        a = np.atleast_2d(np.asarray(a, dtype=float))
        return np.clip(self.eg_origin + a @ self.eigengrasps, self.dof_lower, self.dof_upper)

    def amplitudes_from_dofs(self, d):
        d = np.atleast_2d(np.asarray(d, dtype=float))
        return (d - self.eg_origin) @ self.eigengrasps.T

    def joint_values(self, dofs):
        return np.atleast_2d(np.asarray(dofs, dtype=float)).copy()

    def contacts(self, dofs):
        d = np.atleast_2d(np.asarray(dofs, dtype=float))
        N = len(d)
        w = d[:, 0]
        P = np.zeros((N, 5, 3))
        Nn = np.zeros((N, 5, 3))
        for k, (x, s) in enumerate([(0.12, 1), (0.15, 1), (0.12, -1), (0.15, -1)]):
            P[:, k, 0] = x
            P[:, k, 1] = s * w
            Nn[:, k, 1] = -s
        P[:, 4, 0] = 0.1
        Nn[:, 4, 0] = 1.0
        return P, Nn

    def _geoms(self, dofs):
        w = float(np.asarray(dofs).ravel()[0])
        return [
            (self.palm, _T((0.05, 0, 0))),
            (self.finger, _T((0.13, w + 0.005, 0))),
            (self.finger, _T((0.13, -w - 0.005, 0))),
        ]

    def collision_objects(self, dofs):
        return self._geoms(dofs)

    def link_transforms(self, dofs):
        d = np.atleast_2d(dofs)
        return np.stack([np.stack([T for _, T in self._geoms(q)]) for q in d])

    def in_collision(self, T_world_palm, dofs, world):
        T = np.asarray(T_world_palm)
        return world.collides([(g, T @ Tg) for g, Tg in self._geoms(dofs)])

    def autograsp(self, T_world_palm, dofs, world, obj):
        """Close the (coupled) fingers in 0.5 mm steps until one touches; contacts = pads of touching fingers."""
        T = np.asarray(T_world_palm)
        w = float(np.asarray(dofs).ravel()[0])

        def finger(s, ww):
            return (self.finger, T @ _T((0.13, s * (ww + 0.005), 0)))

        touching = []
        while w > 0.0:
            nw = max(w - 0.0005, 0.0)
            touching = [s for s in (1, -1) if world.collides([finger(s, nw)])]
            if touching:
                break
            w = nw
        touch_p, touch_n = [], []
        for s in touching:
            for x in (0.12, 0.15):
                touch_p.append((T @ np.array([x, s * w, 0, 1]))[:3])
                touch_n.append(T[:3, :3] @ np.array([0, s, 0.0]))  # object's outward normal (as Hand.autograsp)
        final = np.array([w])
        return AutograspResult(
            dofs=final,
            contact_points_world=np.array(touch_p).reshape(-1, 3),
            contact_normals_world=np.array(touch_n).reshape(-1, 3),
            in_collision=bool(self.in_collision(T, final, world)),
        )


@dataclass
class FakeRobot:
    name: str = "fake"
    T_ee_palm: np.ndarray = None
    environment: tuple = ()

    def __post_init__(self):
        if self.T_ee_palm is None:
            self.T_ee_palm = np.eye(4)


_SDF_CACHE = {}


def half_facing_sdf():
    """SDF on a small grid: reachable iff the palm's approach axis (its x axis) points away from the robot
    (base +x component > 0.5) and the EE is nearer than x = 0.75 m; so only the robot-facing side of an object
    at x = 0.7 m can be grasped reachably."""
    if "sdf" not in _SDF_CACHE:
        import math

        from reachgrasp.reachability.grid import GridSpec
        from reachgrasp.rotations import rpy_to_matrix
        from reachgrasp.reachability.sdf import ReachabilitySDF

        pi = math.pi
        g = GridSpec((0.2, -0.6, 0.3, -pi, -pi, -pi), (1.2, 0.6, 1.3, pi, pi, pi), (0.1, 0.1, 0.1, pi / 2, pi / 4, pi / 4))
        P = g.poses().reshape(*g.shape, 6)
        R = rpy_to_matrix(P[..., 3:])
        mask = (R[..., 0, 0] > 0.5) & (P[..., 0] < 0.75)
        _SDF_CACHE["sdf"] = ReachabilitySDF.from_mask(mask, g)
    return _SDF_CACHE["sdf"]


OBJECT_POSITION = (0.7, 0.0, 0.8)


def make_scene(position=OBJECT_POSITION, obstacles=(), sdf="half", size=(0.06, 0.06, 0.12)):
    from reachgrasp.scene import Scene

    T = np.eye(4)
    T[:3, 3] = position
    s = half_facing_sdf() if sdf == "half" else sdf
    return Scene(FakeRobot(), FakeBoxObject(size), T, list(obstacles), s, hand=FakeGripper(), world_factory=FakeWorld)


def pinch_pose(w_object=0.03, side=-1.0):
    """T_object_palm of a pinch: palm on the object's ``side`` of x (-1 = facing the robot), fingers straddling
    the object along y, pads at the object's centre line."""
    T = np.eye(4)
    if side > 0:
        T[:3, :3] = np.diag([-1.0, -1.0, 1.0])
    T[:3, 3] = [side * 0.135, 0.0, 0.0]
    return T
