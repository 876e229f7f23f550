"""Bring your own robot: onboarding from a bare URDF with ``robot init`` + ``robot check`` + ``reachability build``,
and broken packages that must fail at load with one line and exit code 2.

The bare Staubli TX60L (``tests/data/staubli_tx60l``, Apache-2.0) and the TX60L with the Barrett hand, assembled
here from the shipped ``robots/staubli_barrett`` files, are built on coarse grids; their IK labels are compared with
a thorough IK recheck on a sample of cells.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from reachgrasp.cli import app

ROOT = Path(__file__).resolve().parents[1]
TX60L = ROOT / "tests" / "data" / "staubli_tx60l"
BARRETT = ROOT / "robots" / "staubli_barrett"
runner = CliRunner()

# Coarse grid around the arm (0.92 m reach, shoulder 0.375 m above base_link): 8 x 8 x 8 x 2 x 4 x 4 = 16,384 poses.
COARSE = """
[grids.coarse]
x = [-0.9, 1.1, 0.25]
y = [-0.9, 1.1, 0.25]
z = [-0.3, 1.7, 0.25]
roll = ["-pi", "pi", "pi"]
pitch = ["-pi", "pi", "pi/2"]
yaw = ["-pi", "pi", "pi/2"]
"""


def _cli(*args: str, env: dict[str, str] | None = None):
    return runner.invoke(app, [str(a) for a in args], env=env)


def _init(d: Path, samples: int = 2000) -> None:
    r = _cli("robot", "init", d, "--samples", str(samples))
    assert r.exit_code == 0, r.output
    (d / "robot.toml").write_text((d / "robot.toml").read_text().replace('licence = "unknown"', 'licence = "Apache-2.0"') + COARSE)


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, 1))


def assemble_barrett_tx60l(dst: Path) -> Path:
    """The bare TX60L with the CRLab Barrett end-of-arm tooling (subtree below staubli_rx60l_link7) on its tool0."""
    shutil.copytree(TX60L, dst, ignore=shutil.ignore_patterns("*.urdf"))
    arm = ET.parse(TX60L / "staubli_tx60l.urdf").getroot()
    full = ET.parse(BARRETT / "staubli_bhand.urdf").getroot()
    kids: dict[str, list[ET.Element]] = {}
    for j in full.findall("joint"):
        kids.setdefault(j.find("parent").get("link"), []).append(j)
    links = {link.get("name"): link for link in full.findall("link")}
    todo, take = ["staubli_rx60l_link7"], []
    while todo:
        parent = todo.pop()
        for j in kids.get(parent, []):
            if j.get("name") == "joint_6-tool0":  # CRLab's own tool0 = the TX60L tool0
                continue
            if parent == "staubli_rx60l_link7":
                j.find("parent").set("link", "tool0")
            child = j.find("child").get("link")
            take += [links[child], j]
            todo.append(child)
    arm.extend(take)
    arm.set("name", dst.name)
    ET.ElementTree(arm).write(dst / f"{dst.name}.urdf", xml_declaration=True)
    for m in ("palm_280.dae", "finger.dae", "finger_tip.dae", "knuckle.dae"):
        shutil.copy(BARRETT / "meshes" / m, dst / "meshes" / m)
    shutil.copy(BARRETT / "hand_contacts.toml", dst / "hand_contacts.toml")
    return dst


def _readme_hand_block() -> str:
    text = (ROOT / "README.md").read_text()
    m = re.search(r"<!-- worked-example: hand.*?-->\s*```toml\n(.*?)```", text, re.S)
    assert m, "README worked example block not found"
    return m.group(1)


def _agreement(robot, space, n: int = 300, seed: int = 0) -> float:
    """Share of sampled grid cells where the stored label equals a thorough IK recheck (30 restarts, 200 iterations)."""
    from reachgrasp.kinematics.ik import IKSettings, solve_ik

    rng = np.random.default_rng(seed)
    flat = space.mask.reshape(-1)
    reach, unreach = np.flatnonzero(flat), np.flatnonzero(~flat)
    cells = np.r_[rng.choice(reach, n // 2, replace=False), rng.choice(unreach, n // 2, replace=False)]
    res = solve_ik(robot, space.grid.poses(cells), IKSettings(restarts=30, max_iter=200))
    return float(np.mean(res.success == flat[cells]))


def _build(d: Path, out: Path, cache: Path):
    r = _cli("reachability", "build", "--robot", d, "--grid", "coarse", "--out", out, "--cache-dir", cache, "--quiet",
             "--json")
    return r


# -- onboarding from nothing ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def bare(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("pkgs") / "staubli_tx60l"
    shutil.copytree(TX60L, d)
    _init(d)
    return d


def test_init_writes_config_and_srdf(bare):
    text = (bare / "robot.toml").read_text()
    assert 'ee_frame = "tool0"' in text and 'base_frame = "base_link"' in text
    assert '"joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6"' in text
    srdf = (bare / "staubli_tx60l.srdf").read_text()
    adjacent = re.findall(r'link1="(\w+)" link2="(\w+)" reason="Adjacent"', srdf)
    assert sorted(adjacent) == [("base_link", "link_1"), ("link_1", "link_2"), ("link_2", "link_3"),
                                ("link_3", "link_4"), ("link_4", "link_5"), ("link_5", "link_6")]  # fmt: skip
    assert "2000 random configurations" in srdf and "REVIEW" in srdf
    # A second init never overwrites the user's files.
    r = _cli("robot", "init", bare)
    assert r.exit_code == 2 and "already exists" in r.stderr


def test_bare_arm_onboarded(bare, tmp_path):
    r = _cli("robot", "check", bare)
    assert r.exit_code == 0, r.output
    assert "ok: staubli_tx60l" in r.stdout and "no [hand] section" in r.stdout
    assert "suggested position step 0.075 m" in r.stdout  # finer than Fetch's 0.1 m for this smaller 6-DOF arm
    out = tmp_path / "tx60l.npz"
    r = _build(bare, out, tmp_path / "cache")
    assert r.exit_code == 0, r.output
    info = json.loads(r.stdout.strip().splitlines()[-1])
    assert 0.1 < info["n_reachable"] / info["n_poses"] < 0.9 and info["licence"] == "Apache-2.0"
    r = _cli("reachability", "info", out, "--json")
    assert json.loads(r.stdout)["licence"] == "Apache-2.0"
    from reachgrasp.resources import load_robot
    from reachgrasp.reachability.space import ReachabilitySpace

    robot = load_robot(bare)
    space = ReachabilitySpace.load(out, robot=robot)
    assert _agreement(robot, space) >= 0.99

    # Hand-less: plan says what it needs in one line; rank works with a [tcp].
    mesh = ROOT / "objects" / "006_mustard_bottle" / "mesh.obj"
    r = _cli("plan", "--robot", bare, "--mesh", mesh, "--object-pose", "0.5 0 0.3 0 0 0 1", "--no-progress")
    assert r.exit_code == 2 and r.stderr.count("\n") == 1 and "no [hand] section" in r.stderr and "README" in r.stderr
    sdf = tmp_path / "sdf.npz"
    assert _cli("sdf", "build", out, "-o", sdf).exit_code == 0
    grasps = tmp_path / "grasps.json"
    # Two top grasps (TCP z pointing down) and one from below the object, through the table.
    down = [0.0, 1.0, 0.0, 0.0]  # 180 deg about x
    grasps.write_text(json.dumps([{"pose_in_object": [0, 0, 0.1] + down}, {"pose_in_object": [0, 0, -1.5, 0, 0, 0, 1]},
                                  {"pose_in_object": [0.02, 0, 0.1] + down}]))  # fmt: skip
    r = _cli("rank", "--robot", bare, "--mesh", mesh, "--object-pose", "0.5 0 0.3 0 0 0 1", "--grasps", grasps,
             "--sdf", sdf, "--json")
    assert r.exit_code == 2 and "[tcp] pose" in r.stderr
    _edit(bare / "robot.toml", "\n[grids]", "\n[tcp]\npose = [0.0, 0.0, 0.15, 0, 0, 0]\n\n[grids]")
    r = _cli("rank", "--robot", bare, "--mesh", mesh, "--object-pose", "0.5 0 0.3 0 0 0 1", "--grasps", grasps,
             "--sdf", sdf, "--json")
    assert r.exit_code == 0, r.output
    ranked = json.loads(r.stdout)["ranked"]
    assert len(ranked) == 3 and ranked[-1]["index"] == 1 and not ranked[-1]["reachable"] and ranked[0]["reachable"]
    assert ranked[0]["R"] >= ranked[1]["R"] >= ranked[2]["R"]


def test_no_srdf_fails_loudly(tmp_path):
    d = tmp_path / "staubli_tx60l"
    shutil.copytree(TX60L, d)
    _init(d, samples=200)
    _edit(d / "robot.toml", 'srdf = "staubli_tx60l.srdf"', "")
    r = _cli("robot", "check", d)
    assert r.exit_code == 2 and "home configuration in self-collision: link_4 / link_5" in r.stderr
    r = _build(d, tmp_path / "x.npz", tmp_path / "cache")
    assert r.exit_code == 2 and r.stderr.count("\n") == 1, r.output
    assert "under 0.1 %" in r.stderr and "self-collision at home" in r.stderr and "robot init" in r.stderr


def test_barrett_on_tx60l_worked_example(tmp_path):
    d = assemble_barrett_tx60l(tmp_path / "tx60l_barrett")
    _init(d)
    text = (d / "robot.toml").read_text()
    assert "bh_j11_joint = 0.0" in text  # the fingers are fixed (open hand), not in the group
    _edit(d / "robot.toml", 'palm_frame = "tool0"', 'palm_frame = "approach_tran"')
    _edit(d / "robot.toml", "\n[grids]", "\n" + _readme_hand_block() + "\n[grids]")
    r = _cli("robot", "check", d)
    assert r.exit_code == 0, r.output
    assert "no [hand] section" not in r.stdout
    out = tmp_path / "b.npz"
    r = _build(d, out, tmp_path / "cache")
    assert r.exit_code == 0, r.output
    from reachgrasp.grasping.hand import Hand
    from reachgrasp.resources import load_robot
    from reachgrasp.reachability.space import ReachabilitySpace

    robot = load_robot(d)
    space = ReachabilitySpace.load(out, robot=robot)
    assert 0.05 < space.n_reachable / space.grid.n_poses < 0.9
    assert _agreement(robot, space) >= 0.99
    hand = Hand.load(robot.config)
    assert hand.n_dof == 4 and hand.n_eigen == 2
    # The onboarded robot plans like a shipped one (short annealing: this checks the wiring, not grasp quality).
    sdf = tmp_path / "sdf.npz"
    assert _cli("sdf", "build", out, "-o", sdf).exit_code == 0
    mesh = ROOT / "objects" / "006_mustard_bottle" / "mesh.obj"
    r = _cli("plan", "--robot", d, "--mesh", mesh, "--object-pose", "0.6 0 0.2 0 0 0 1", "--sdf", sdf, "--steps", "200",
             "--n-grasps", "2", "--no-progress", "--json")
    assert r.exit_code == 0, r.output
    grasps = json.loads(r.stdout)["grasps"]  # the default planner: each one's arm verified by IK on the new robot
    assert 1 <= len(grasps) <= 2 and all(g["reachability_test"] == "ik" and g["arm_joint_values"] for g in grasps)


# -- broken packages ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("template") / "staubli_tx60l"
    shutil.copytree(TX60L, d)
    _init(d, samples=200)
    return d


def _mm(d: Path) -> None:
    u = d / "staubli_tx60l.urdf"
    u.write_text(re.sub(r'xyz="([^"]+)"', lambda m: 'xyz="' + " ".join(str(float(v) * 1000) for v in m.group(1).split()) + '"',
                        u.read_text()))  # fmt: skip


def _append(text: str):
    return lambda d: (d / "robot.toml").write_text((d / "robot.toml").read_text().replace("\n[grids]", "\n" + text + "\n[grids]", 1))


def _symlink_out(d: Path) -> None:
    outside = d.parent / "outside.stl"
    shutil.copy(d / "meshes" / "tx60" / "collision" / "link_3.stl", outside)
    (d / "meshes" / "tx60" / "collision" / "link_3.stl").unlink()
    os.symlink(outside, d / "meshes" / "tx60" / "collision" / "link_3.stl")


def _rename(d: Path, new: str) -> Path:
    nd = d.parent / new
    d.rename(nd)
    _edit(nd / "robot.toml", 'name = "staubli_tx60l"', f'name = "{new}"')
    return nd


CFG, URDF, SRDF = "robot.toml", "staubli_tx60l.urdf", "staubli_tx60l.srdf"
LINK3 = "meshes/tx60/collision/link_3.stl"
CASES = {
    "unknown key": (lambda d: _edit(d / CFG, 'srdf = ', 'srdff = '), "check", r"field 'srdff': unknown key; did you mean 'srdf'"),
    "unknown srdf link": (lambda d: _edit(d / SRDF, 'link2="link_6"', 'link2="link_66"'), "check",
                          r"staubli_tx60l\.srdf: field 'disable_collisions\[\d+\]\.link2': unknown link 'link_66'"),
    "home in collision": (lambda d: _edit(d / CFG, "joint_5 = 0.0", "joint_5 = 2.0"), "check",
                          r"field 'home': home configuration in self-collision: link_4 / link_6"),
    "mm units": (_mm, "check", r"joint\[joint_1\]\.origin': offset of 375\.0 m .*millimetres"),
    "mesh in mm": (lambda d: _edit(d / URDF, f'filename="{LINK3}"', f'filename="{LINK3}" scale="1000 1000 1000"'), "check",
                   r"link\[link_3\]\.collision\.mesh': mesh is \d+\.\d m across .*millimetres"),
    "not toml": (lambda d: (d / CFG).write_bytes(b"\xff\xfe[grids"), "check", r"robot\.toml: field '<file>': not valid TOML"),
    "cone environment": (_append('[[environment]]\ntype = "cone"\nradius = 0.1\npose = [0, 0, 0, 0, 0, 0]'), "check",
                         r"field 'environment\[0\]': .*expected one of"),
    "negative size": (_append('[[environment]]\ntype = "box"\nsize = [-1.0, 1.0, 0.05]\npose = [0, 0, 0, 0, 0, 0]'),
                      "build", r"field 'environment\[0\]': .*size"),
    "missing mesh": (lambda d: (d / LINK3).unlink(), "check", r"field 'link\[link_3\]\.collision\.mesh': file not found"),
    "corrupt mesh": (lambda d: (d / LINK3).write_bytes(b"solid? no" * 20), "build",
                     r"staubli_tx60l\.urdf: field 'link\[link_3\]\.collision\.mesh': cannot load: unreadable mesh"),
    "malformed urdf": (lambda d: (d / URDF).write_text((d / URDF).read_text()[:3000]), "check", r"malformed URDF XML"),
    "malformed srdf": (lambda d: (d / SRDF).write_text((d / SRDF).read_text()[:-30]), "build", r"malformed SRDF XML"),
    "9**9**9 in a grid": (lambda d: _edit(d / CFG, "x = [-0.9, 1.1, 0.25]", 'x = [-0.9, "9**9**9", 0.25]'), "check",
                          r"field 'grids\.coarse': .*expected a number"),
    "huge grid (check)": (lambda d: _edit(d / CFG, "x = [-0.9, 1.1, 0.25]", "x = [-0.9, 1.1, 0.00001]"), "check",
                          r"over the cap of 50,000,000 poses"),
    "huge grid (build)": (lambda d: _edit(d / CFG, "x = [-0.9, 1.1, 0.25]", "x = [-0.9, 1.1, 0.00001]"), "build",
                          r"--grid: [\d,]+ poses; about .* on disk: over the cap of 50,000,000 poses.*--force"),
    "absolute urdf": (lambda d: _edit(d / CFG, f'urdf = "{URDF}"', f'urdf = "{d / URDF}"'), "check", r"field 'urdf': absolute path"),
    "absolute mesh": (lambda d: _edit(d / URDF, LINK3, "/etc/hostname"), "check", r"link\[link_3\]\.collision\.mesh': absolute path"),
    "dotdot srdf": (lambda d: _edit(d / CFG, f'srdf = "{SRDF}"', f'srdf = "../{d.name}/{SRDF}"'), "check", r"field 'srdf': .*contains '\.\.'"),
    "dotdot mesh": (lambda d: _edit(d / URDF, LINK3, "meshes/../../x/" + LINK3), "check", r"contains '\.\.'"),
    "symlink out": (_symlink_out, "check", r"link\[link_3\]\.collision\.mesh': .*resolves outside the package"),
    "name shadows fetch (by name)": (lambda d: _rename(d, "fetch"), "ik-by-name", r"would shadow the bundled robot"),
    "name shadows fetch (check)": (lambda d: _rename(d, "fetch"), "check", r"name of a bundled robot"),
    "name not its directory": (lambda d: _edit(d / CFG, 'name = "staubli_tx60l"', 'name = "tx60l"'), "check",
                               r"field 'name': 'tx60l' must equal the package directory name"),
    "bad name": (lambda d: _rename(d, "TX60L"), "check", r"field 'name': expected \[a-z0-9_-\]\+"),
    "path escape by name": (lambda d: None, "ik-escape", r"not a robot name"),
    "licence typo": (lambda d: _edit(d / CFG, "licence =", "license ="), "check", r"'license': unknown key; did you mean 'licence'"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_broken_package(case, template, tmp_path):
    breaker, command, needle = CASES[case]
    d = tmp_path / "staubli_tx60l"
    shutil.copytree(template, d, symlinks=True)
    moved = breaker(d)
    d = moved if isinstance(moved, Path) else d
    env = None
    if command == "check":
        r = _cli("robot", "check", d)
    elif command == "build":
        r = _build(d, tmp_path / "x.npz", tmp_path / "cache")
    elif command == "ik-by-name":
        env = {"REACHGRASP_ROBOTS": str(d.parent)}
        r = _cli("ik", "--robot", d.name, "--pose", "0.5 0 0.5 0 0 0", env=env)
    else:
        r = _cli("ik", "--robot", "../../x", "--pose", "0.5 0 0.5 0 0 0")
    assert r.exit_code == 2, (case, r.output)
    err = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert len(err) == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert re.search(needle, err[0]), err[0]
    assert "Traceback" not in r.output


def test_user_robot_by_name_and_srdf_wins(template, tmp_path, monkeypatch):
    """A user package is found by name through REACHGRASP_ROBOTS; its own SRDF (not a generated one) is used."""
    from reachgrasp.kinematics.robot import Robot, find_robot_config

    d = tmp_path / "myarm"
    shutil.copytree(template, d)
    _edit(d / CFG, 'name = "staubli_tx60l"', 'name = "myarm"')
    srdf = (d / SRDF).read_text()
    (d / SRDF).write_text(re.sub(r'\s*<disable_collisions [^>]*reason="Never"/>', "", srdf))
    monkeypatch.setenv("REACHGRASP_ROBOTS", str(tmp_path))
    assert find_robot_config("myarm") == d / CFG
    robot = Robot.load("myarm")
    assert len(robot.srdf_pairs) == 6 and len(robot.collision_model.collisionPairs) == 15  # 21 pairs - 6 adjacent
    with pytest.raises(FileNotFoundError, match="unknown robot 'nope'"):
        find_robot_config("nope")
