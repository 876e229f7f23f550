"""Robot packages for the createRobot tests: the TX60L with the Barrett hand (assembled as tests/test_onboarding.py
does, ``robot init`` run once), on a coarse default grid (16,384 poses) so a build takes seconds, and archives of
it, good and hostile."""

from __future__ import annotations

import importlib.util
import io
import shutil
import tarfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

COARSE = """
[grids.coarse]
x = [-0.9, 1.1, 0.25]
y = [-0.9, 1.1, 0.25]
z = [-0.3, 1.7, 0.25]
roll = ["-pi", "pi", "pi"]
pitch = ["-pi", "pi", "pi/2"]
yaw = ["-pi", "pi", "pi/2"]
"""
CHUNK_SIZE = 1024  # 16 chunks of the coarse grid


def _onboarding():
    spec = importlib.util.spec_from_file_location("_onboarding", ROOT / "tests" / "test_onboarding.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def make_base(dst: Path) -> Path:
    """A checked package directory ``dst`` (name = its directory name) with robot.toml, URDF, SRDF, meshes, hand."""
    from reachgrasp.kinematics.robot_init import init_robot

    ob = _onboarding()
    d = ob.assemble_barrett_tx60l(dst)
    init_robot(d, samples=300)
    text = (d / "robot.toml").read_text()
    text = text.replace('licence = "unknown"', 'licence = "Apache-2.0"').replace(
        'palm_frame = "tool0"', 'palm_frame = "approach_tran"').replace(
        "\n[grids]\ndefault = \"paper\"", "\n" + ob._readme_hand_block() + "\n[grids]\ndefault = \"coarse\"")
    (d / "robot.toml").write_text(text + COARSE)
    return d


def variant(base: Path, parent: Path, name: str) -> Path:
    """A copy of the base package renamed ``name``."""
    d = parent / name
    if d.exists():  # the same variant for another backend: start from the base again
        shutil.rmtree(d)
    shutil.copytree(base, d)
    cfg = d / "robot.toml"
    cfg.write_text(cfg.read_text().replace(f'name = "{base.name}"', f'name = "{name}"', 1))
    return d


def tar_gz(d: Path, top: bool = True) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as t:
        t.add(d, arcname=d.name if top else ".")
    return buf.getvalue()


def zip_of(d: Path, extra: dict[str, bytes] | None = None) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for p in sorted(d.rglob("*")):
            if p.is_file():
                z.write(p, f"{d.name}/{p.relative_to(d)}")
        for name, data in (extra or {}).items():
            z.writestr(name, data)
    return buf.getvalue()


def with_tar_member(d: Path, info: tarfile.TarInfo, data: bytes = b"") -> bytes:
    """A tar.gz of the package plus one extra member (a link, a device, a path outside...)."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as t:
        t.add(d, arcname=d.name)
        t.addfile(info, io.BytesIO(data) if data else None)
    return buf.getvalue()
