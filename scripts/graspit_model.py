"""GraspIt! hand-model reader for the offline converter (not used at run time).

Parses a GraspIt robot XML (chains of DH joints, mm and degrees), its virtual-contact XML and the
link geometry (.iv ascii Inventor, or the ``stl_mm`` conversions), and evaluates GraspIt's forward
kinematics. Conventions (graspit_spec.md, "Conventions"):

* lengths in mm, XML angles in degrees;
* ``<transform>`` children compose left to right: T = T_child1 @ T_child2 @ ...;
* DH link transform: Rz(theta) @ Tz(d) @ Tx(a) @ Rx(alpha);
* joint value expressions are affine in one DOF: ``d1*0.333333333+40`` -> ratio 1/3, offset 40.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = ["GraspitJoint", "GraspitChain", "GraspitHand", "VirtualContact", "load_graspit_hand", "read_iv_mesh"]


def rot(axis: str, deg: float) -> NDArray[np.float64]:
    """4x4 rotation by ``deg`` degrees about ``axis`` ('x', 'y' or 'z')."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    T = np.eye(4)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    T[i, i], T[i, j], T[j, i], T[j, j] = c, -s, s, c
    return T


def trans(x: float, y: float, z: float) -> NDArray[np.float64]:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def parse_transform(elem: ET.Element | None) -> NDArray[np.float64]:
    """A GraspIt ``<transform>``: children composed left to right (mm, degrees)."""
    T = np.eye(4)
    if elem is None:
        return T
    for ch in elem:
        v = ch.text.split()
        if ch.tag == "translation":
            T = T @ trans(*map(float, v))
        elif ch.tag == "rotation":
            T = T @ rot(v[1].lower(), float(v[0]))
        elif ch.tag == "rotationMatrix":
            R = np.eye(4)
            R[:3, :3] = np.array(list(map(float, v))).reshape(3, 3).T  # GraspIt stores it transposed (row vectors)
            T = T @ R
        else:
            raise ValueError(f"unsupported transform element <{ch.tag}>")
    return T


_AFFINE = re.compile(r"^(-?)d(\d+)(?:\*(-?[0-9.]+(?:[eE][-+]?\d+)?))?([-+][0-9.]+(?:[eE][-+]?\d+)?)?$")


def parse_affine(expr: str) -> tuple[int | None, float, float]:
    """'d1*0.333+40' -> (dof 1, ratio 0.333, offset 40); '0' -> (None, 0, 0)."""
    expr = expr.strip()
    try:
        return None, 0.0, float(expr)
    except ValueError:
        pass
    m = _AFFINE.match(expr.replace(" ", ""))
    if not m or m.group(2) is None:
        raise ValueError(f"unsupported joint expression {expr!r}")
    sign = -1.0 if m.group(1) else 1.0
    ratio = sign * (float(m.group(3)) if m.group(3) else 1.0)
    offset = float(m.group(4)) if m.group(4) else 0.0
    return int(m.group(2)), ratio, offset


