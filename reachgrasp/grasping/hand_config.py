"""The ``[hand]`` section of ``robot.toml`` and the converted virtual-contacts file, parsed and validated.

Pure data (no URDF, no Pinocchio): :class:`HandConfig` (DOF couplings, GraspIt eigengrasps, approach frame, friction)
with its :class:`DofSpec` entries, and :class:`HandContact` (one GraspIt virtual contact) read by
:func:`load_hand_contacts`. GraspIt-space data is kept as in GraspIt; :class:`reachgrasp.grasping.hand.Hand` maps it
to URDF units. Lengths in metres, angles in radians, frames as in :mod:`reachgrasp.grasping.hand`.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from reachgrasp.errors import ReachgraspError

if TYPE_CHECKING:  # pragma: no cover
    from reachgrasp.kinematics.robot import RobotConfig

__all__ = ["HandConfig", "DofSpec", "HandContact", "HandConfigError", "load_hand_contacts"]

F64 = NDArray[np.float64]


class HandConfigError(ReachgraspError):
    """The ``[hand]`` section or the contacts file is malformed. The message names file, field and reason."""

    def __init__(self, path: Path | str, field_name: str, reason: str) -> None:
        self.path = str(path)
        super().__init__(f"hand.{field_name}", reason, f"{path}: field 'hand.{field_name}': {reason}")



@dataclass(frozen=True)
class DofSpec:
    """One hand DOF: a driving URDF joint plus coupled joints (``joint = ratio * dof``).

    ``graspit_scale``/``graspit_offset`` map GraspIt's DOF value d: ``dof = graspit_scale * d + graspit_offset``.
    ``close_velocity`` is GraspIt's defaultVelocity (autograsp moves ``0.01 * close_velocity * graspit_scale``
    per step; 0 = does not move). ``limits`` overrides the URDF limits of the driving joint if given.
    """

    name: str
    drive: str
    coupled: dict[str, float]
    graspit_scale: float = 1.0
    graspit_offset: float = 0.0
    close_velocity: float = 1.0
    breakaway: bool = False
    self_locking: bool = False
    """The drive cannot be back-driven (a worm gear): a load on the finger cannot open it, only the drive moves it."""
    limits: tuple[float, float] | None = None
    effort: float | None = None
    """Force (N, prismatic) or torque (N m, revolute) limit of the driving joint; None: the URDF's ``effort``."""
    # URDF joint values congruent with GraspIt's own kinematics at GraspIt DOF d: joint = ratio * d + offset.
    # Used by the converter and tests to relate GraspIt link frames to URDF link frames.
    graspit_joint_map: dict[str, tuple[float, float]] = field(default_factory=dict)

    @property
    def joints(self) -> dict[str, float]:
        return {self.drive: 1.0, **self.coupled}


