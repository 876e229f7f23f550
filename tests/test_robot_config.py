"""Broken robot configs fail at load with an error naming the file, the field and the reason."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from reachgrasp.kinematics.robot import Robot, RobotConfig, RobotConfigError

SRC = Path(__file__).resolve().parents[1] / "robots" / "fetch"


@pytest.fixture()
def fetch_copy(tmp_path) -> Path:
    d = tmp_path / "fetch"
    shutil.copytree(SRC, d, ignore=shutil.ignore_patterns("reachability"))
    return d


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, 1))


def _expect(d: Path, field: str, reason: str, file: str = "robot.toml") -> None:
    with pytest.raises(RobotConfigError) as ei:
        Robot.load(d)
    e = ei.value
    msg = str(e)
    assert file in msg and field in msg and re.search(reason, msg), msg
    assert e.field.startswith(field.split(".")[0])


def test_copy_loads(fetch_copy):
    r = Robot.load(fetch_copy)
    assert r.n_dof == 7 and r.name == "fetch"


def test_unknown_frame(fetch_copy):
    _edit(fetch_copy / "robot.toml", 'ee_frame = "wrist_roll_link"', 'ee_frame = "no_such_link"')
    _expect(fetch_copy, "ee_frame", "unknown frame 'no_such_link'")


def test_unknown_joint(fetch_copy):
    _edit(fetch_copy / "robot.toml", '"shoulder_pan_joint", "shoulder_lift_joint"', '"shoulder_pan_joint", "bogus_joint"')
    _expect(fetch_copy, "groups.arm", "unknown joint 'bogus_joint'")


def test_unknown_fixed_joint(fetch_copy):
    _edit(fetch_copy / "robot.toml", "head_pan_joint = 0.0", "head_spin_joint = 0.0")
    _expect(fetch_copy, "fixed_joints.head_spin_joint", "unknown joint")


def test_missing_file(fetch_copy):
    (fetch_copy / "moveit" / "fetch.srdf").unlink()
    _expect(fetch_copy, "srdf", "file not found")
    with pytest.raises(RobotConfigError, match="urdf.*file not found"):
        _edit(fetch_copy / "robot.toml", 'urdf = "fetch.urdf"', 'urdf = "gone.urdf"')
        RobotConfig.load(fetch_copy)


def test_reversed_limits_in_urdf(fetch_copy):
    _edit(fetch_copy / "fetch.urdf", 'lower="-1.221" upper="1.518"', 'lower="1.518" upper="-1.221"')
    _expect(fetch_copy, "groups.arm", "limits reversed")


def test_bad_grid(fetch_copy):
    _edit(fetch_copy / "robot.toml", "x = [0.0, 1.2, 0.1]", "x = [1.2, 0.0, 0.1]")
    _expect(fetch_copy, "grids.paper", "max .* must be greater than min")


def test_bad_grid_expression(fetch_copy):
    _edit(fetch_copy / "robot.toml", 'roll = ["-pi", "pi", "pi"]', 'roll = ["-pi", "pi", "tau"]')
    _expect(fetch_copy, "grids.paper", "expected a number")


def test_fixed_value_outside_limits(fetch_copy):
    _edit(fetch_copy / "robot.toml", "torso_lift_joint = 0.0          # m", "torso_lift_joint = 0.9          # m")
    _expect(fetch_copy, "fixed_joints.torso_lift_joint", "outside the joint limits")


def test_unknown_group(fetch_copy):
    with pytest.raises(RobotConfigError, match=r"robot\.toml: field 'planning\.group': unknown group 'legs'"):
        RobotConfig.load(fetch_copy, group="legs")
