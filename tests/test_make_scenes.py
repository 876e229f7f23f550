"""scripts/make_scenes.py: the development-set split, resting poses and the scene files it wrote."""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import make_scenes as M  # noqa: E402

SET_FILES = ("fetch_tuning", "fetch_report", "staubli_barrett_tuning", "staubli_barrett_report")


def test_sets_file_is_its_seeded_split_and_disjoint() -> None:
    sets = M.split_sets(ROOT / "scenes" / "sets.toml")
    d = tomllib.loads((ROOT / "scenes" / "sets.toml").read_text())
    grouped = {i for ids in d["groups"].values() for i in ids}
    assert set(sets["tuning"]).isdisjoint(sets["report"])
    assert set(sets["tuning"]) | set(sets["report"]) == grouped
    assert grouped.isdisjoint(d["seen"])
    assert all((ROOT / "objects" / i / "mesh.obj").is_file() for i in grouped | set(d["seen"]))
    # Every kind group is represented in both sets.
    for ids in d["groups"].values():
        assert set(ids) & set(sets["tuning"]) and set(ids) & set(sets["report"])


def test_split_sets_rejects_a_moved_object(tmp_path: Path) -> None:
    text = (ROOT / "scenes" / "sets.toml").read_text()
    d = tomllib.loads(text)
    moved = d["sets"]["tuning"][0]
    bad = text.replace(f'tuning = ["{moved}", ', "tuning = [").replace('report = [', f'report = ["{moved}", ')
    p = tmp_path / "sets.toml"
    p.write_text(bad)
    with pytest.raises(SystemExit, match="differ from the seeded split"):
        M.split_sets(p)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_resting_quat_turns_the_lowest_extent_axis_up(axis: int) -> None:
    ext = np.array([0.2, 0.3, 0.25])
    ext[axis] = 0.02
    V = np.random.default_rng(0).uniform(-0.5, 0.5, (200, 3)) * ext
    R = M.quat_matrix(M.resting_quat(V))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    W = V @ R.T
    assert np.argmin(W.max(0) - W.min(0)) == 2


def test_quat_mul_matches_matrix_product() -> None:
    a, b = M.yaw_quat(0.7), M.resting_quat(np.diag([0.01, 0.2, 0.3]))
    np.testing.assert_allclose(M.quat_matrix(M.quat_mul(a, b)), M.quat_matrix(a) @ M.quat_matrix(b), atol=1e-12)


@pytest.mark.parametrize("name", SET_FILES)
def test_set_scene_files_hold_their_set_with_nine_poses_each(name: str) -> None:
    sets = M.split_sets(ROOT / "scenes" / "sets.toml")
    scenes = tomllib.loads((ROOT / "scenes" / f"{name}.toml").read_text())["scenes"]
    objs = [sc["object"]["mesh"].split("/")[2] for sc in scenes]
    assert sorted(set(objs)) == sorted(sets[name.rsplit("_", 1)[1]])
    for o in set(objs):
        kinds = [sc["kind"] for sc, oo in zip(scenes, objs) if oo == o]
        assert {k: kinds.count(k) for k in set(kinds)} == {"far": 4, "near": 2, "border_clutter": 2, "flat": 1}
    for sc in scenes:
        if sc["kind"] == "border_clutter":
            assert any(ob["name"] == "front_box" for ob in sc["obstacles"])