@dataclass(frozen=True)
class HandConfig:
    """Parsed ``[hand]`` section. GraspIt-space eigengrasp data is kept as in GraspIt (converted by :class:`Hand`)."""

    path: Path
    name: str
    links: tuple[str, ...]
    dofs: tuple[DofSpec, ...]
    eigengrasps_graspit: F64  # (n_eigen, n_dof), GraspIt DOF space, not normalised
    eg_origin_graspit: F64  # (n_dof,)
    amplitude_range_graspit: tuple[float, float]
    approach_point: F64  # m, palm frame
    approach_direction: F64  # unit, palm frame
    mu: float
    contacts_file: Path
    radius: float

    @classmethod
    def from_robot_config(cls, cfg: "RobotConfig") -> "HandConfig":
        path = cfg.path
        h = cfg.raw.get("hand")
        if not isinstance(h, dict):
            raise HandConfigError(path, "<section>", "robot.toml has no [hand] table")

        def req(key: str) -> Any:
            if key not in h:
                raise HandConfigError(path, key, "required field is missing")
            return h[key]

        links = req("links")
        if not isinstance(links, list) or not links or not all(isinstance(s, str) for s in links):
            raise HandConfigError(path, "links", "expected a non-empty list of URDF link names")
        dofs_raw = req("dofs")
        if not isinstance(dofs_raw, list) or not dofs_raw:
            raise HandConfigError(path, "dofs", "expected an array of tables [[hand.dofs]]")
        dofs = []
        for i, d in enumerate(dofs_raw):
            try:
                lim = d.get("limits")
                dofs.append(
                    DofSpec(
                        name=str(d["name"]),
                        drive=str(d["drive"]),
                        coupled={str(k): float(v) for k, v in d.get("coupled", {}).items()},
                        graspit_scale=float(d.get("graspit_scale", 1.0)),
                        graspit_offset=float(d.get("graspit_offset", 0.0)),
                        close_velocity=float(d.get("close_velocity", 1.0)),
                        breakaway=bool(d.get("breakaway", False)),
                        self_locking=bool(d.get("self_locking", False)),
                        limits=(float(lim[0]), float(lim[1])) if lim is not None else None,
                        effort=float(d["effort"]) if "effort" in d else None,
                        graspit_joint_map={str(k): (float(v[0]), float(v[1]))
                                           for k, v in d.get("graspit_joint_map", {}).items()},
                    )
                )
            except (KeyError, TypeError, ValueError, IndexError) as e:
                raise HandConfigError(path, f"dofs[{i}]", f"bad DOF entry ({e!r})") from None
            eff = dofs[-1].effort
            if eff is not None and not (math.isfinite(eff) and eff > 0):
                raise HandConfigError(path, f"dofs[{i}].effort", f"must be a positive number (N or N m), got {eff}")
            if dofs[-1].graspit_scale == 0:
                raise HandConfigError(path, f"dofs[{i}].graspit_scale", "must be non-zero")
        n = len(dofs)
        E = np.asarray(req("eigengrasps"), dtype=np.float64)
        if E.ndim != 2 or E.shape[1] != n or not np.all(np.isfinite(E)) or np.any(np.linalg.norm(E, axis=1) == 0):
            raise HandConfigError(path, "eigengrasps", f"expected non-zero rows of {n} numbers (GraspIt DOF space)")
        origin = np.asarray(req("eg_origin"), dtype=np.float64)
        if origin.shape != (n,) or not np.all(np.isfinite(origin)):
            raise HandConfigError(path, "eg_origin", f"expected {n} numbers (GraspIt DOF space)")
        amp = h.get("amplitude_range", [-4.0, 4.0])
        if len(amp) != 2 or not amp[0] < amp[1]:
            raise HandConfigError(path, "amplitude_range", "expected [min, max] with min < max")
        ap = np.asarray(req("approach_point"), dtype=np.float64)
        ad = np.asarray(req("approach_direction"), dtype=np.float64)
        if ap.shape != (3,) or ad.shape != (3,) or not np.linalg.norm(ad) > 0:
            raise HandConfigError(path, "approach_direction", "expected 3-vectors, direction non-zero")
        mu = float(h.get("mu", 0.5))
        contacts = cfg.root / str(req("contacts"))
        if not contacts.is_file():
            raise HandConfigError(path, "contacts", f"file not found: {contacts}")
        return cls(
            path=path, name=str(h.get("name", cfg.name)), links=tuple(links), dofs=tuple(dofs),
            eigengrasps_graspit=E, eg_origin_graspit=origin, amplitude_range_graspit=(float(amp[0]), float(amp[1])),
            approach_point=ap, approach_direction=ad / np.linalg.norm(ad), mu=mu, contacts_file=contacts,
            radius=float(h.get("radius", 0.1)),
        )


@dataclass(frozen=True)
class HandContact:
    """A GraspIt virtual contact on a URDF link: position (m) and outward unit normal in the link frame."""

    link: str
    position: F64
    normal: F64
    mu: float
    edges: F64  # (E, 6) GraspIt friction edges (e0, e1, 0, 0, 0, e5)


def load_hand_contacts(path: Path) -> tuple[list[HandContact], dict[str, Any]]:
    """Read a converted ``hand_contacts.toml``; returns the contacts and the file's metadata table."""
    raw = tomllib.loads(Path(path).read_text())
    out = []
    for i, c in enumerate(raw.get("contact", [])):
        p = np.asarray(c["position"], dtype=np.float64)
        n = np.asarray(c["normal"], dtype=np.float64)
        e = np.asarray(c["edges"], dtype=np.float64).reshape(-1, 6)
        if p.shape != (3,) or n.shape != (3,) or abs(np.linalg.norm(n) - 1) > 1e-6:
            raise HandConfigError(path, f"contact[{i}]", "position/normal must be 3-vectors, normal of unit length")
        out.append(HandContact(link=str(c["link"]), position=p, normal=n, mu=float(c["mu"]), edges=e))
    if not out:
        raise HandConfigError(path, "contact", "no contacts in file")
    return out, {k: v for k, v in raw.items() if k != "contact"}


def config_without_contacts(cfg: "RobotConfig") -> HandConfig:
    """HandConfig for the converter, before the contacts file exists."""
    raw = dict(cfg.raw)
    h = dict(raw.get("hand", {}))
    h["contacts"] = str(cfg.path.name)  # any existing file: ignored
    raw["hand"] = h
    from reachgrasp.kinematics.robot import RobotConfig

    c2 = RobotConfig.from_dict(raw, cfg.path)
    hc = HandConfig.from_robot_config(c2)
    return HandConfig(**{**hc.__dict__, "contacts_file": cfg.root / str(cfg.raw.get("hand", {}).get("contacts", ""))})

