"""Packaging: where the bundled data and the cache are found, ``--version``, and a wheel built here that plans a
grasp when installed outside the checkout."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from importlib import metadata
from pathlib import Path

import pytest
from typer.testing import CliRunner

import reachgrasp
from reachgrasp import data
from reachgrasp.cli import app
from reachgrasp.kinematics.robot import find_robot_config

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()


@pytest.fixture
def clean_env(monkeypatch):
    for k in ("REACHGRASP_DATA", "REACHGRASP_ROBOTS", "REACHGRASP_CACHE", "XDG_CACHE_HOME"):
        monkeypatch.delenv(k, raising=False)
    return monkeypatch


# -- bundled data -----------------------------------------------------------------------------------
def test_bundled_dirs_in_a_checkout_are_the_top_level_ones(clean_env):
    assert data.bundled_robots_dir() == (ROOT / "robots").resolve()
    assert data.bundled_objects_dir() == (ROOT / "objects").resolve()
    assert find_robot_config("fetch") == (ROOT / "robots" / "fetch" / "robot.toml").resolve()


def test_package_links_reach_the_top_level_data():
    # The wheel's package data comes through these links; they must point at the checkout's directories.
    for name in ("robots", "objects"):
        link = ROOT / "reachgrasp" / "_data" / name
        assert link.is_symlink() and link.resolve() == (ROOT / name).resolve()


def test_reachgrasp_data_replaces_the_bundled_location(clean_env, tmp_path):
    (tmp_path / "robots").mkdir()
    (tmp_path / "objects").mkdir()
    os.symlink(ROOT / "robots" / "fetch", tmp_path / "robots" / "fetch")
    clean_env.setenv("REACHGRASP_DATA", str(tmp_path))
    assert data.bundled_robots_dir() == (tmp_path / "robots").resolve()
    assert data.bundled_objects_dir() == (tmp_path / "objects").resolve()
    cfg = find_robot_config("fetch")
    assert cfg.parent.parent == (tmp_path / "robots").resolve()
    assert cfg.resolve() == (ROOT / "robots" / "fetch" / "robot.toml").resolve()
    with pytest.raises(FileNotFoundError, match="unknown robot 'staubli_barrett'"):
        find_robot_config("staubli_barrett")


def test_reachgrasp_data_not_a_directory_is_a_one_line_cli_error(clean_env, tmp_path):
    clean_env.setenv("REACHGRASP_DATA", str(tmp_path / "missing"))
    with pytest.raises(FileNotFoundError, match="REACHGRASP_DATA: not a directory"):
        data.data_root()
    r = runner.invoke(app, ["ik", "--robot", "fetch", "--pose", "0.6 0 0.8 0 0 0"])
    assert r.exit_code == 2 and "REACHGRASP_DATA" in r.stderr and len(r.stderr.strip().splitlines()) == 1


# -- cache directory --------------------------------------------------------------------------------
def test_cache_dir_precedence(clean_env, tmp_path):
    clean_env.setenv("HOME", str(tmp_path / "home"))
    assert data.cache_dir() == tmp_path / "home" / ".cache" / "reachgrasp"
    clean_env.setenv("XDG_CACHE_HOME", "relative/ignored")
    assert data.cache_dir() == tmp_path / "home" / ".cache" / "reachgrasp"
    clean_env.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert data.cache_dir() == tmp_path / "xdg" / "reachgrasp"
    clean_env.setenv("REACHGRASP_CACHE", str(tmp_path / "mine"))
    assert data.cache_dir() == tmp_path / "mine"
    clean_env.setenv("REACHGRASP_CACHE", "")
    assert data.cache_dir() is None


# -- version ----------------------------------------------------------------------------------------
def test_version_flag():
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and r.stdout.strip() == f"reachgrasp {reachgrasp.__version__}"


# -- the wheel --------------------------------------------------------------------------------------
def _copy_sources(dst: Path) -> Path:
    """The files a build reads, copied so the build leaves no build/ or egg-info in the checkout and no stale
    build/ of an earlier run leaks into the wheel. The _data links are copied as links."""
    dst.mkdir()
    for f in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / f, dst / f)
    skip = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(ROOT / "reachgrasp", dst / "reachgrasp", symlinks=True, ignore=skip)
    for d in ("robots", "objects"):
        shutil.copytree(ROOT / d, dst / d, ignore=skip)
    return dst


def _tracked_data_files() -> set[str] | None:
    """``robots/`` and ``objects/`` files under version control, or None without git."""
    git = shutil.which("git")
    if git is None or not (ROOT / ".git").exists():
        return None
    r = subprocess.run([git, "ls-files", "robots", "objects"], cwd=ROOT, capture_output=True, text=True)
    return set(r.stdout.split("\n")) - {""} if r.returncode == 0 else None


def test_wheel_installed_outside_the_checkout_plans_a_grasp(tmp_path):
    if tuple(int(p) for p in metadata.version("setuptools").split(".")[:2]) < (77, 0):
        pytest.skip("building the wheel needs setuptools>=77 in this environment (pip install -e '.[test]')")
    src = _copy_sources(tmp_path / "src")
    dist, site, work = tmp_path / "dist", tmp_path / "site", tmp_path / "work"
    work.mkdir()
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run(pip + ["wheel", "--no-deps", "--no-build-isolation", "-w", str(dist), str(src)], check=True)
    (wheel,) = dist.glob("reachgrasp-*.whl")

    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    shipped = {n.removeprefix("reachgrasp/_data/") for n in names if n.startswith("reachgrasp/_data/")}
    assert "robots/fetch/reachability/paper.npz" in shipped and "objects/001_chips_can/mesh.obj" in shipped
    assert not any(n.startswith(("robots/", "objects/")) for n in names)  # data only inside the package
    tracked = _tracked_data_files()
    if tracked is not None:
        assert shipped == tracked  # everything under version control, nothing else (no caches)
    meta = next(n for n in names if n.endswith(".dist-info/METADATA"))
    with zipfile.ZipFile(wheel) as z:
        text = z.read(meta).decode()
    assert f"Version: {reachgrasp.__version__}\n" in text and "License-Expression: BSD-3-Clause AND" in text

    subprocess.run(pip + ["install", "--no-deps", "--target", str(site), str(wheel)], check=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith("REACHGRASP_")}
    env.update(PYTHONPATH=str(site), REACHGRASP_CACHE=str(tmp_path / "cache"))

    def run(*args: str) -> str:
        r = subprocess.run([sys.executable, *args], cwd=work, env=env, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr[-2000:]
        return r.stdout

    where = json.loads(run("-c", "import json, reachgrasp, reachgrasp.data as d; print(json.dumps("
                               "[reachgrasp.__file__, str(d.bundled_robots_dir()), str(d.bundled_objects_dir())]))"))
    for p in where:
        assert Path(p).is_relative_to(site), where  # the installed copy, not the checkout
    assert run("-m", "reachgrasp", "--version").strip() == f"reachgrasp {reachgrasp.__version__}"
    mesh = Path(where[2]) / "001_chips_can" / "mesh.obj"
    out = run(str(site / "bin" / "reachgrasp"), "plan", "--robot", "fetch", "--mesh", str(mesh),
              "--object-pose", "0.75 0 0.8 0 0 0 1", "--steps", "300", "--json")
    res = json.loads(out.strip().splitlines()[-1])
    assert res["grasps"] and all(len(g["pose_in_base"]["position"]) == 3 for g in res["grasps"])
    assert not any(work.iterdir())  # nothing written to the working directory