@dataclass(frozen=True)
class GraspitJoint:
    """One DH joint. Revolute: theta = ratio*d[dof] + offset (deg); prismatic: d = ratio*d[dof] + offset (mm)."""

    kind: str  # "Revolute" | "Prismatic"
    dof: int
    ratio: float
    offset: float
    theta: float  # deg (fixed part when prismatic)
    d: float  # mm (fixed part when revolute)
    a: float
    alpha: float
    lo: float  # joint limits, deg or mm
    hi: float

    def transform(self, dofs: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.kind == "Revolute":  # the expression is in degrees, the DOF value in radians
            th, d = np.radians(self.ratio * np.degrees(dofs[self.dof]) + self.offset), self.d
        else:
            th, d = np.radians(self.theta), self.ratio * dofs[self.dof] + self.offset
        return rot("z", np.degrees(th)) @ trans(0, 0, d) @ trans(self.a, 0, 0) @ rot("x", self.alpha)


@dataclass
class GraspitChain:
    T_palm_base: NDArray[np.float64]
    joints: list[GraspitJoint]
    links: list[str]  # link geometry xml names, one per joint

    def link_transforms(self, dofs: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        """T_palm_link (mm) for every link of the chain at GraspIt DOF values ``dofs`` (rad or GraspIt units)."""
        T, out = self.T_palm_base.copy(), []
        for j in self.joints:
            T = T @ j.transform(dofs)
            out.append(T.copy())
        return out


@dataclass(frozen=True)
class VirtualContact:
    finger: int  # -1 = palm
    link: int
    location: NDArray[np.float64]  # mm, GraspIt link frame
    normal: NDArray[np.float64]  # unit, GraspIt link frame
    mu: float
    edges: NDArray[np.float64]  # (E, 6)


@dataclass
class GraspitHand:
    path: Path
    palm_file: str
    chains: list[GraspitChain]
    n_dof: int
    default_velocity: list[float]
    dof_type: list[str]
    approach_point: NDArray[np.float64]  # mm, palm frame
    approach_dir: NDArray[np.float64]
    eigen_file: str | None
    contacts_file: str | None
    contacts: list[VirtualContact] = field(default_factory=list)

    def link_transform(self, finger: int, link: int, dofs: NDArray[np.float64]) -> NDArray[np.float64]:
        """T_palm_link (mm) of GraspIt link (finger, link); finger -1 is the palm (identity)."""
        if finger < 0:
            return np.eye(4)
        return self.chains[finger].link_transforms(np.asarray(dofs, dtype=float))[link]

    def link_geometry_file(self, finger: int, link: int) -> str:
        return self.palm_file if finger < 0 else self.chains[finger].links[link]

    def dof_limits(self) -> NDArray[np.float64]:
        """(n_dof, 2) DOF ranges: the intersection of joint limit / ratio over the DOF's joints (GraspIt dof.cpp)."""
        lim = np.tile([-np.inf, np.inf], (self.n_dof, 1))
        for ch in self.chains:
            for j in ch.joints:
                lo, hi = sorted((j.lo / j.ratio, j.hi / j.ratio))  # limits bound ratio*d (offset excluded)
                if j.kind == "Revolute":
                    lo, hi = np.radians(lo), np.radians(hi)
                lim[j.dof, 0] = max(lim[j.dof, 0], lo)
                lim[j.dof, 1] = min(lim[j.dof, 1], hi)
        return lim


def _floats(text: str) -> NDArray[np.float64]:
    return np.array([float(x) for x in text.split()])


def load_contacts(path: Path) -> list[VirtualContact]:
    root = ET.parse(path).getroot()
    out = []
    for c in root.iter("virtual_contact"):
        edges = np.array([_floats(e.text) for e in c.iter("friction_edge")]).reshape(-1, 6)
        n = _floats(c.find("normal").text)
        out.append(
            VirtualContact(
                finger=int(c.find("finger_number").text),
                link=int(c.find("link_number").text),
                location=_floats(c.find("location").text),
                normal=n / np.linalg.norm(n),
                mu=float(c.find("sCof").text),
                edges=edges,
            )
        )
    return out


def load_graspit_hand(xml_path: str | Path) -> GraspitHand:
    """Parse a GraspIt robot XML (and its virtual contacts file) into a :class:`GraspitHand`."""
    path = Path(xml_path)
    root = ET.parse(path).getroot()
    dofs = root.findall("dof")
    chains = []
    for ch in root.findall("chain"):
        joints = []
        for j in ch.findall("joint"):
            kind = j.get("type")
            th, d = j.find("theta").text, j.find("d").text
            var = th if kind == "Revolute" else d
            dof, ratio, offset = parse_affine(var)
            if dof is None:
                raise ValueError(f"{path}: joint without DOF")
            joints.append(
                GraspitJoint(
                    kind=kind, dof=dof, ratio=ratio, offset=offset,
                    theta=0.0 if kind == "Revolute" else float(th),
                    d=float(d) if kind == "Revolute" else 0.0,
                    a=float(j.find("a").text), alpha=float(j.find("alpha").text),
                    lo=float(j.find("minValue").text), hi=float(j.find("maxValue").text),
                )
            )
        links = [ln.text.strip() for ln in ch.findall("link")]
        chains.append(GraspitChain(parse_transform(ch.find("transform")), joints, links))
    ap = root.find("approachDirection")
    eig = root.find("eigenGrasps")
    vc = root.find("virtualContacts")
    hand = GraspitHand(
        path=path,
        palm_file=root.find("palm").text.strip(),
        chains=chains,
        n_dof=len(dofs),
        default_velocity=[float(d.find("defaultVelocity").text) for d in dofs],
        dof_type=[d.get("type") for d in dofs],
        approach_point=_floats(ap.find("referenceLocation").text),
        approach_dir=_floats(ap.find("direction").text),
        eigen_file=eig.text.strip() if eig is not None else None,
        contacts_file=vc.text.strip() if vc is not None else None,
    )
    if hand.contacts_file:
        hand.contacts = load_contacts(path.parent / hand.contacts_file)
    return hand


def load_eigengrasps(path: Path, n_dof: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(E (n_eigen, n_dof) as in the file, not normalised; origin (n_dof,)) from a GraspIt eigengrasp XML."""
    root = ET.parse(path).getroot()

    def vals(el: ET.Element) -> NDArray[np.float64]:
        v = np.zeros(n_dof)
        dv = el.find("DimVals")
        for k, x in dv.attrib.items():
            v[int(k[1:])] = float(x)
        return v

    E = np.array([vals(e) for e in root.findall("EG")])
    o = root.find("ORIGIN")
    return E, (vals(o) if o is not None else np.zeros(n_dof))


def read_iv_mesh(path: str | Path) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertices and triangles of an ascii Inventor file (all Coordinate3 / IndexedFaceSet nodes, no transforms)."""
    text = Path(path).read_text(errors="replace")
    verts, faces = [], []
    for m in re.finditer(r"Coordinate3\s*\{\s*point\s*\[([^\]]*)\]", text):
        verts.append(np.array(m.group(1).replace(",", " ").split(), dtype=float).reshape(-1, 3))
    base = 0
    for k, m in enumerate(re.finditer(r"IndexedFaceSet\s*\{[^}]*?coordIndex\s*\[([^\]]*)\]", text, re.S)):
        idx = np.array(m.group(1).replace(",", " ").split(), dtype=int)
        poly, cur = [], []
        for i in idx:
            if i < 0:
                poly.append(cur)
                cur = []
            else:
                cur.append(i)
        for p in poly:
            for t in range(1, len(p) - 1):
                faces.append((p[0], p[t], p[t + 1]))
    V = np.concatenate(verts) if verts else np.zeros((0, 3))
    return V, np.array(faces, dtype=np.int64).reshape(-1, 3)
