"""Collision checks of the whole planning group against a scene: grasp verification, the evaluation ground truth and
motion planning.

One Pinocchio geometry model holds the robot's collision geometry, the static environment (``robot.environment``),
the scene's obstacles and the target object's convex pieces, all in the robot base frame. Pairs are split into
categories checked separately (one Pinocchio AABB-tree broadphase call per category, stop at the first hit):

* ``self``: the robot's SRDF-filtered self-collision pairs (``robot.collision_model``);
* ``env``: every moving robot geometry (arm and hand) against the environment and the obstacles;
* ``arm_object``: every moving *non-hand* robot geometry against the target object (never allowed);
* ``hand_object``: the hand links against the target object (the caller decides when it is allowed).

The hand links are those of ``[hand] links`` in ``robot.toml``. In the reduced planning model the finger joints are
fixed at ``fixed_joints`` (the open hand). With ``hand_dofs`` given, the hand links are re-posed from the
:class:`~reachgrasp.grasping.hand.Hand` model at those DOFs (e.g. a grasp's closed fingers), on the same parent joint as the
palm, so the checks see the hand as it actually is at the grasp. Hand-hand pairs and hand-wrist pairs are rigid in
the planning model and not checked (as in the planner's own hand collision test).

Not thread-safe (scratch data per checker).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["RobotWorld", "object_pieces", "hand_link_names", "as_geometry_list", "CATEGORIES"]

CATEGORIES = ("self", "env", "arm_object", "hand_object")


def hand_link_names(robot: Any) -> tuple[str, ...]:
    """Hand links of a robot (``[hand] links`` of its ``robot.toml``)."""
    links = robot.config.raw.get("hand", {}).get("links", [])
    return tuple(str(x) for x in links)


def _T_of_tf(tf: Any) -> NDArray[np.float64]:
    T = np.eye(4)
    T[:3, :3] = np.asarray(tf.getRotation())
    T[:3, 3] = np.asarray(tf.getTranslation())
    return T


def as_geometry_list(items: Sequence[Any] | None) -> list[tuple[Any, NDArray[np.float64]]]:
    """Obstacles (anything with ``to_coal()``) or ``(coal geometry, T_base_geom 4x4)`` pairs -> list of pairs."""
    out: list[tuple[Any, NDArray[np.float64]]] = []
    for it in items or ():
        if hasattr(it, "to_coal"):
            g, tf = it.to_coal()
            out.append((g, _T_of_tf(tf)))
        else:
            g, T = it
            T = _T_of_tf(T) if hasattr(T, "getRotation") else np.asarray(T, dtype=np.float64)
            if T.shape != (4, 4):
                raise ValueError(f"object geometry pose must be 4x4, got {T.shape}")
            out.append((g, T))
    return out


def object_pieces(scene: Any) -> list[tuple[Any, NDArray[np.float64]]]:
    """The scene's target object as ``(coal geometry, T_base_geom)`` pairs: its convex pieces (the scene's
    ``object_collision`` if set, else ``GraspObject.collision_geometries``), all at ``scene.T_base_object``."""
    geoms = scene.object_collision if scene.object_collision is not None else scene.object.collision_geometries
    T = np.asarray(scene.T_base_object, dtype=np.float64)
    return [(g, T) for g in geoms]


class RobotWorld:
    """Robot (planning group) + environment + obstacles + target object, with per-category collision checks.

    ``obstacles`` are added to ``robot.environment`` (set ``include_environment=False`` to leave it out);
    ``object_geometry`` is a list of ``(coal geometry, T_base_geom)`` pairs or obstacle objects.
    ``hand_dofs`` re-poses the hand links from ``hand`` (loaded from the robot if None) at those DOFs.
    """

    def __init__(
        self,
        robot: Any,
        obstacles: Sequence[Any] | None = None,
        object_geometry: Sequence[Any] | None = None,
        hand_dofs: ArrayLike | None = None,
        hand: Any | None = None,
        include_environment: bool = True,
    ) -> None:
        import pinocchio as pin

        self.robot = robot
        m = robot.model
        self.model = m
        self.data = m.createData()
        self.hand_links = set(hand_link_names(robot))
        palm = m.frames[robot.palm_frame_id]
        self.palm_joint = int(palm.parentJoint)
        joint_T_palm = np.asarray(palm.placement.homogeneous)

        gm = pin.GeometryModel()
        src = robot.collision_model
        robot_ids: dict[int, int] = {}  # source geometry index -> new index (non-hand or kept hand geoms)
        link_of: dict[int, str] = {}  # new index -> link name
        is_hand: dict[int, bool] = {}
        moving: list[int] = []
        repose = hand_dofs is not None
        for i, o in enumerate(src.geometryObjects):
            link = m.frames[o.parentFrame].name
            if repose and link in self.hand_links:
                continue
            k = gm.addGeometryObject(o)
            robot_ids[i] = k
            link_of[k] = link
            is_hand[k] = link in self.hand_links
            if o.parentJoint != 0:
                moving.append(k)
        hand_by_link: dict[str, list[int]] = {}
        self._hand: Any = None
        self._joint_T_palm = joint_T_palm
        self._hand_geoms: list[int] = []  # geometry index in gm of each hand geometry (re-posed hand only)
        if repose:
            if hand is None:
                from reachgrasp.grasping.hand import Hand

                hand = Hand.load(robot, with_contacts=False)
            self._hand = hand
            T_pg = self._hand_transforms(hand_dofs)
            for gi, g in enumerate(hand.geometries):
                link = hand.link_names[int(hand.geom_link[gi])]
                fid = m.getFrameId(link) if m.existFrame(link) else robot.palm_frame_id
                M = joint_T_palm @ T_pg[gi]
                go = pin.GeometryObject(f"hand_{link}_{gi}", self.palm_joint, int(fid), pin.SE3(M[:3, :3].copy(), M[:3, 3].copy()), g)
                k = gm.addGeometryObject(go)
                link_of[k] = link
                is_hand[k] = True
                moving.append(k)
                hand_by_link.setdefault(link, []).append(k)
                self._hand_geoms.append(k)

        def add_static(items: list[tuple[Any, NDArray[np.float64]]], prefix: str) -> list[int]:
            ids = []
            for j, (g, T_base) in enumerate(items):
                T_w = robot.T_world_base @ T_base
                go = pin.GeometryObject(f"{prefix}_{j}", 0, 0, pin.SE3(T_w[:3, :3].copy(), T_w[:3, 3].copy()), g)
                ids.append(gm.addGeometryObject(go))
            return ids

        env_items = (as_geometry_list(robot.environment) if include_environment else []) + as_geometry_list(obstacles)
        env_ids = add_static(env_items, "obstacle")
        obj_ids = add_static(as_geometry_list(object_geometry), "object")

        pairs: dict[str, list[tuple[int, int]]] = {c: [] for c in CATEGORIES}
        for cp in src.collisionPairs:
            a, b = int(cp.first), int(cp.second)
            la, lb = m.frames[src.geometryObjects[a].parentFrame].name, m.frames[src.geometryObjects[b].parentFrame].name
            A = [robot_ids[a]] if a in robot_ids else hand_by_link.get(la, [])
            B = [robot_ids[b]] if b in robot_ids else hand_by_link.get(lb, [])
            pairs["self"] += [(x, y) for x in A for y in B]
        pairs["env"] = [(i, j) for i in moving for j in env_ids]
        pairs["arm_object"] = [(i, j) for i in moving if not is_hand[i] for j in obj_ids]
        pairs["hand_object"] = [(i, j) for i in moving if is_hand[i] for j in obj_ids]
        self.pairs = pairs

        # One geometry model per category (they share the coal geometries), so each check is one C++ call; plus
        # "always" = self + env + arm_object in one model, the fast path of motion validity checks.
        self._models: dict[str, tuple[Any, Any, Any]] = {}
        self._local: dict[str, dict[int, int]] = {}  # category -> {gm index: index in the category's model}
        groups = dict(pairs)
        groups["always"] = pairs["self"] + pairs["env"] + pairs["arm_object"]
        for c, ps in groups.items():
            if not ps:
                continue
            used = sorted({i for p in ps for i in p})
            g = pin.GeometryModel()
            local = {}
            for i in used:  # only the geometries of this category: cheaper placement and broadphase updates
                local[i] = g.addGeometryObject(gm.geometryObjects[i])
            self._local[c] = local
            for a, b in ps:
                g.addCollisionPair(pin.CollisionPair(local[a], local[b]))
            gd = g.createData()
            # AABB-tree broadphase over the category's pairs (~4x faster than the plain pair loop on the Fetch,
            # whose base and torso are concave BVH meshes)
            bp = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(m, g, gd)
            self._models[c] = (g, gd, bp)
        # angles -> Pinocchio q without a Python loop per joint
        cont = robot.continuous
        self._lin_src = np.flatnonzero(~cont)
        self._lin_dst = robot.idx_q[~cont]
        self._cont_src = np.flatnonzero(cont)
        self._cont_dst = robot.idx_q[cont]
        self._q = np.zeros(m.nq)
        self.geometry_model = gm
        self.n_dof = robot.n_dof
        self.hits = {c: 0 for c in CATEGORIES}  # collisions found per category (diagnostics)

    def _hand_transforms(self, hand_dofs: ArrayLike) -> NDArray[np.float64]:
        hand = self._hand
        d = hand.clamp(np.asarray(hand_dofs, dtype=np.float64).reshape(-1))
        if d.shape != (hand.n_dof,):
            raise ValueError(f"hand_dofs must have {hand.n_dof} values, got {np.size(hand_dofs)}")
        return np.asarray(hand.geometry_transforms(d[None])[0])

    def set_hand_dofs(self, hand_dofs: ArrayLike) -> None:
        """Re-pose the hand links at other DOFs (a world built with ``hand_dofs``): the same checks as a new
        ``RobotWorld(..., hand_dofs=hand_dofs)``, without rebuilding the models and broadphase trees."""
        import pinocchio as pin

        if self._hand is None:
            raise ValueError("set_hand_dofs needs a world built with hand_dofs")
        T_pg = self._hand_transforms(hand_dofs)
        for gi, k in enumerate(self._hand_geoms):
            M = self._joint_T_palm @ T_pg[gi]
            se3 = pin.SE3(M[:3, :3].copy(), M[:3, 3].copy())
            self.geometry_model.geometryObjects[k].placement = se3
            for c, local in self._local.items():
                if k in local:
                    self._models[c][0].geometryObjects[local[k]].placement = se3

    # -- single configurations -------------------------------------------------------------------------------
    def _fk(self, theta: NDArray[np.float64]) -> None:
        import pinocchio as pin

        th = theta.reshape(-1)
        q = self._q
        q[self._lin_dst] = th[self._lin_src]
        a = th[self._cont_src]
        q[self._cont_dst] = np.cos(a)
        q[self._cont_dst + 1] = np.sin(a)
        pin.forwardKinematics(self.model, self.data, q)

    def _hit(self, category: str, count: bool = True) -> bool:
        import pinocchio as pin

        mg = self._models.get(category)
        if mg is None:
            return False
        g, gd, bp = mg
        pin.updateGeometryPlacements(self.model, self.data, g, gd)
        bp.update(False)
        hit = bool(pin.computeCollisions(bp, True))
        if hit and count:
            self.hits[category] += 1
        return hit

    def collides(self, theta: ArrayLike, hand_object: bool = True) -> bool:
        """Fast verdict for one configuration: self, env, arm-object and (if ``hand_object``) hand-object."""
        self._fk(np.asarray(theta, dtype=np.float64))
        return self._hit("always", count=False) or (hand_object and self._hit("hand_object"))

    def first_collision(self, theta: ArrayLike, categories: Sequence[str] = CATEGORIES) -> str | None:
        """The first colliding category of one configuration (n_dof,), in the order given; None if free."""
        self._fk(np.asarray(theta, dtype=np.float64).reshape(1, -1))
        for c in categories:
            if self._hit(c):
                return c
        return None

    def palm_position(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Palm origin (base frame, m) of one configuration."""
        return self.robot.fk(np.asarray(theta, dtype=np.float64).reshape(1, -1), self.robot.config.palm_frame)[0, :3, 3]

    def palm_position_after_fk(self) -> NDArray[np.float64]:
        """Palm origin (base frame) of the configuration of the last check (no extra FK)."""
        import pinocchio as pin

        M = pin.updateFramePlacement(self.model, self.data, self.robot.palm_frame_id)
        p = self.robot.T_base_world[:3, :3] @ np.asarray(M.translation) + self.robot.T_base_world[:3, 3]
        return p

    # -- the IKSolver checker interface (duck-typed CollisionChecker.classify) -------------------------------
    def classify(self, theta: ArrayLike, allow_hand_object: bool = True) -> NDArray[np.int8]:
        """(N, n_dof) -> FREE (0), SELF (1) or ENV (2; environment, obstacles or target object)."""
        from reachgrasp.kinematics.collision import ENV, FREE, SELF

        th = np.atleast_2d(np.asarray(theta, dtype=np.float64))
        cats = ("self", "env", "arm_object") + (() if allow_hand_object else ("hand_object",))
        out = np.full(len(th), FREE, dtype=np.int8)
        for n in range(len(th)):
            c = self.first_collision(th[n], cats)
            if c is not None:
                out[n] = SELF if c == "self" else ENV
        return out
