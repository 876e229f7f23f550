"""A robot package as untrusted input: names, paths that stay inside the package, URDF / SRDF XML read up front.

A robot package is one directory holding ``robot.toml``, a URDF, its meshes, an optional SRDF and hand files.
Packages may come from strangers (``REACHGRASP_ROBOTS``, the service), so before Pinocchio opens anything:

* every path in the package is relative, has no ``..`` and no ``~``, and resolves (symlinks followed) inside the
  package directory: :func:`inside`;
* a robot name is ``[a-z0-9_-]+`` (at most 64 characters) and equals its directory name: :func:`check_name`;
* the URDF and SRDF are parsed here (:func:`read_urdf`, :func:`read_srdf`) so malformed XML, unknown SRDF links and
  mesh paths pointing outside the package are one-line errors naming the file and the element.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np
from numpy.typing import NDArray

from reachgrasp.errors import ReachgraspError

__all__ = [
    "NAME_RE",
    "PackageError",
    "RobotConfigError",
    "UrdfInfo",
    "UrdfJoint",
    "UrdfMesh",
    "check_name",
    "inside",
    "read_srdf",
    "read_urdf",
]

NAME_RE = re.compile(r"[a-z0-9_-]{1,64}")
MAX_XML_BYTES = 32 * 1024 * 1024  # a URDF or SRDF larger than this is refused before parsing


class RobotConfigError(ReachgraspError):
    """A robot package is malformed, unsafe or inconsistent with its URDF. The message names file, field and reason.

    (Defined here, re-exported by :mod:`reachgrasp.kinematics.robot`; ``PackageError`` is the same class.)
    """

    def __init__(self, path: Path | str, field_name: str, reason: str) -> None:
        self.path = str(path)
        super().__init__(field_name, reason, f"{path}: field '{field_name}': {reason}")


PackageError = RobotConfigError


def check_name(name: object, directory: Path, cfg_path: Path | str) -> str:
    """The robot name: ``[a-z0-9_-]+`` and equal to the package directory's name."""
    if not isinstance(name, str) or not NAME_RE.fullmatch(name):
        raise PackageError(cfg_path, "name", f"expected [a-z0-9_-]+ (at most 64 characters), got {name!r}")
    if name != directory.name:
        raise PackageError(cfg_path, "name", f"{name!r} must equal the package directory name {directory.name!r}")
    return name


def inside(root: Path, rel: object, cfg_path: Path | str, field_name: str, must_exist: bool = True) -> Path:
    """Resolve ``rel`` against the package ``root``; refuse absolute paths, ``..``, ``~`` and symlinks out.

    Returns:
        The resolved path (inside ``root.resolve()``).
    """
    if not isinstance(rel, str) or not rel.strip():
        raise PackageError(cfg_path, field_name, f"expected a relative path inside the package, got {rel!r}")
    p = PurePosixPath(rel.replace("\\", "/"))
    if p.is_absolute() or re.match(r"^[A-Za-z]:", rel) or rel.startswith("~"):
        raise PackageError(cfg_path, field_name, f"absolute path {rel!r}: paths must be relative to the package")
    if ".." in p.parts:
        raise PackageError(cfg_path, field_name, f"path {rel!r} contains '..': paths must stay inside the package")
    base = root.resolve()
    out = (base / Path(*p.parts)).resolve()
    if out != base and base not in out.parents:
        raise PackageError(cfg_path, field_name, f"path {rel!r} resolves outside the package (symlink to {out})")
    if must_exist and not out.is_file():
        raise PackageError(cfg_path, field_name, f"file not found: {rel} (in {base})")
    return out


