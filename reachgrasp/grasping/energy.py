"""Grasp energies (GraspIt! conventions, spec §3, §7.4): contact, potential quality, SA-C&P and SA-Ours.

Frames and units: virtual contacts come from the hand in its palm frame (metres) and are moved into the *object
frame* with ``T_object_palm``; inside the energies lengths are **millimetres**. Quality tangents use the object
frame's y axis (GraspIt's world = object frame), so energies do not change when the object is moved, except
through the reachability term. The reachability value ``R`` is the SDF at the grasp's end-effector pose
``T_base_ee = T_base_object . T_object_palm . inv(T_ee_palm)`` (positive = reachable).

* contact energy ``E_c = mean_k [ d_k + 50 (1 - n_k . p_hat_k) ]`` with ``p_k`` = closest object point - contact
  (guard: at ``|p| = 0`` the direction is minus the object's surface normal);
* potential energy ``E_p = -eps`` with force closure (3-D force-space L1 epsilon of the sf-scaled friction cones,
  >= 3 close contacts), ``+1`` without;
* SA-C&P (GraspIt's GUIDED_POTENTIAL_QUALITY_ENERGY): ``E_p`` if ``E_p <= 0`` else ``E_c``;
* SA-Ours (REACHABLE_FIRST_HYBRID_GRASP_ENERGY): ``R > 0`` and force closure -> ``E_p - a1 R``; ``R > 0`` without
  -> ``E_c - a2 R``; ``R <= 0`` -> ``E_c - a3 R`` (``E_p`` not computed). Defaults a1 = 0.1, a2 = a3 = 10.

Everything here is a pure function of (state or pose + dofs, scene, hand, sdf). :class:`SearchEvaluator` is the
same computation for one state at a time with preallocated buffers and numba kernels, used by the annealer.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numba as nb
import numpy as np
from numpy.typing import ArrayLike, NDArray

from reachgrasp.reachability._sdf_kernels import sdf_value_at_transform as _sdf_value
from reachgrasp.grasping.hand import hand_contacts_kernel
from reachgrasp.grasping.objects import closest_points_kernel
from reachgrasp.grasping.quality import ForceEdges, force_edges, potential_epsilon_kernel
from reachgrasp.grasping.search_space import SearchSpace, amplitudes_to_dofs_into, state_to_pose_into

__all__ = [
    "EnergyKind",
    "GraspEnergy",
    "SA_OURS",
    "SA_CP",
    "EnergyTerms",
    "contact_energy",
    "contact_geometry",
    "potential_energy",
    "guided_potential_energy",
    "reachable_energy",
    "ee_poses",
    "SDFTable",
    "grasp_energy_terms",
    "state_energy",
    "SearchEvaluator",
    "ALIGN_WEIGHT",
]

EnergyKind = Literal["contact", "potential", "sa-cp", "sa-ours"]
_KIND_CODE = {"contact": 0, "potential": 1, "sa-cp": 2, "sa-ours": 3}
ALIGN_WEIGHT = 50.0
"""Weight of the alignment term of the contact energy (GraspIt: 50)."""


@dataclass(frozen=True)
class GraspEnergy:
    """Which energy to minimise, with the SA-Ours quadrant weights (spec §7.4; the paper's -0.1, -10, -10)."""

    kind: EnergyKind = "sa-ours"
    alpha1: float = 0.1
    """Reachable, force closure: ``E_p - alpha1 R``."""
    alpha2: float = 10.0
    """Reachable, no force closure: ``E_c - alpha2 R``."""
    alpha3: float = 10.0
    """Unreachable: ``E_c - alpha3 R``."""

    def __post_init__(self) -> None:
        if self.kind not in _KIND_CODE:
            raise ValueError(f"unknown energy {self.kind!r}; choose one of {sorted(_KIND_CODE)}")
        for a in ("alpha1", "alpha2", "alpha3"):
            v = getattr(self, a)
            if not math.isfinite(v):
                raise ValueError(f"{a} must be finite, got {v}")

    @property
    def code(self) -> int:
        return _KIND_CODE[self.kind]

    @property
    def needs_sdf(self) -> bool:
        return self.kind == "sa-ours"

    @classmethod
    def for_planner(cls, planner: str, **alphas: float) -> "GraspEnergy":
        """``"sa-ours"`` or ``"sa-cp"`` (also ``"contact"``, ``"potential"``)."""
        return cls(kind=planner, **alphas)  # type: ignore[arg-type]

    def combine(self, E_c: ArrayLike, E_p: ArrayLike, R: ArrayLike | None) -> NDArray[np.float64]:
        """Energy from its terms (vectorised)."""
        E_c = np.asarray(E_c, dtype=np.float64)
        E_p = np.asarray(E_p, dtype=np.float64)
        if self.kind == "contact":
            return E_c.copy()
        if self.kind == "potential":
            return E_p.copy()
        if self.kind == "sa-cp":
            return guided_potential_energy(E_c, E_p)
        if R is None:
            raise ValueError("SA-Ours needs the reachability value R (scene has no SDF)")
        return reachable_energy(E_c, E_p, R, self.alpha1, self.alpha2, self.alpha3)


SA_OURS = GraspEnergy("sa-ours")
SA_CP = GraspEnergy("sa-cp")


# -- pure term functions ------------------------------------------------------------------------------------------
def contact_geometry(
    positions_mm: ArrayLike, normals: ArrayLike, closest_mm: ArrayLike, surface_normals: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(..., K, 3) contacts, their unit normals (out of the hand), the closest object points (mm) and optionally the
    object's outward surface normals there -> (distance_mm (..., K), cos_theta (..., K)) with
    ``cos_theta = n . p_hat``. Where ``|p| = 0``: ``p_hat = -surface_normal`` if given, else cos = 1."""
    pos = np.asarray(positions_mm, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    p = np.asarray(closest_mm, dtype=np.float64) - pos
    d = np.linalg.norm(p, axis=-1)
    ok = d > 1e-9
    cos = np.einsum("...i,...i->...", n, p) / np.where(ok, d, 1.0)
    if not np.all(ok):
        if surface_normals is not None:
            sn = np.asarray(surface_normals, dtype=np.float64)
            snn = np.linalg.norm(sn, axis=-1)
            alt = np.where(snn > 1e-12, -np.einsum("...i,...i->...", n, sn) / np.where(snn > 1e-12, snn, 1.0), 1.0)
        else:
            alt = np.ones_like(d)
        cos = np.where(ok, cos, alt)
    return d, cos


def contact_energy(distance_mm: ArrayLike, cos_theta: ArrayLike) -> NDArray[np.float64]:
    """(..., K) distances (mm) and alignments -> (...) ``mean_k [d + 50 (1 - cos)]``."""
    d = np.asarray(distance_mm, dtype=np.float64)
    c = np.asarray(cos_theta, dtype=np.float64)
    return np.mean(d + ALIGN_WEIGHT * (1.0 - c), axis=-1)


def potential_energy(epsilon: ArrayLike) -> NDArray[np.float64]:
    """``-eps`` where eps > 0 (force closure), else +1."""
    e = np.asarray(epsilon, dtype=np.float64)
    return np.where(e > 0.0, -e, 1.0)


def guided_potential_energy(E_c: ArrayLike, E_p: ArrayLike) -> NDArray[np.float64]:
    """SA-C&P: ``E_p`` if ``E_p <= 0`` (force closure) else ``E_c``."""
    E_c = np.asarray(E_c, dtype=np.float64)
    E_p = np.asarray(E_p, dtype=np.float64)
    return np.where(E_p > 0.0, E_c, E_p)


def reachable_energy(
    E_c: ArrayLike, E_p: ArrayLike, R: ArrayLike, alpha1: float = 0.1, alpha2: float = 10.0, alpha3: float = 10.0
) -> NDArray[np.float64]:
    """SA-Ours (spec §7.4): ``R > 0 & E_p < 0 -> E_p - a1 R``; ``R > 0 -> E_c - a2 R``; else ``E_c - a3 R``."""
    E_c = np.asarray(E_c, dtype=np.float64)
    E_p = np.asarray(E_p, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    return np.where(R > 0.0, np.where(E_p < 0.0, E_p - alpha1 * R, E_c - alpha2 * R), E_c - alpha3 * R)


def ee_poses(T_base_object: ArrayLike, T_object_palm: ArrayLike, T_ee_palm: ArrayLike) -> NDArray[np.float64]:
    """``T_base_ee = T_base_object . T_object_palm . inv(T_ee_palm)`` for (N, 4, 4) palm poses (metres)."""
    from reachgrasp.rotations import invert_transform

    return np.asarray(T_base_object) @ np.asarray(T_object_palm) @ invert_transform(T_ee_palm)


# -- serial SDF lookup (one pose per call, no thread pool) ---------------------------------------------------------
@dataclass(frozen=True)
class SDFTable:
    """The arrays of a :class:`reachgrasp.reachability.sdf.ReachabilitySDF` in the form the numba kernels take.

    Same semantics as ``ReachabilitySDF.query`` (multilinear, periodic angles wrap, outside-grid decay), but serial:
    the library kernel is parallel, and its thread hand-off costs more than the lookup for a single pose.
    """

    vals: NDArray[np.floating]
    shape: NDArray[np.int64]
    mins: NDArray[np.float64]
    steps: NDArray[np.float64]
    a: NDArray[np.float64]
    periodic: NDArray[np.bool_]

    @classmethod
    def from_sdf(cls, sdf: Any) -> "SDFTable":
        g = sdf.grid
        return cls(
            vals=np.ascontiguousarray(sdf.values).reshape(-1),
            shape=np.asarray(g.shape, dtype=np.int64),
            mins=np.asarray(g.mins, dtype=np.float64),
            steps=np.asarray(g.steps, dtype=np.float64),
            a=np.asarray(sdf.metric_steps, dtype=np.float64),
            periodic=np.asarray(g.periodic, dtype=np.bool_),
        )

    @classmethod
    def empty(cls) -> "SDFTable":
        one = np.ones(6, dtype=np.int64)
        return cls(np.zeros(1, dtype=np.float32), one, np.zeros(6), np.ones(6), np.ones(6), np.zeros(6, dtype=np.bool_))

    def query(self, T_base_ee: ArrayLike) -> NDArray[np.float64]:
        """(N, 4, 4) -> (N,) SDF values."""
        T = np.ascontiguousarray(np.asarray(T_base_ee, dtype=np.float64).reshape(-1, 4, 4))
        out = np.empty(len(T))
        _sdf_batch(self.vals, self.shape, self.mins, self.steps, self.a, self.periodic, T, out)
        return out


@nb.njit(cache=True)
def _sdf_batch(vals, shape, mins, steps, a, periodic, T, out):
    for i in range(T.shape[0]):
        out[i] = _sdf_value(vals, shape, mins, steps, a, periodic, T[i])


# -- numba energy kernel -------------------------------------------------------------------------------------------
@nb.njit(cache=True)
def _contact_terms(pos_mm, nrm, closest_mm, surf_n, dist, cos_t) -> float:
    """Fill distance (mm) and cos per contact; return the contact energy.

    A contact without a finite distance (NaN contact or closest point) gets d = +inf, cos = -1, so E_c = +inf.
    """
    K = pos_mm.shape[0]
    acc = 0.0
    for k in range(K):
        px = closest_mm[k, 0] - pos_mm[k, 0]
        py = closest_mm[k, 1] - pos_mm[k, 1]
        pz = closest_mm[k, 2] - pos_mm[k, 2]
        d = math.sqrt(px * px + py * py + pz * pz)
        if not math.isfinite(d):
            c = -1.0
            d = math.inf
        elif d > 1e-9:
            c = (nrm[k, 0] * px + nrm[k, 1] * py + nrm[k, 2] * pz) / d
        else:
            sx = surf_n[k, 0]
            sy = surf_n[k, 1]
            sz = surf_n[k, 2]
            L = math.sqrt(sx * sx + sy * sy + sz * sz)
            c = -(nrm[k, 0] * sx + nrm[k, 1] * sy + nrm[k, 2] * sz) / L if L > 1e-12 else 1.0
        dist[k] = d
        cos_t[k] = c
        acc += d + ALIGN_WEIGHT * (1.0 - c)
    return acc / K


@nb.njit(cache=True)
def _energy_kernel(kind, a1, a2, a3, R, pos_mm, nrm, closest_mm, surf_n, coef, count, dist, cos_t, tx, ty, buf, terms):
    """Energy of one posture; ``terms`` receives (E_c, E_p, eps). ``R`` is ignored unless kind == 3 (SA-Ours).

    Non-finite inputs (E_c not finite, or a NaN ``R`` for SA-Ours) give +inf: the worst energy, never accepted.
    """
    E_c = _contact_terms(pos_mm, nrm, closest_mm, surf_n, dist, cos_t)
    terms[0] = E_c
    terms[1] = np.nan
    terms[2] = np.nan
    if not math.isfinite(E_c) or (kind == 3 and math.isnan(R)):
        terms[0] = math.inf
        return math.inf
    if kind == 0:
        return E_c
    if kind == 3 and R <= 0.0:
        return E_c - a3 * R  # E_p is not computed for unreachable grasps (as upstream)
    eps = potential_epsilon_kernel(nrm, dist, cos_t, coef, count, tx, ty, buf)
    E_p = -eps if eps > 0.0 else 1.0
    terms[1] = E_p
    terms[2] = eps
    if kind == 1:
        return E_p
    if kind == 2:
        return E_c if E_p > 0.0 else E_p
    if E_p < 0.0:
        return E_p - a1 * R
    return E_c - a2 * R


@nb.njit(cache=True)
def _energy_batch(kind, a1, a2, a3, R, pos_mm, nrm, closest_mm, surf_n, coef, count, out, terms):
    N, K = pos_mm.shape[0], pos_mm.shape[1]
    dist = np.empty(K)
    cos_t = np.empty(K)
    tx = np.empty((K, 3))
    ty = np.empty((K, 3))
    buf = np.empty((K * coef.shape[1] + 1, 3))
    for i in range(N):
        out[i] = _energy_kernel(
            kind, a1, a2, a3, R[i], pos_mm[i], nrm[i], closest_mm[i], surf_n[i], coef, count, dist, cos_t, tx, ty, buf, terms[i]
        )


@nb.njit(cache=True)
def _to_object_frame(T_op, pos_palm, nrm_palm, pos_obj_m, pos_mm, nrm_obj):
    """Contacts (K, 3) palm frame (m) -> object frame: positions in m and mm, rotated normals."""
    K = pos_palm.shape[0]
    for k in range(K):
        for i in range(3):
            p = T_op[i, 3]
            n = 0.0
            for j in range(3):
                p += T_op[i, j] * pos_palm[k, j]
                n += T_op[i, j] * nrm_palm[k, j]
            pos_obj_m[k, i] = p
            pos_mm[k, i] = p * 1e3
            nrm_obj[k, i] = n


@nb.njit(cache=True)
def _prepare(x, n_pos, A_inv, E, origin, lo, hi, T_bo, T_pe, T_op, T_bp, T_be, dofs):
    """State -> T_object_palm, T_base_palm, T_base_ee (metres) and clamped dofs."""
    state_to_pose_into(x, A_inv, T_op)
    amplitudes_to_dofs_into(x[n_pos:], E, origin, lo, hi, dofs)
    for i in range(4):
        for j in range(4):
            s = 0.0
            for k in range(4):
                s += T_bo[i, k] * T_op[k, j]
            T_bp[i, j] = s
    for i in range(4):
        for j in range(4):
            s = 0.0
            for k in range(4):
                s += T_bp[i, k] * T_pe[k, j]
            T_be[i, j] = s


@nb.njit(cache=True)
def _posture_energy(dofs2, coupling, parent, T_pj, axis, prismatic, contact_joint, p_joint, n_joint, T_op, pos_obj,
                    pos_mm, nrm_obj, f_vals, f_normals, f_offsets, f_origin, f_h, cl, cd, cn, cok, closest_mm, code,
                    vals, shape, mins, steps, a, periodic, T_be, a1, a2, a3, coef, count, dist, cos_t, tx, ty, buf,
                    terms):  # fmt: skip
    """The annealer's energy of one collision-free posture in one pass: the hand's virtual contacts, their object
    frame coordinates, the object's closest points, the SDF value (SA-Ours) and the energy; the same kernels, in
    the same order, as :class:`SearchEvaluator` calls them one by one. Returns (energy, R)."""
    pos, nrm = hand_contacts_kernel(dofs2, coupling, parent, T_pj, axis, prismatic, contact_joint, p_joint, n_joint)
    _to_object_frame(T_op, pos[0], nrm[0], pos_obj, pos_mm, nrm_obj)
    closest_points_kernel(f_vals, f_normals, f_offsets, f_origin, f_h, pos_obj, cl, cd, cn, cok)
    for k in range(cl.shape[0]):
        for i in range(3):
            closest_mm[k, i] = cl[k, i] * 1e3
    R = _sdf_value(vals, shape, mins, steps, a, periodic, T_be) if code == 3 else 0.0
    e = _energy_kernel(code, a1, a2, a3, R, pos_mm, nrm_obj, closest_mm, cn, coef, count, dist, cos_t, tx, ty, buf, terms)
    return e, R


# -- batched evaluation ----------------------------------------------------------------------------------------------
@dataclass
class EnergyTerms:
    """Energy and its terms for N grasps. NaN where a term was not computed (E_p of unreachable SA-Ours grasps)."""

    energy: NDArray[np.float64]
    contact: NDArray[np.float64]
    potential: NDArray[np.float64]
    epsilon: NDArray[np.float64]
    R: NDArray[np.float64]
    """SDF value at T_base_ee (NaN without an SDF)."""
    T_base_ee: NDArray[np.float64] = field(repr=False)

    @property
    def force_closure(self) -> NDArray[np.bool_]:
        return np.nan_to_num(self.epsilon, nan=-1.0) > 0.0

    @property
    def reachable(self) -> NDArray[np.bool_]:
        return np.nan_to_num(self.R, nan=-np.inf) > 0.0


class _Closest:
    """Closest object points for the energies: the object's numba distance-grid kernel when it has one
    (``kernel_args``; far points are clamped to the grid plus the distance to it, so no slow exact fallback in
    the inner loop), else ``obj.closest_points``. Both the annealer and :func:`grasp_energy_terms` use this, so
    planning and ranking score a grasp identically."""

    def __init__(self, obj: Any) -> None:
        self.obj = obj
        args = getattr(obj, "kernel_args", None)
        self.args = args
        if args is not None:
            self.kernel = closest_points_kernel
        self._buf: dict[int, tuple] = {}

    def __call__(self, P: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(N, 3) object-frame points -> (closest (N, 3), outward surface normal (N, 3)); outputs may be reused."""
        if self.args is None:
            c, _, n = self.obj.closest_points(P)
            return np.asarray(c, dtype=np.float64), np.asarray(n, dtype=np.float64)
        N = len(P)
        b = self._buf.get(N)
        if b is None:
            b = self._buf[N] = (np.empty((N, 3)), np.empty(N), np.empty((N, 3)), np.empty(N, dtype=np.bool_))
        self.kernel(*self.args, P, b[0], b[1], b[2], b[3])  # kernel_args = grid arrays, then points and outputs
        return b[0], b[2]


def _hand_edges(hand: Any) -> ForceEdges:
    cached = getattr(hand, "_reachgrasp_force_edges", None)
    if cached is None:
        cached = force_edges(hand.contact_mu, hand.contact_edges)
        try:
            setattr(hand, "_reachgrasp_force_edges", cached)
        except AttributeError:  # frozen / slotted hand: recompute each time
            pass
    return cached


def grasp_energy_terms(
    T_object_palm: ArrayLike,
    dofs: ArrayLike,
    scene: Any,
    hand: Any | None = None,
    sdf: Any | None = "scene",
    energy: GraspEnergy = SA_OURS,
) -> EnergyTerms:
    """Energy of N grasps given as palm poses in the object frame (N, 4, 4, metres) and hand dofs (N, n_dof).

    ``scene`` supplies ``object`` (closest points, in its own frame), ``T_base_object`` and ``robot.T_ee_palm``;
    ``hand`` defaults to ``scene.hand``, ``sdf`` to ``scene.sdf`` (pass None for no reachability term).
    Batched: one call for the contacts, one for the closest points, one numba pass for the energies.
    """
    hand = scene.hand if hand is None else hand
    sdf = scene.sdf if isinstance(sdf, str) else sdf
    T_op = np.asarray(T_object_palm, dtype=np.float64).reshape(-1, 4, 4)
    q = np.asarray(dofs, dtype=np.float64).reshape(len(T_op), -1)
    N = len(T_op)
    pos_p, nrm_p = hand.contacts(q)
    pos_p = np.asarray(pos_p, dtype=np.float64).reshape(N, -1, 3)
    nrm_p = np.asarray(nrm_p, dtype=np.float64).reshape(N, -1, 3)
    K = pos_p.shape[1]
    R_ = T_op[:, :3, :3]
    pos_o = np.einsum("nij,nkj->nki", R_, pos_p) + T_op[:, None, :3, 3]
    nrm_o = np.ascontiguousarray(np.einsum("nij,nkj->nki", R_, nrm_p))
    closest, surf_n = _Closest(scene.object)(np.ascontiguousarray(pos_o.reshape(-1, 3)))
    closest_mm = np.ascontiguousarray(closest.reshape(N, K, 3) * 1e3)
    surf_n = np.ascontiguousarray(surf_n.reshape(N, K, 3))
    T_be = ee_poses(scene.T_base_object, T_op, scene.robot.T_ee_palm)
    if sdf is not None:
        R = SDFTable.from_sdf(sdf).query(T_be)
    else:
        if energy.needs_sdf:
            raise ValueError("SA-Ours needs a reachability SDF (scene.sdf is None)")
        R = np.full(N, np.nan)
    edges = _hand_edges(hand)
    out = np.empty(N)
    terms = np.empty((N, 3))
    _energy_batch(
        energy.code, energy.alpha1, energy.alpha2, energy.alpha3, np.nan_to_num(R, nan=0.0),
        np.ascontiguousarray(pos_o * 1e3), nrm_o, closest_mm, surf_n, edges.coef, edges.count, out, terms,
    )
    return EnergyTerms(out, terms[:, 0], terms[:, 1], terms[:, 2], R, T_be)


def state_energy(
    state: ArrayLike, scene: Any, hand: Any | None = None, sdf: Any | None = "scene", energy: GraspEnergy = SA_OURS
) -> float:
    """Energy of one SA state ``(Tx, Ty, Tz, theta, phi, alpha, a...)`` (see :mod:`reachgrasp.grasping.search_space`).

    Collision is not checked here (the annealer rejects colliding states before asking for their energy).
    """
    from reachgrasp.grasping.search_space import state_to_pose

    hand = scene.hand if hand is None else hand
    x = np.asarray(state, dtype=np.float64)
    T_op = state_to_pose(x, hand.T_palm_approach)
    q = hand.dofs_from_amplitudes(x[None, 6:])
    return float(grasp_energy_terms(T_op[None], q, scene, hand, sdf, energy).energy[0])


# -- the annealer's evaluator ------------------------------------------------------------------------------------------
_TIMERS = ("prepare", "collision", "contacts", "closest", "sdf", "quality")


class SearchEvaluator:
    """``evaluate(x) -> energy | None`` for :func:`reachgrasp.grasping.annealing.anneal`: None if the hand collides.

    Per call: one numba pass state -> poses + dofs, the hand collision check, the hand's virtual contacts, the
    object's closest points and one numba pass for SDF lookup + energy. Buffers are reused; the value equals
    :func:`grasp_energy_terms` for the same state. With ``profile=True`` wall time is accumulated per stage in
    ``timers`` (seconds): prepare (state -> poses, dofs), collision, contacts (hand FK + frame change), closest
    (object distance queries), sdf (reachability lookup), quality (contact + potential energy maths).
    """

    def __init__(self, scene: Any, energy: GraspEnergy, hand: Any | None = None, sdf: Any | None = "scene", profile: bool = False):
        from reachgrasp.rotations import invert_transform

        self.scene = scene
        self.hand = hand = scene.hand if hand is None else hand
        sdf = scene.sdf if isinstance(sdf, str) else sdf
        if energy.needs_sdf and sdf is None:
            raise ValueError("SA-Ours needs a reachability SDF (scene.sdf is None)")
        self.energy = energy
        self.table = SDFTable.from_sdf(sdf) if (sdf is not None and energy.needs_sdf) else SDFTable.empty()
        self.space = SearchSpace.axis_angle(hand.amp_lower, hand.amp_upper)
        self.A_inv = np.ascontiguousarray(invert_transform(hand.T_palm_approach))
        self.E = np.ascontiguousarray(hand.eigengrasps, dtype=np.float64)
        self.origin = np.ascontiguousarray(hand.eg_origin, dtype=np.float64)
        self.lo = np.ascontiguousarray(hand.dof_lower, dtype=np.float64)
        self.hi = np.ascontiguousarray(hand.dof_upper, dtype=np.float64)
        self.T_bo = np.ascontiguousarray(scene.T_base_object, dtype=np.float64)
        self.T_pe = np.ascontiguousarray(invert_transform(scene.robot.T_ee_palm))
        self.world = scene.world
        self.collider = None
        if hasattr(hand, "geometries") and hasattr(hand, "geometry_transforms"):
            from reachgrasp.grasping.hand_collider import HandCollider

            self.collider = HandCollider.from_scene(scene)  # same test as hand.in_collision(world), less overhead
        self.obj = scene.object
        self.closest = _Closest(scene.object)
        edges = _hand_edges(hand)
        self.coef, self.count = edges.coef, edges.count
        K = int(hand.n_contacts)
        self.T_op = np.zeros((4, 4))
        self.T_bp = np.zeros((4, 4))
        self.T_be = np.zeros((4, 4))
        self.dofs = np.zeros(len(self.lo))
        self.dofs2 = self.dofs[None]
        self.pos_obj = np.zeros((K, 3))
        self.pos_mm = np.zeros((K, 3))
        self.nrm_obj = np.zeros((K, 3))
        self.dist = np.zeros(K)
        self.cos_t = np.zeros(K)
        self.tx = np.zeros((K, 3))
        self.ty = np.zeros((K, 3))
        self.buf = np.zeros((K * self.coef.shape[1] + 1, 3))
        self.terms = np.zeros(3)
        self.last_R = np.nan
        self.profile = profile
        self._fused = self._fused_args()
        self.timers = dict.fromkeys(_TIMERS, 0.0)
        self.calls = 0

    def __call__(self, x: NDArray[np.float64]) -> float | None:
        if self.profile:
            return self._profiled(x)
        _prepare(x, 6, self.A_inv, self.E, self.origin, self.lo, self.hi, self.T_bo, self.T_pe, self.T_op, self.T_bp, self.T_be, self.dofs)
        if self._collides():
            return None
        if self._fused is not None:
            e, self.last_R = _posture_energy(self.dofs2, *self._fused)
            return e
        pos, nrm = self.hand.contacts(self.dofs2)
        _to_object_frame(self.T_op, pos[0], nrm[0], self.pos_obj, self.pos_mm, self.nrm_obj)
        closest, surf_n = self.closest(self.pos_obj)
        return self._energy(closest, surf_n)

    def _fused_args(self) -> tuple | None:
        """The arguments of :func:`_posture_energy` after the dofs, or None when the hand or the object has no numba
        kernels (then the stages run one by one)."""
        hand_args = getattr(self.hand, "contacts_kernel_args", None)
        if hand_args is None or self.closest.args is None:
            return None
        K = int(self.hand.n_contacts)
        self._cl, self._cd, self._cn = np.empty((K, 3)), np.empty(K), np.empty((K, 3))
        self._cok, self._closest_mm = np.empty(K, dtype=np.bool_), np.empty((K, 3))
        t, e = self.table, self.energy
        return (*hand_args, self.T_op, self.pos_obj, self.pos_mm, self.nrm_obj, *self.closest.args, self._cl, self._cd,
                self._cn, self._cok, self._closest_mm, e.code, t.vals, t.shape, t.mins, t.steps, t.a, t.periodic,
                self.T_be, e.alpha1, e.alpha2, e.alpha3, self.coef, self.count, self.dist, self.cos_t, self.tx, self.ty,
                self.buf, self.terms)  # fmt: skip

    def _collides(self) -> bool:
        if self.collider is not None:
            return self.collider.collides(self.T_bp, self.dofs)
        return bool(self.hand.in_collision(self.T_bp, self.dofs, self.world))

    def _lookup(self) -> float:
        t = self.table
        return _sdf_value(t.vals, t.shape, t.mins, t.steps, t.a, t.periodic, self.T_be) if self.energy.code == 3 else 0.0

    def _energy(self, closest: NDArray[np.float64], surf_n: NDArray[np.float64], R: float | None = None) -> float:
        code = self.energy.code
        if R is None:
            R = self._lookup()
        self.last_R = R
        e = self.energy
        return _energy_kernel(
            code, e.alpha1, e.alpha2, e.alpha3, R, self.pos_mm, self.nrm_obj, closest * 1e3, surf_n,
            self.coef, self.count, self.dist, self.cos_t, self.tx, self.ty, self.buf, self.terms,
        )

    def _profiled(self, x: NDArray[np.float64]) -> float | None:
        pc = time.perf_counter
        tm = self.timers
        self.calls += 1
        t0 = pc()
        _prepare(x, 6, self.A_inv, self.E, self.origin, self.lo, self.hi, self.T_bo, self.T_pe, self.T_op, self.T_bp, self.T_be, self.dofs)
        t1 = pc()
        hit = self._collides()
        t2 = pc()
        tm["prepare"] += t1 - t0
        tm["collision"] += t2 - t1
        if hit:
            return None
        pos, nrm = self.hand.contacts(self.dofs2)
        _to_object_frame(self.T_op, pos[0], nrm[0], self.pos_obj, self.pos_mm, self.nrm_obj)
        t3 = pc()
        closest, surf_n = self.closest(self.pos_obj)
        t4 = pc()
        R = self._lookup()
        t5 = pc()
        e = self._energy(closest, surf_n, R)
        t6 = pc()
        tm["contacts"] += t3 - t2
        tm["closest"] += t4 - t3
        tm["sdf"] += t5 - t4
        tm["quality"] += t6 - t5
        return e
