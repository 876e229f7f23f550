"""Robot package archives are hostile input: ``reachgrasp.kinematics.archive.extract_package`` refuses members
outside the package, links and devices, too many members, too many bytes and zip bombs, naming the member."""

from __future__ import annotations

import io
import os
import tarfile
import zipfile
from pathlib import Path

import pytest

from reachgrasp.kinematics.archive import ArchiveError, ArchiveLimits, extract_package


def _zip(members: dict[str, bytes], symlink: str | None = None) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
        if symlink is not None:
            info = zipfile.ZipInfo(symlink)
            info.external_attr = (0o120777 << 16)  # S_IFLNK
            z.writestr(info, "/etc/passwd")
    return buf.getvalue()


def _tar(members: dict[str, bytes], extra: list[tarfile.TarInfo] = ()) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as t:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            t.addfile(info, io.BytesIO(data))
        for info in extra:
            t.addfile(info)
    return buf.getvalue()


def _refused(data: bytes, tmp: Path, limits: ArchiveLimits | None = None) -> ArchiveError:
    with pytest.raises(ArchiveError) as e:
        extract_package(data, tmp / "out", limits)
    return e.value


def test_good_package_top_directory_stripped(tmp_path):
    for data in (_zip({"arm/robot.toml": b"name = 'arm'\n", "arm/meshes/a.stl": b"solid a\n"}),
                 _tar({"arm/robot.toml": b"name = 'arm'\n", "arm/meshes/a.stl": b"solid a\n"})):
        out = extract_package(data, tmp_path / f"o{len(os.listdir(tmp_path))}")
        assert (out / "robot.toml").read_bytes() == b"name = 'arm'\n"
        assert (out / "meshes" / "a.stl").is_file()


def test_flat_package_kept(tmp_path):
    out = extract_package(_zip({"robot.toml": b"x", "arm.urdf": b"<robot/>"}), tmp_path / "o")
    assert sorted(os.listdir(out)) == ["arm.urdf", "robot.toml"]


@pytest.mark.parametrize("name", ["arm/../../evil.txt", "../evil.txt", "arm/meshes/../../../x"])
def test_traversal_refused(name, tmp_path):
    for data in (_zip({"arm/robot.toml": b"x", name: b"evil"}), _tar({"arm/robot.toml": b"x", name: b"evil"})):
        e = _refused(data, tmp_path)
        assert e.member == name and "'..'" in e.reason and not e.too_large
    assert not (tmp_path / "evil.txt").exists() and not (tmp_path.parent / "evil.txt").exists()


@pytest.mark.parametrize("name", ["/etc/evil", "C:/evil", "~/evil"])
def test_absolute_refused(name, tmp_path):
    e = _refused(_zip({"robot.toml": b"x", name: b"evil"}), tmp_path)
    assert e.member == name and "absolute" in e.reason


def test_links_and_devices_refused(tmp_path):
    e = _refused(_zip({"arm/robot.toml": b"x"}, symlink="arm/meshes/link.stl"), tmp_path)
    assert e.member == "arm/meshes/link.stl" and "symlink" in e.reason
    sym = tarfile.TarInfo("arm/meshes/link.stl")
    sym.type, sym.linkname = tarfile.SYMTYPE, "/etc/passwd"
    assert "symlink" in _refused(_tar({"arm/robot.toml": b"x"}, [sym]), tmp_path).reason
    hard = tarfile.TarInfo("arm/hard")
    hard.type, hard.linkname = tarfile.LNKTYPE, "arm/robot.toml"
    assert "hardlink" in _refused(_tar({"arm/robot.toml": b"x"}, [hard]), tmp_path).reason
    dev = tarfile.TarInfo("arm/dev")
    dev.type = tarfile.CHRTYPE
    e = _refused(_tar({"arm/robot.toml": b"x"}, [dev]), tmp_path)
    assert e.member == "arm/dev" and "device" in e.reason


def test_count_size_and_ratio_limits(tmp_path):
    many = {f"arm/f{i}.txt": b"x" for i in range(20)}
    e = _refused(_zip(many), tmp_path, ArchiveLimits(max_files=10))
    assert e.too_large and e.limit == "max_robot_files"
    big = {"arm/big.bin": os.urandom(3 << 20)}
    e = _refused(_tar(big), tmp_path, ArchiveLimits(max_unpacked_bytes=2 << 20))
    assert e.too_large and e.member == "arm/big.bin" and e.limit == "max_robot_unpacked_bytes"
    bomb = _zip({"arm/robot.toml": b"x", "arm/bomb.bin": bytes(20 << 20)})
    assert len(bomb) < 100_000
    e = _refused(bomb, tmp_path)
    assert not e.too_large and e.member == "arm/bomb.bin" and "ratio" in e.reason
    e = _refused(_tar({"arm/bomb.bin": bytes(20 << 20)}), tmp_path)  # tar.gz: the whole archive's ratio
    assert not e.too_large and "ratio" in e.reason


def test_not_an_archive(tmp_path):
    e = _refused(b"hello, not an archive", tmp_path)
    assert e.member == "" and "archive" in e.reason
