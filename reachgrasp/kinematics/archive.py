"""Unpack a robot package archive (zip, tar, tar.gz/bz2/xz) from an untrusted source into a directory.

Every member is checked before a byte is written: its name is relative, has no ``..`` and no drive or ``~``
prefix; it is a regular file or a directory (no symlinks, hardlinks, devices or FIFOs); the member count, the
declared unpacked size and the decompression ratio stay under :class:`ArchiveLimits`. Sizes are enforced again
while the bytes are written (a member that unpacks to more than it declared is cut off), so a lying header cannot
get past the limits. A failure raises :class:`ArchiveError` naming the member and the reason; the caller removes
the partly written directory.

A package is either the archive's top level or its one top-level directory (``myarm/robot.toml``, as ``tar czf
myarm.tgz myarm`` makes it); :func:`extract_package` strips that directory.
"""

from __future__ import annotations

import io
import re
import stat
import tarfile
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import IO, Iterator

from reachgrasp.errors import ReachgraspError

__all__ = ["ArchiveError", "ArchiveLimits", "extract_package"]

BLOCK = 1 << 16
RATIO_MIN_BYTES = 1 << 20
"""Members (and archives) unpacking to less than this are never refused for their ratio: small text files of
repeated characters compress well without being bombs."""


class ArchiveError(ReachgraspError):
    """An archive member (or the archive) was refused. ``member`` is its name in the archive ("" for the whole
    archive); ``too_large`` marks a size or count limit (HTTP 413) rather than a malformed or unsafe one (422)."""

    def __init__(self, member: str, reason: str, too_large: bool = False, limit: str | None = None) -> None:
        self.member, self.too_large, self.limit = member, too_large, limit
        where = f"member {member!r}: " if member else ""
        super().__init__("file", f"{where}{reason}")


@dataclass(frozen=True)
class ArchiveLimits:
    """Limits on one archive.

    Attributes:
        max_files: members (files and directories).
        max_unpacked_bytes: sum of the unpacked file sizes (bytes).
        max_ratio: unpacked / packed size, of each member (zip) and of the whole archive.
    """

    max_files: int = 2000
    max_unpacked_bytes: int = 512 * 1024 * 1024
    max_ratio: float = 100.0


@dataclass(frozen=True)
class _Member:
    name: str  # as in the archive
    parts: tuple[str, ...]  # the safe relative path
    is_dir: bool
    size: int  # declared unpacked size (bytes)
    packed: int  # compressed size (zip), else the size


def _safe_parts(name: str) -> tuple[str, ...]:
    """The relative path of a member name, or an :class:`ArchiveError` if it is absolute or leaves the package."""
    n = name.replace("\\", "/")
    if n.startswith("/") or re.match(r"^[A-Za-z]:", n) or n.startswith("~"):
        raise ArchiveError(name, "absolute path: members must be relative to the package")
    parts = tuple(p for p in PurePosixPath(n).parts if p not in ("", "."))
    if ".." in parts:
        raise ArchiveError(name, "path contains '..': members must stay inside the package")
    if any("\x00" in p for p in parts):
        raise ArchiveError(name, "path contains a NUL character")
    return parts


def _zip_members(z: zipfile.ZipFile) -> Iterator[_Member]:
    for info in z.infolist():
        mode = info.external_attr >> 16  # Unix mode when made on Unix; some writers leave the type bits 0
        if stat.S_IFMT(mode) and not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
            kind = "a symlink" if stat.S_ISLNK(mode) else "not a regular file"
            raise ArchiveError(info.filename, f"{kind}: only regular files and directories are accepted")
        if info.flag_bits & 0x1:
            raise ArchiveError(info.filename, "encrypted members are not accepted")
        yield _Member(info.filename, _safe_parts(info.filename), info.is_dir(), int(info.file_size),
                      int(info.compress_size))


def _tar_members(t: tarfile.TarFile) -> Iterator[tuple[_Member, tarfile.TarInfo]]:
    for info in t:
        if info.issym() or info.islnk():
            kind = "a symlink" if info.issym() else "a hardlink"
            raise ArchiveError(info.name, f"{kind} (to {info.linkname!r}): only regular files and directories are "
                                          "accepted")
        if not (info.isreg() or info.isdir()):
            raise ArchiveError(info.name, "a device, FIFO or other special file: only regular files and "
                                          "directories are accepted")
        yield _Member(info.name, _safe_parts(info.name), info.isdir(), int(info.size), int(info.size)), info


