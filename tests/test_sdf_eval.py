"""SDF quality evaluation: metrics, pose sampling, end-to-end evaluate / sweep / obstacle comparison on a tiny grid,
the shipped obstacle scene, and the CLI (evaluate, sweep, reachability plot)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from reachgrasp.evaluation import sdf_eval as ev
from reachgrasp.cli import app
from reachgrasp.reachability.grid import GridSpec
from reachgrasp.kinematics.ik import IKSettings
from reachgrasp.obstacles import Box, load_obstacles
from reachgrasp.reachability.space import build_reachability
from reachgrasp.resources import load_robot

PI = math.pi
# In front of Fetch's shoulder: a mix of reachable and unreachable cells (3 x 3 x 3 x 2 x 4 x 4 = 864 cells).
TINY = GridSpec((0.4, -0.3, 0.6, -PI, -PI, -PI), (0.9, 0.3, 1.2, PI, PI, PI), (0.2, 0.2, 0.2, PI, PI / 2, PI / 2))
FAST_GT = IKSettings(restarts=8, max_iter=60)
runner = CliRunner()


@pytest.fixture(scope="module")
def fetch():
    return load_robot("fetch")


@pytest.fixture(scope="module")
def tiny_space(fetch):
    return build_reachability(fetch, TINY, use_cache=False, progress=False)


@pytest.fixture(scope="module")
def tiny_space_file(tiny_space, tmp_path_factory):
    return tiny_space.save(tmp_path_factory.mktemp("space") / "tiny.npz")


# -- metrics ----------------------------------------------------------------------------------------------------
def test_metrics_on_hand_made_labels():
    truth = np.array([True, True, False, False, True, False])
    pred = np.array([True, False, False, True, True, False])
    m = ev.confusion(truth, pred)
    assert (m.tp, m.fp, m.tn, m.fn) == (2, 1, 2, 1)
    assert m.n == 6
    assert m.accuracy == pytest.approx(4 / 6)
    assert m.precision == pytest.approx(2 / 3)
    assert m.recall == pytest.approx(2 / 3)
    assert m.f1 == pytest.approx(2 / 3)
    d = m.to_dict()
    assert d["accuracy"] == pytest.approx(4 / 6) and d["tp"] == 2


def test_metrics_perfect_and_undefined():
    t = np.array([True, False, False])
    perfect = ev.confusion(t, t.copy())
    assert perfect.accuracy == perfect.precision == perfect.recall == perfect.f1 == 1.0
    none_pred = ev.confusion(t, np.zeros(3, bool))
    assert math.isnan(none_pred.precision) and none_pred.recall == 0.0
    assert none_pred.to_dict()["precision"] is None and none_pred.to_dict()["f1"] is None
    assert math.isnan(ev.confusion(np.zeros(2, bool), np.zeros(2, bool)).recall)


def test_confusion_rejects_bad_input():
    with pytest.raises(ValueError, match="boolean"):
        ev.confusion(np.array([1, 0]), np.array([True, False]))
    with pytest.raises(ValueError, match="same length"):
        ev.confusion(np.array([True]), np.array([True, False]))


# -- sampling ---------------------------------------------------------------------------------------------------
def test_sample_poses_in_bounds_and_seeded():
    P = ev.sample_poses(TINY, 500, seed=3)
    assert P.shape == (500, 6)
    assert np.all(P >= np.array(TINY.mins)) and np.all(P < np.array(TINY.maxs))
    np.testing.assert_array_equal(P, ev.sample_poses(TINY, 500, seed=3))
    assert not np.array_equal(P, ev.sample_poses(TINY, 500, seed=4))
    # uniform in RPY: pitch fills the whole [-pi, pi) range
    assert P[:, 4].min() < -2.5 and P[:, 4].max() > 2.5
    S = ev.sample_poses(TINY, 500, seed=3, rotations="so3")
    np.testing.assert_array_equal(S[:, :3], P[:, :3])
    assert np.all(np.abs(S[:, 4]) <= PI / 2 + 1e-9)
    with pytest.raises(ValueError):
        ev.sample_poses(TINY, 5, rotations="euler")


def test_sweep_grid_and_default_cells():
    base = load_robot("fetch").config.grid("paper")
    g = ev.sweep_grid(base, 0.05, PI / 8)
    assert g.hash == load_robot("fetch").config.grid("dense").hash  # the authors' dense grid
    assert ev.sweep_grid(base, 0.10, PI / 4).hash == base.hash
    assert g.steps[3] == base.steps[3] == PI  # roll step kept
    default = {(rl, ev.rot_label(rr)) for rl, rr, _ in ev.sweep_cells(base)}
    assert (0.10, "pi/4") in default and (0.20, "pi/2") in default and (0.05, "pi/2") in default
    assert (0.05, "pi/8") not in default and (0.10, "pi/8") not in default
    assert len(ev.sweep_cells(base, full=True)) == 9


# -- end to end on a tiny grid ------------------------------------------------------------------------------------
def test_evaluate_tiny_grid(fetch, tiny_space, tmp_path):
    assert 0 < tiny_space.n_reachable < TINY.n_poses
    logs: list[str] = []
    res = ev.evaluate(fetch, tiny_space, n=300, seed=1, res_lin=0.2, res_rot=PI / 2, settings=FAST_GT,
                      gt_cache=tmp_path / "gt.npz", log=logs.append)  # fmt: skip
    gt = res["ground_truth"]
    assert res["n"] == 300 and gt["n"] == 300
    assert 0 < gt["n_reachable"] < 300
    assert res["tp"] + res["fp"] + res["tn"] + res["fn"] == 300
    for k in ("accuracy", "precision", "recall", "f1"):
        assert 0.0 <= res[k] <= 1.0
    assert res["accuracy"] > 0.6  # far better than chance on this grid
    assert res["sdf_generation_seconds"] > 0
    # higher threshold: precision does not drop, recall does not rise
    th = res["thresholds"]
    assert th[-1]["recall"] <= th[0]["recall"]
    # the cached ground truth is reused with the same key
    res2 = ev.evaluate(fetch, tiny_space, n=300, seed=1, res_lin=0.2, res_rot=PI / 2, settings=FAST_GT,
                       gt_cache=tmp_path / "gt.npz", log=logs.append)  # fmt: skip
    assert any("reusing" in s for s in logs)
    assert res2["accuracy"] == res["accuracy"]


def test_ground_truth_labels_are_verified(fetch, tiny_space):
    P = ev.sample_poses(TINY, 100, seed=2)
    gt = ev.ground_truth(fetch, P, tiny_space, settings=FAST_GT)
    from reachgrasp.kinematics.ik import pose_errors

    q = gt.q[gt.reachable]
    pe, re = pose_errors(fetch, q, P[gt.reachable])
    assert np.all(pe < 1e-3) and np.all(re < 1e-2)
    assert np.all(np.isnan(gt.q[~gt.reachable]))
    assert gt.n_reachable_unseeded <= gt.n_reachable + 2  # seeds only help (random restarts differ slightly)


def test_sweep_tiny(fetch, tiny_space, tmp_path):
    cells = [(0.2, PI / 2, TINY)]
    res = ev.sweep(fetch, tiny_space, tmp_path, n=200, seed=0, r_values=(0.1, 1.0), settings=FAST_GT, cells=cells,
                   progress=False)  # fmt: skip
    assert len(res["rows"]) == 2
    for row in res["rows"]:
        assert 0 <= row["accuracy"] <= 1 and row["sdf_seconds"] >= 0 and row["space_source"] == "given"
    for f in ("sweep.csv", "sweep.md", "sweep.json", "ground_truth.npz"):
        assert (tmp_path / f).is_file()
    csv_lines = (tmp_path / "sweep.csv").read_text().strip().splitlines()
    assert csv_lines[0].startswith("res_lin_cm,res_rot,r,") and len(csv_lines) == 3
    md = (tmp_path / "sweep.md").read_text()
    assert "0.979" in md and "| 20 cm | pi/2 | 0.1 |" in md


def test_obstacle_comparison_tiny(fetch, tiny_space):
    # A box filling the middle of the tiny grid: every mode must block cells, and the obstacle-aware labels can only
    # lose reachable poses.
    obs = [Box((0.25, 0.25, 0.25), np.array([[1, 0, 0, 0.65], [0, 1, 0, 0.0], [0, 0, 1, 0.85], [0, 0, 0, 1.0]]))]
    res = ev.evaluate_obstacles(fetch, tiny_space, obs, n=200, seed=0, res_lin=0.2, res_rot=PI / 2, settings=FAST_GT,
                                modes=("none", "paper", "hand", "arm"))  # fmt: skip
    assert res["ground_truth_obstacles"]["n_reachable"] < res["ground_truth_free"]["n_reachable"]
    assert res["affected"] > 0
    m = res["modes"]
    assert m["none"]["cells_blocked"] == 0
    for mode in ("paper", "hand", "arm"):
        assert m[mode]["cells_blocked"] > 0
        assert 0 <= m[mode]["accuracy"] <= 1 and m[mode]["embed_seconds"] >= 0
    assert m["paper"]["accuracy"] >= m["none"]["accuracy"]


# -- the shipped scene --------------------------------------------------------------------------------------------
def test_obstacle_scene_parses():
    path = ev.scene_path("fetch", "obstacles")
    assert path.name == "sdf_obstacles_fetch.toml" and path.is_file()
    obs = load_obstacles(path)
    assert len(obs) == 3 and all(isinstance(o, Box) for o in obs)
    table = obs[0]
    top = table.T_base_obstacle[2, 3] + table.size[2] / 2
    assert top == pytest.approx(0.73)
    for box in obs[1:]:  # both boxes stand on the table top
        bottom = box.T_base_obstacle[2, 3] - box.size[2] / 2
        assert bottom == pytest.approx(top, abs=1e-6)
        assert table.contains(box.T_base_obstacle[:3, 3][None] * [1, 1, 0] + [0, 0, 0.705])[0]


def test_hand_geometry_in_ee_frame(fetch):
    hg = ev.hand_geometry_ee(fetch)
    assert len(hg) == 3  # gripper_link + two fingers
    for g, T in hg:
        assert T.shape == (4, 4) and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3))
        assert 0.0 < T[0, 3] < 0.3  # in front of the wrist, along the approach (+x)


# -- CLI ------------------------------------------------------------------------------------------------------
def test_cli_evaluate_json(tiny_space_file, tmp_path):
    r = runner.invoke(app, ["sdf", "evaluate", "--robot", "fetch", "--space", str(tiny_space_file), "--n", "150",
                            "--res-lin", "0.2", "--res-rot", "pi/2", "--json", "--cache-dir", str(tmp_path)])  # fmt: skip
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout.strip().splitlines()[-1])
    assert data["n"] == 150 and 0 <= data["accuracy"] <= 1 and "sdf_generation_seconds" in data
    assert (tmp_path / "ground_truth.npz").is_file()


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--method", "bogus"], "--method"),
        (["--scene", "nope"], "--scene"),
        (["--n", "0"], "--n"),
        (["--modes", "paper,x"], "--modes"),
        (["--res-rot", "abc"], "--res-rot"),
        (["--space", "/nonexistent.npz"], "--space"),
    ],
)
def test_cli_evaluate_bad_input(args, needle):
    r = runner.invoke(app, ["sdf", "evaluate", "--robot", "fetch", *args])
    assert r.exit_code == 2
    assert needle in r.output


def test_cli_reachability_plot_writes_png(tiny_space_file, tmp_path):
    out = tmp_path / "fig.png"
    r = runner.invoke(app, ["reachability", "plot", "--robot", "fetch", "--space", str(tiny_space_file), "--z", "0.8",
                            "--rpy", "0 0 0", "--rpy", "0 pi/2 0", "-o", str(out), "--json"])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads(r.stdout.strip().splitlines()[-1])
    assert data["columns"] == 2 and data["approach_axis"] == 0 and data["z"] == pytest.approx(0.8)


def test_cli_reachability_plot_bad_input(tiny_space_file, tmp_path):
    r = runner.invoke(app, ["reachability", "plot", "--robot", "fetch", "--space", str(tiny_space_file), "--z", "5",
                            "-o", str(tmp_path / "x.png")])  # fmt: skip
    assert r.exit_code == 2 and "--z" in r.output
    r = runner.invoke(app, ["reachability", "plot", "--robot", "fetch", "--z", "0.8", "--rpy", "0 0", "-o",
                            str(tmp_path / "x.png")])  # fmt: skip
    assert r.exit_code == 2 and "--rpy" in r.output
