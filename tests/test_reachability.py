"""Reachability space: chunks (idempotent, cached, resumable), file round trip and mismatch errors, CLI, shipped files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from reachgrasp.reachability import space as rmod
from reachgrasp.cli import app
from reachgrasp.kinematics.collision import checker_for
from reachgrasp.reachability.grid import GridSpec
from reachgrasp.kinematics.ik import IKSettings, Reason, pose_errors
from reachgrasp.reachability.space import (
    ChunkResult,
    ReachabilityFileError,
    ReachabilitySpace,
    build_chunk,
    build_reachability,
    chunk_key,
)
from reachgrasp.resources import load_robot

PI = math.pi
SMALL = GridSpec((0.3, -0.3, 0.5, -PI, -PI, -PI), (0.9, 0.3, 1.1, PI, PI, PI), (0.2, 0.2, 0.2, PI, PI / 2, PI / 2))
ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()


@pytest.fixture(scope="module")
def fetch():
    return load_robot("fetch")


@pytest.fixture(scope="module")
def small_space(fetch, tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    return build_reachability(fetch, SMALL, chunk_size=96, cache_dir=cache, progress=False), cache


def test_chunk_is_deterministic(fetch):
    a = build_chunk(fetch, SMALL, 2, chunk_size=96)
    b = build_chunk(fetch, SMALL, 2, chunk_size=96)
    np.testing.assert_array_equal(a.reachable, b.reachable)
    np.testing.assert_array_equal(a.reason, b.reason)
    np.testing.assert_array_equal(a.q, b.q)
    assert a.reachable.any() and not a.reachable.all()


def test_labels_confirmed_by_fk_and_collision(fetch, small_space):
    space, _ = small_space
    assert space.grid.shape == SMALL.shape and space.mask.shape == SMALL.shape
    idx, q = space.joint_solutions
    assert len(idx) == space.n_reachable and q.dtype == np.float32
    pe, re = pose_errors(fetch, q.astype(np.float64), SMALL.poses(idx))
    assert pe.max() < 1e-3 and re.max() < 1e-2  # float32 storage keeps ~1e-6 m
    assert not checker_for(fetch).classify(q.astype(np.float64)).any()
    assert fetch.within_limits(np.where(np.isfinite(fetch.lower), q.astype(np.float64), 0.0), tol=0).all()
    reason = space.reason.reshape(-1)
    assert np.all((reason == Reason.OK) == space.mask.reshape(-1))


def test_cache_resume_and_skip(fetch, small_space, monkeypatch):
    space, cache = small_space
    files = sorted((cache / "chunks").glob("*.npz"))
    assert len(files) == -(-SMALL.n_poses // 96)
    files[1].unlink()  # an interrupted build: one chunk missing
    files[2].write_bytes(b"truncated")  # and one damaged
    calls = []
    real = rmod.build_chunk

    def counting(robot, grid, idx, *a, **k):
        calls.append(idx)
        return real(robot, grid, idx, *a, **k)

    monkeypatch.setattr(rmod, "build_chunk", counting)
    again = build_reachability(fetch, SMALL, chunk_size=96, cache_dir=cache, progress=False)
    assert sorted(calls) == [1, 2]
    np.testing.assert_array_equal(again.mask, space.mask)
    np.testing.assert_array_equal(again.solution_q, space.solution_q)
    calls.clear()
    build_reachability(fetch, SMALL, chunk_size=96, cache_dir=cache, progress=False)
    assert calls == []
    assert not list((cache / "chunks").glob("*.tmp*"))


def test_chunk_key_depends_on_inputs(fetch):
    k = chunk_key(fetch, SMALL, 96, 0, IKSettings())
    assert k != chunk_key(fetch, SMALL, 96, 1, IKSettings())
    assert k != chunk_key(fetch, SMALL, 48, 0, IKSettings())
    assert k != chunk_key(fetch, SMALL, 96, 0, IKSettings(restarts=2))
    assert rmod.robot_hash(fetch) in k and SMALL.hash in k


def test_parallel_build_matches_serial(fetch, small_space, tmp_path):
    space, _ = small_space
    par = build_reachability(fetch, SMALL, workers=2, chunk_size=96, use_cache=False, progress=False)
    np.testing.assert_array_equal(par.mask, space.mask)
    np.testing.assert_array_equal(par.solution_q, space.solution_q)


def test_file_round_trip_and_queries(fetch, small_space, tmp_path):
    space, _ = small_space
    p = space.save(tmp_path / "s.npz")
    back = ReachabilitySpace.load(p, robot=fetch)
    np.testing.assert_array_equal(back.mask, space.mask)
    np.testing.assert_array_equal(back.solution_index, space.solution_index)
    np.testing.assert_array_equal(back.solution_q, space.solution_q)
    assert back.grid == SMALL and back.robot_hash == rmod.robot_hash(fetch) and back.ik_settings == IKSettings().to_dict()
    assert back.info()["n_poses"] == SMALL.n_poses
    cells = SMALL.poses(np.arange(SMALL.n_poses))
    jitter = cells + np.array([0.04, -0.04, 0.04, 0.3, 0.3, -0.3])
    np.testing.assert_array_equal(back.is_reachable(jitter), space.mask.reshape(-1))
    q = back.joint_solution(cells)
    assert np.isnan(q[~space.mask.reshape(-1)]).all() and np.isfinite(q[space.mask.reshape(-1)]).all()
    outside = np.array([[2.0, 0, 0.8, 0, 0, 0], [0.5, 0, -1.0, 0, 0, 0]])
    assert not back.is_reachable(outside).any() and np.isnan(back.joint_solution(outside)).all()
    # 4 x 4 input gives the same answer
    from reachgrasp.rotations import pose6_to_matrix

    np.testing.assert_array_equal(back.is_reachable(pose6_to_matrix(cells[:50])), space.mask.reshape(-1)[:50])


def test_load_errors(fetch, small_space, tmp_path):
    space, _ = small_space
    p = space.save(tmp_path / "s.npz")
    with pytest.raises(ReachabilityFileError, match="built for robot 'fetch'"):
        ReachabilitySpace.load(p, robot=load_robot("staubli_barrett"))
    with pytest.raises(ReachabilityFileError, match="hash"):
        ReachabilitySpace.load(p, robot=load_robot("fetch", "arm_with_torso"))
    with pytest.raises(ReachabilityFileError, match="grid"):
        ReachabilitySpace.load(p, grid=fetch.config.grid())
    z = dict(np.load(p))
    z["format_version"] = np.int64(99)
    bad = tmp_path / "v99.npz"
    np.savez(bad, **z)
    with pytest.raises(ReachabilityFileError, match="unknown reachability format version 99"):
        ReachabilitySpace.load(bad)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(ReachabilityFileError):
        ReachabilitySpace.load(junk)
    with pytest.raises(FileNotFoundError):
        ReachabilitySpace.load(tmp_path / "missing.npz")


@pytest.mark.parametrize("robot_name", ["fetch", "staubli_barrett"])
def test_shipped_space_matches_rebuilt_chunks(robot_name):
    robot = load_robot(robot_name)
    path = ROOT / "robots" / robot_name / "reachability" / "paper.npz"
    space = ReachabilitySpace.load(path, robot=robot, grid=robot.config.grid("paper"))
    assert space.grid.n_poses == robot.config.grid("paper").n_poses
    cs = int(space.extra["chunk_size"])
    settings = IKSettings(**space.ik_settings)
    flat_mask = space.mask.reshape(-1)
    n_chunks = -(-space.grid.n_poses // cs)
    # Two chunks with many reachable cells, one at the start.
    counts = np.add.reduceat(flat_mask, np.arange(0, space.grid.n_poses, cs))
    picks = sorted({0, int(np.argmax(counts)), int(np.argsort(counts)[-len(counts) // 3])})
    for c in picks:
        assert 0 <= c < n_chunks
        r = build_chunk(robot, space.grid, c, settings, chunk_size=cs)
        np.testing.assert_array_equal(r.reachable, flat_mask[r.start : r.stop])
        np.testing.assert_array_equal(r.reason, space.reason.reshape(-1)[r.start : r.stop])
        sel = (space.solution_index >= r.start) & (space.solution_index < r.stop)
        np.testing.assert_allclose(r.q, space.solution_q[sel], atol=1e-5)


def _shipped_labels_only() -> list[tuple[str, Path]]:
    return [(d.name, f) for d in sorted((ROOT / "robots").iterdir()) for f in sorted((d / "reachability").glob("*.npz"))
            if f.stem != "paper"]  # fmt: skip


@pytest.mark.parametrize("robot_name,path", _shipped_labels_only() or [pytest.param("", None, marks=pytest.mark.skip(reason="no space other than paper.npz is shipped"))])
def test_shipped_labels_only_space_matches_rebuilt_chunks(robot_name, path):
    robot = load_robot(robot_name)
    space = ReachabilitySpace.load(path, robot=robot, grid=robot.config.grid(path.stem))
    assert not space.has_solutions and path.stat().st_size < space.grid.n_poses / 8 * 1.1  # about 1 bit per pose
    cs = int(space.extra["chunk_size"])
    settings = IKSettings(**space.ik_settings)
    flat_mask = space.mask.reshape(-1)
    counts = np.add.reduceat(flat_mask, np.arange(0, space.grid.n_poses, cs))
    for c in sorted({int(np.argmax(counts)), int(np.argsort(counts)[-len(counts) // 3])}):
        r = build_chunk(robot, space.grid, c, settings, chunk_size=cs)
        np.testing.assert_array_equal(r.reachable, flat_mask[r.start : r.stop])


def test_shipped_fetch_count():
    space = ReachabilitySpace.load(ROOT / "robots" / "fetch" / "reachability" / "paper.npz")
    assert space.grid.n_poses == 675_840
    assert 90_000 < space.n_reachable < 115_000  # paper: 102,692 (MoveIt IK, torso fixed)


# -- CLI --------------------------------------------------------------------------------------------
def test_cli_info_query_ik(small_space, tmp_path):
    space, _ = small_space
    p = space.save(tmp_path / "s.npz")
    r = runner.invoke(app, ["reachability", "info", str(p), "--json"])
    assert r.exit_code == 0, r.output
    info = json.loads(r.stdout.strip().splitlines()[-1])
    assert info["robot"] == "fetch" and info["grid_shape"] == list(SMALL.shape)
    assert info["n_poses"] == SMALL.n_poses and info["n_reachable"] == space.n_reachable and "build_seconds" in info
    k = int(space.solution_index[0])
    pose = " ".join(f"{v:.6f}" for v in SMALL.poses([k])[0])
    npy = tmp_path / "p.npy"
    np.save(npy, SMALL.poses(np.arange(10)))
    r = runner.invoke(app, ["reachability", "query", str(p), "--pose", pose, "--poses", str(npy), "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout.strip().splitlines()[-1])["results"]
    assert len(res) == 11 and res[0]["reachable"] is True and res[0]["reason"] == "OK" and len(res[0]["q"]) == 7
    assert [x["reachable"] for x in res[1:]] == list(space.mask.reshape(-1)[:10])
    r = runner.invoke(app, ["ik", "--robot", "fetch", "--pose", "0.6 0 0.8 0 0 0", "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["success"] is True and out["reason"] == "OK" and len(out["q"]) == 7
    r = runner.invoke(app, ["ik", "--robot", "fetch", "--pose", "4 0 0.8 0 0 0", "--json"])
    assert r.exit_code == 0 and json.loads(r.stdout.strip())["reason"] == "OUT_OF_REACH"


@pytest.fixture
def tiny_fetch(tmp_path):
    """A copy of the Fetch config with a one-cell-column grid ``tiny`` (keeps CLI builds quick)."""
    import shutil

    robot_dir = tmp_path / "robots"
    shutil.copytree(ROOT / "robots" / "fetch", robot_dir / "fetch", ignore=shutil.ignore_patterns("reachability"))
    toml = robot_dir / "fetch" / "robot.toml"
    toml.write_text(toml.read_text() + '\n[grids.tiny]\nx = [0.5, 0.7, 0.1]\ny = [0.0, 0.1, 0.1]\nz = [0.8, 1.0, 0.1]\n'
                    'roll = ["-pi", "pi", "pi"]\npitch = ["-pi", "pi", "pi/2"]\nyaw = ["-pi", "pi", "pi/2"]\n')
    return robot_dir / "fetch"


def test_cli_build_small(tmp_path, tiny_fetch):
    out = tmp_path / "tiny.npz"
    r = runner.invoke(app, ["reachability", "build", "--robot", str(tiny_fetch), "--grid", "tiny", "--out",
                            str(out), "--cache-dir", str(tmp_path / "c"), "--quiet", "--json"])
    assert r.exit_code == 0, r.output
    info = json.loads(r.stdout.strip().splitlines()[-1])
    assert info["n_poses"] == 2 * 1 * 2 * 2 * 4 * 4 and out.is_file()


def test_cli_build_rerun_reports_the_cache(tmp_path, tiny_fetch, monkeypatch):
    # Default cache: $REACHGRASP_CACHE, never the working directory.
    cache, work = tmp_path / "cache", tmp_path / "work"
    work.mkdir()
    monkeypatch.setenv("REACHGRASP_CACHE", str(cache))
    monkeypatch.chdir(work)
    args = ["reachability", "build", "--robot", str(tiny_fetch), "--grid", "tiny", "--chunk-size", "16", "--quiet"]
    r = runner.invoke(app, args + ["--out", str(tmp_path / "a.npz"), "--json"])
    assert r.exit_code == 0, r.output
    first = json.loads(r.stdout.strip().splitlines()[-1])
    n = -(-first["n_poses"] // 16)
    assert first["from_cache"] is False and first["chunks"] == first["chunks_computed"] == n
    assert first["chunks_from_cache"] == 0 and first["build_seconds"] > 0 and first["poses_per_s"] > 0
    assert first["cache_dir"] == str(cache) and len(list((cache / "chunks").glob("*.npz"))) == n
    assert not any(work.iterdir())

    r = runner.invoke(app, args + ["--out", str(tmp_path / "b.npz"), "--json"])
    again = json.loads(r.stdout.strip().splitlines()[-1])
    assert again["from_cache"] is True and again["chunks_from_cache"] == n and again["chunks_computed"] == 0
    assert again["build_seconds"] is None and again["poses_per_s"] is None
    assert again["n_reachable"] == first["n_reachable"]
    # The file keeps the build cost recorded in the chunks, not only the time it took to load them.
    b = ReachabilitySpace.load(tmp_path / "b.npz")
    recorded = sum(ChunkResult.load(f).seconds for f in (cache / "chunks").glob("*.npz"))
    assert b.extra["from_cache"] is True and recorded > 0 and b.build_seconds >= recorded

    r = runner.invoke(app, args + ["--out", str(tmp_path / "c.npz")])
    assert r.exit_code == 0 and "from the cache" in r.stdout and "build_seconds" not in r.stdout
    assert f"chunks_from_cache: {n}" in r.stdout


def test_empty_cache_setting_disables_the_chunk_cache(fetch, tmp_path, monkeypatch):
    monkeypatch.setenv("REACHGRASP_CACHE", "")
    monkeypatch.chdir(tmp_path)
    sp = build_reachability(fetch, SMALL, chunk_size=96, progress=False, chunks=[0])
    assert sp.extra["chunks_computed"] == 1 and sp.extra["from_cache"] is False and not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    "args,needle",
    [
        (["ik", "--robot", "fetch", "--pose", "1 2 3"], "--pose"),
        (["ik", "--robot", "fetch", "--pose", "1 2 3 a b c"], "--pose"),
        (["ik", "--robot", "no_such_robot", "--pose", "0 0 0 0 0 0"], "--robot"),
        (["ik", "--robot", "fetch", "--group", "nope", "--pose", "0 0 0 0 0 0"], "planning.group"),
        (["reachability", "info", "/nonexistent/x.npz"], "not found"),
        (["reachability", "query", "/nonexistent/x.npz", "--pose", "0 0 0 0 0 0"], "not found"),
        (["reachability", "build", "--robot", "fetch", "--grid", "nogrid", "--out", "/tmp/x.npz"], "--grid"),
        (["reachability", "build", "--robot", "fetch", "--workers", "0", "--out", "/tmp/x.npz"], "--workers"),
    ],
)
def test_cli_bad_input(args, needle):
    r = runner.invoke(app, args)
    assert r.exit_code == 2, r.output
    err = r.stderr.strip()
    assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in r.output


@pytest.mark.parametrize("cmd", [[], ["reachability"], ["reachability", "build"], ["reachability", "info"],
                                 ["reachability", "query"], ["ik"]])
def test_cli_help(cmd):
    r = runner.invoke(app, cmd + ["--help"])
    assert r.exit_code == 0 and "Usage" in r.output


def test_float32_storage_stays_within_limits(fetch):
    lo, hi = fetch.lower, fetch.upper
    q = np.where(np.isfinite(hi), hi, 1.0)[None].repeat(3, 0)
    q[1] = np.where(np.isfinite(lo), lo, -1.0)
    q32 = rmod.float32_within_limits(q, lo, hi)
    assert q32.dtype == np.float32 and fetch.within_limits(np.where(np.isfinite(lo), q32.astype(np.float64), 0.0), tol=0).all()
    assert np.abs(q32 - q).max() < 1e-6


# -- labels-only files, the robot's grid choice, the on-disk base SDF ------------------------------------------------
def test_labels_only_file_keeps_the_labels_and_drops_the_solutions(fetch, small_space, tmp_path):
    space, _ = small_space
    full, labels = space.save(tmp_path / "full.npz"), space.save(tmp_path / "labels.npz", labels_only=True)
    assert labels.stat().st_size < full.stat().st_size
    back = ReachabilitySpace.load(labels, robot=fetch, grid=SMALL)
    np.testing.assert_array_equal(back.mask, space.mask)
    assert space.has_solutions and not back.has_solutions and back.n_reachable == space.n_reachable > 0
    assert back.reason is None and back.info()["has_solutions"] is False
    flat = np.flatnonzero(space.mask.ravel())[:5]
    assert np.isnan(back.solution_of_cells(flat)).all() and not np.isnan(space.solution_of_cells(flat)).any()
    from reachgrasp.errors import ReachgraspError
    from reachgrasp.obstacles import Box
    from reachgrasp.reachability.scene_field import embed_scene_obstacles
    from reachgrasp.reachability.sdf import ReachabilitySDF

    base = ReachabilitySDF.from_space(back)
    with pytest.raises(ReachgraspError, match="joint") as e:  # the arm embedding needs the stored solutions
        embed_scene_obstacles(base, fetch, [Box((0.1, 0.1, 0.1))], "arm", back)
    assert e.value.field == "embedding"


def test_cli_build_labels_only(tmp_path, tiny_fetch):
    out = tmp_path / "tiny.npz"
    r = runner.invoke(app, ["reachability", "build", "--robot", str(tiny_fetch), "--grid", "tiny", "--out", str(out),
                            "--cache-dir", str(tmp_path / "c"), "--quiet", "--labels-only", "--json"])  # fmt: skip
    assert r.exit_code == 0, r.output
    sp = ReachabilitySpace.load(out)
    assert not sp.has_solutions and sp.grid.n_poses == 128


def test_space_path_follows_the_robots_default_grid(tiny_fetch):
    from reachgrasp.kinematics.robot import RobotConfig
    from reachgrasp.resources import Resources

    toml = tiny_fetch / "robot.toml"
    toml.write_text(toml.read_text().replace('[grids]\ndefault = "paper"', '[grids]\ndefault = "tiny"'))
    cfg = RobotConfig.load(str(toml))
    assert cfg.default_grid == "tiny"
    robot = type("R", (), {"config": cfg, "name": "fetch"})()
    assert Resources().space_path(robot) == Path(cfg.root) / "reachability" / "tiny.npz"
    shipped = RobotConfig.load("fetch")
    assert Resources().space_path(type("R", (), {"config": shipped})()).name == f"{shipped.default_grid}.npz"


def test_base_sdf_is_built_once_and_then_read_from_disk(fetch, small_space, tmp_path, monkeypatch):
    from reachgrasp.reachability.sdf import ReachabilitySDF
    from reachgrasp.resources import BASE_SDF_CACHE, base_sdf_from_disk

    space, _ = small_space
    path = space.save(tmp_path / "labels.npz", labels_only=True)
    monkeypatch.setenv("REACHGRASP_CACHE", str(tmp_path / "cache"))
    built = base_sdf_from_disk(path, lambda: ReachabilitySpace.load(path))
    files = list((tmp_path / "cache" / BASE_SDF_CACHE).glob("*.npz"))
    assert len(files) == 1

    def no_build(*a, **k):
        raise AssertionError("rebuilt although cached")

    monkeypatch.setattr(ReachabilitySDF, "from_space", no_build)
    again = base_sdf_from_disk(path, lambda: ReachabilitySpace.load(path))
    assert again.digest() == built.digest() and np.array_equal(again.values, built.values)
    assert again.robot_hash == fetch.hash
    monkeypatch.undo()
    monkeypatch.setenv("REACHGRASP_CACHE", str(tmp_path / "cache"))
    # A changed space misses the cache; caching disabled writes nothing.
    other = ReachabilitySpace(~space.mask, space.grid, space.solution_index[:0], space.solution_q[:0], space.robot_name,
                              space.robot_hash, space.joint_names, space.ik_settings).save(tmp_path / "other.npz")  # fmt: skip
    assert base_sdf_from_disk(other, lambda: ReachabilitySpace.load(other)).digest() != built.digest()
    assert len(list((tmp_path / "cache" / BASE_SDF_CACHE).glob("*.npz"))) == 2
    monkeypatch.setenv("REACHGRASP_CACHE", "")
    base_sdf_from_disk(other, lambda: ReachabilitySpace.load(other))
    assert len(list((tmp_path / "cache" / BASE_SDF_CACHE).glob("*.npz"))) == 2