class _Budget:
    """Counts members and bytes against the limits (declared sizes first, then the bytes actually written)."""

    def __init__(self, limits: ArchiveLimits, packed_total: int) -> None:
        self.limits, self.packed_total = limits, max(1, packed_total)
        self.files = 0
        self.declared = 0
        self.written = 0

    def admit(self, m: _Member) -> None:
        lim = self.limits
        self.files += 1
        if self.files > lim.max_files:
            raise ArchiveError(m.name, f"more than {lim.max_files} members in the archive", True, "max_robot_files")
        self.declared += m.size
        if self.declared > lim.max_unpacked_bytes:
            raise ArchiveError(m.name, f"the archive unpacks to more than {lim.max_unpacked_bytes} bytes", True,
                               "max_robot_unpacked_bytes")
        if m.size >= RATIO_MIN_BYTES and m.size > lim.max_ratio * max(1, m.packed):
            raise ArchiveError(m.name, f"decompression ratio {m.size / max(1, m.packed):.0f} is over the limit of "
                                       f"{lim.max_ratio:g} (a zip bomb?)", False, "max_robot_ratio")
        self._check_total_ratio(m.name, self.declared)

    def _check_total_ratio(self, name: str, unpacked: int) -> None:
        lim = self.limits
        if unpacked >= RATIO_MIN_BYTES and unpacked > lim.max_ratio * self.packed_total:
            raise ArchiveError(name, f"the archive's decompression ratio {unpacked / self.packed_total:.0f} is over "
                                     f"the limit of {lim.max_ratio:g} (a zip bomb?)", False, "max_robot_ratio")

    def copy(self, m: _Member, src: IO[bytes], dst: Path) -> None:
        """Write one member, refusing it as soon as it unpacks past its declared size or the limits."""
        n = 0
        with open(dst, "xb") as f:
            while True:
                block = src.read(BLOCK)
                if not block:
                    break
                n += len(block)
                self.written += len(block)
                if n > m.size:
                    raise ArchiveError(m.name, f"unpacks to more than its declared {m.size} bytes")
                if self.written > self.limits.max_unpacked_bytes:
                    raise ArchiveError(m.name, f"the archive unpacks to more than {self.limits.max_unpacked_bytes} "
                                               "bytes", True, "max_robot_unpacked_bytes")
                self._check_total_ratio(m.name, self.written)
                f.write(block)


def _target(dest: Path, parts: tuple[str, ...], name: str) -> Path:
    out = dest.joinpath(*parts)
    if out.exists() and not out.is_dir():
        raise ArchiveError(name, "duplicate member")
    return out


def _strip(members: list[_Member]) -> list[_Member]:
    """Drop a single top-level directory that holds everything."""
    tops = {m.parts[0] for m in members if m.parts}
    if len(tops) == 1 and all(len(m.parts) > 1 or m.is_dir for m in members if m.parts):
        return [_Member(m.name, m.parts[1:], m.is_dir, m.size, m.packed) for m in members if len(m.parts) > 1]
    return [m for m in members if m.parts]


def extract_package(data: bytes, dest: Path, limits: ArchiveLimits | None = None) -> Path:
    """Unpack an archive's bytes into the empty or missing directory ``dest``; returns ``dest``.

    Raises:
        ArchiveError: not a zip or tar archive, or a member refused (see the module docstring).
    """
    limits = limits or ArchiveLimits()
    dest.mkdir(parents=True, exist_ok=True)
    budget = _Budget(limits, len(data))
    if zipfile.is_zipfile(io.BytesIO(data)):
        try:
            with zipfile.ZipFile(io.BytesIO(data)) as z:
                members = list(_zip_members(z))
                for m in members:
                    budget.admit(m)
                for m in _strip(members):
                    out = _target(dest, m.parts, m.name)
                    if m.is_dir:
                        out.mkdir(parents=True, exist_ok=True)
                        continue
                    out.parent.mkdir(parents=True, exist_ok=True)
                    with z.open(m.name) as src:
                        budget.copy(m, src, out)
        except FileExistsError as e:
            raise ArchiveError(str(e.filename or ""), "duplicate member") from None
        except (zipfile.BadZipFile, zipfile.LargeZipFile, NotImplementedError, EOFError, zlib.error, OSError) as e:
            raise ArchiveError("", f"unreadable zip archive ({type(e).__name__}: {e})") from None
        return dest
    try:
        with tarfile.open(fileobj=io.BytesIO(data), mode="r:*") as t:
            pairs = []
            for m, info in _tar_members(t):
                budget.admit(m)
                pairs.append((m, info))
            stripped = {m.name: m for m in _strip([m for m, _ in pairs])}
            for m, info in pairs:
                sm = stripped.get(m.name)
                if sm is None:
                    continue
                out = _target(dest, sm.parts, m.name)
                if m.is_dir:
                    out.mkdir(parents=True, exist_ok=True)
                    continue
                out.parent.mkdir(parents=True, exist_ok=True)
                src = t.extractfile(info)
                if src is None:
                    raise ArchiveError(m.name, "cannot be read")
                budget.copy(sm, src, out)
    except tarfile.TarError as e:
        raise ArchiveError("", f"not a zip or tar archive ({e})") from None
    except FileExistsError as e:
        raise ArchiveError(str(e.filename or ""), "duplicate member") from None
    except (EOFError, OSError, zlib.error) as e:  # a truncated or corrupt compressed stream
        raise ArchiveError("", f"unreadable archive ({type(e).__name__}: {e})") from None
    return dest