def _parse_xml(path: Path, what: str) -> ET.Element:
    size = path.stat().st_size
    if size > MAX_XML_BYTES:
        raise PackageError(path, "<file>", f"{what} is {size} bytes, over the {MAX_XML_BYTES} byte limit")
    text = path.read_bytes()
    if b"<!ENTITY" in text or b"<!DOCTYPE" in text:
        raise PackageError(path, "<file>", f"{what} must not declare a DOCTYPE or entities")
    try:
        return ET.fromstring(text)
    except ET.ParseError as e:
        # Pinocchio's XML reader accepts nested comments (MoveIt files have them); so do we, and nothing else.
        try:
            return ET.fromstring(re.sub(rb"<!--.*?-->", b"", text, flags=re.S))
        except ET.ParseError:
            raise PackageError(path, "<file>", f"malformed {what} XML: {e}") from None


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint: ``origin_xyz`` (3,) m in the parent link frame; ``lower``/``upper`` rad or m (None if absent)."""

    name: str
    type: str
    parent: str
    child: str
    origin_xyz: NDArray[np.float64]
    lower: float | None
    upper: float | None
    mimic: str | None = None  # the joint this one follows (URDF <mimic>)


@dataclass(frozen=True)
class UrdfMesh:
    """A mesh referenced by a link: ``kind`` "collision" or "visual", ``scale`` (3,), ``path`` resolved in the package."""

    link: str
    kind: str
    filename: str
    scale: NDArray[np.float64]
    path: Path


@dataclass(frozen=True)
class UrdfInfo:
    """What a URDF declares, read without Pinocchio: robot name, links, joints (in file order), meshes."""

    path: Path
    name: str
    links: tuple[str, ...]
    joints: tuple[UrdfJoint, ...]
    meshes: tuple[UrdfMesh, ...] = field(default=())

    @property
    def root_link(self) -> str:
        children = {j.child for j in self.joints}
        roots = [link for link in self.links if link not in children]
        return roots[0] if roots else self.links[0]

    def parent_of(self) -> dict[str, UrdfJoint]:
        """child link -> the joint that carries it."""
        return {j.child: j for j in self.joints}

    def children_of(self) -> dict[str, list[UrdfJoint]]:
        """link -> the joints whose parent it is (file order)."""
        out: dict[str, list[UrdfJoint]] = {link: [] for link in self.links}
        for j in self.joints:
            out.setdefault(j.parent, []).append(j)
        return out


def _floats(text: str | None, n: int, default: float, path: Path, where: str) -> NDArray[np.float64]:
    if text is None:
        return np.full(n, default)
    try:
        v = np.array([float(t) for t in text.split()], dtype=np.float64)
    except ValueError:
        raise PackageError(path, where, f"expected {n} numbers, got {text!r}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise PackageError(path, where, f"expected {n} finite numbers, got {text!r}")
    return v


def _mesh_rel(filename: str) -> str:
    """Package-relative path of a URDF mesh filename (``package://`` and ``file://`` prefixes removed)."""
    if filename.startswith("package://"):
        return filename[len("package://"):]
    if filename.startswith("file://"):
        return filename[len("file://"):]
    return filename


def read_urdf(urdf: Path, root: Path) -> UrdfInfo:
    """Parse a URDF; check its structure and that every mesh file is inside ``root`` and present.

    Raises:
        PackageError: malformed XML, a joint naming an unknown link, a mesh path outside the package or missing.
    """
    tree = _parse_xml(urdf, "URDF")
    if tree.tag != "robot":
        raise PackageError(urdf, "<robot>", f"root element is <{tree.tag}>, expected <robot>")
    links: list[str] = []
    meshes: list[UrdfMesh] = []
    for el in tree.findall("link"):
        name = el.get("name")
        if not name:
            raise PackageError(urdf, "<link>", "a link has no name")
        if name in links:
            raise PackageError(urdf, f"link[{name}]", "link name repeats")
        links.append(name)
        for kind in ("collision", "visual"):
            for geo in el.findall(f"{kind}/geometry"):
                for m in geo.findall("mesh"):
                    fn = m.get("filename") or ""
                    where = f"link[{name}].{kind}.mesh"
                    rel = _mesh_rel(fn)
                    # Pinocchio resolves package:// URIs and relative names against the package directory.
                    try:
                        p = inside(root, rel, urdf, where)
                    except PackageError as e:
                        shown = f" (filename {fn!r})" if fn != rel else ""
                        raise PackageError(urdf, where, f"{e.reason}{shown}") from None
                    if p.stat().st_size == 0:
                        raise PackageError(urdf, where, f"mesh file is empty: {rel}")
                    scale = _floats(m.get("scale"), 3, 1.0, urdf, f"{where}.scale")
                    meshes.append(UrdfMesh(name, kind, fn, scale, p))
    if not links:
        raise PackageError(urdf, "<robot>", "the URDF has no links")
    joints: list[UrdfJoint] = []
    known = set(links)
    for el in tree.findall("joint"):
        name = el.get("name") or ""
        jt = el.get("type") or ""
        pe, ce = el.find("parent"), el.find("child")
        parent = (pe.get("link") if pe is not None else None) or ""
        child = (ce.get("link") if ce is not None else None) or ""
        where = f"joint[{name or '?'}]"
        if not name:
            raise PackageError(urdf, "<joint>", "a joint has no name")
        for role, link in (("parent", parent), ("child", child)):
            if link not in known:
                raise PackageError(urdf, f"{where}.{role}", f"unknown link {link!r}")
        origin = el.find("origin")
        xyz = _floats(origin.get("xyz") if origin is not None else None, 3, 0.0, urdf, f"{where}.origin.xyz")
        lim = el.find("limit")
        lower = upper = None
        if lim is not None:
            lo, hi = lim.get("lower"), lim.get("upper")
            lower = float(_floats(lo, 1, 0.0, urdf, f"{where}.limit.lower")[0]) if lo is not None else None
            upper = float(_floats(hi, 1, 0.0, urdf, f"{where}.limit.upper")[0]) if hi is not None else None
        mim = el.find("mimic")
        joints.append(UrdfJoint(name, jt, parent, child, xyz, lower, upper, mim.get("joint") if mim is not None else None))
    return UrdfInfo(urdf, tree.get("name") or "", tuple(links), tuple(joints), tuple(meshes))


def read_srdf(srdf: Path, links: set[str] | frozenset[str] | tuple[str, ...]) -> list[tuple[str, str]]:
    """The ``disable_collisions`` pairs of an SRDF; every link named must be a URDF link.

    Raises:
        PackageError: malformed XML, a pair without both links, a link not in the URDF.
    """
    tree = _parse_xml(srdf, "SRDF")
    if tree.tag != "robot":
        raise PackageError(srdf, "<robot>", f"root element is <{tree.tag}>, expected <robot>")
    known = set(links)
    pairs = []
    for i, el in enumerate(tree.iter("disable_collisions")):
        a, b = el.get("link1"), el.get("link2")
        for key, v in (("link1", a), ("link2", b)):
            if not v:
                raise PackageError(srdf, f"disable_collisions[{i}].{key}", "missing")
            if v not in known:
                hint = _did_you_mean(v, known)
                raise PackageError(srdf, f"disable_collisions[{i}].{key}", f"unknown link {v!r} (not in the URDF){hint}")
        pairs.append((str(a), str(b)))
    return pairs


def _did_you_mean(word: str, choices: set[str] | list[str]) -> str:
    import difflib

    close = difflib.get_close_matches(word, sorted(choices), n=1)
    return f"; did you mean {close[0]!r}?" if close else ""
