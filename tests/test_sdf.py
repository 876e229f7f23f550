"""Reachability SDF: sign and half-cell convention, exact EDT, fmm reference, lookup, embedding, persistence."""

from __future__ import annotations

import itertools
import math
import types
import warnings

import numpy as np
import pytest

from reachgrasp.reachability import sdf as S
from reachgrasp.reachability.grid import GridSpec
from reachgrasp.obstacles import Box, Sphere
from reachgrasp.rotations import pose6_to_matrix
from reachgrasp.reachability.sdf import ReachabilitySDF, classify, embed_obstacles, metric_steps, signed_distance_grid

PI = math.pi


def small_grid(nx=6, ny=5, nz=4, n_roll=2, n_pitch=4, n_yaw=6) -> GridSpec:
    """Position step 0.1 m; full-turn (periodic) angle axes."""
    return GridSpec(
        (0.0, -0.2, 0.0, -PI, -PI, -PI),
        (0.1 * nx, -0.2 + 0.1 * ny, 0.1 * nz, PI, PI, PI),
        (0.1, 0.1, 0.1, 2 * PI / n_roll, 2 * PI / n_pitch, 2 * PI / n_yaw),
    )


def brute_force(mask: np.ndarray, grid: GridSpec, a: np.ndarray) -> np.ndarray:
    """Reference: distance from each cell centre to the nearest opposite voxel, periodic minimum image."""
    idx = np.array(list(np.ndindex(mask.shape)))
    shape, per, flat = np.array(mask.shape), np.array(grid.periodic), mask.ravel()
    out = np.empty(len(idx))
    for i, p in enumerate(idx):
        d = np.abs(idx[flat != flat[i]] - p)
        d = np.where(per, np.minimum(d, shape - d), d)
        m = np.sqrt((((np.maximum(d - 0.5, 0.0)) * a) ** 2).sum(axis=1)).min()
        out[i] = m if flat[i] else -m
    return out.reshape(mask.shape)


@pytest.fixture(scope="module")
def grid() -> GridSpec:
    return small_grid()


@pytest.fixture(scope="module")
def blob(grid) -> np.ndarray:
    """A reachable blob: a ball in position times a band in pitch/yaw (wrapping through +-pi in yaw)."""
    P = grid.poses().reshape(grid.shape + (6,))
    c = np.array([0.25, 0.0, 0.15])
    ball = np.linalg.norm(P[..., :3] - c, axis=-1) < 0.2
    yaw_band = np.abs(((P[..., 5] - PI) + PI) % (2 * PI) - PI) < 1.2  # around yaw = pi == -pi
    return ball & yaw_band & (np.abs(P[..., 4]) < 2.0)


@pytest.fixture(scope="module")
def blob_sdf(grid, blob) -> ReachabilitySDF:
    return ReachabilitySDF.from_mask(blob, grid, res_lin=0.1, res_rot=PI / 4, r=2.0)


# -- generation ---------------------------------------------------------------------------------------------
def test_metric_steps_follow_the_paper_metric(grid):
    a = metric_steps(grid, res_lin=0.05, res_rot=PI / 8, r=4.0)
    np.testing.assert_allclose(a[:3], 0.1 / 0.05)
    np.testing.assert_allclose(a[3:], 2.0 * np.array(grid.steps[3:]) / (PI / 8))
    with pytest.raises(ValueError, match="res_lin"):
        metric_steps(grid, res_lin=0.0)


def test_half_space_is_exact_for_both_methods(grid):
    k = 3
    mask = np.zeros(grid.shape, bool)
    mask[:k] = True
    a = metric_steps(grid)
    i = np.arange(grid.shape[0])
    expect_x = np.where(i < k, (k - i - 0.5) * a[0], -(i - k + 0.5) * a[0])
    expect = np.broadcast_to(expect_x[:, None, None, None, None, None], grid.shape)
    np.testing.assert_allclose(signed_distance_grid(mask, grid, method="edt"), expect, atol=1e-12)
    np.testing.assert_allclose(signed_distance_grid(mask, grid, method="fmm"), expect, atol=1e-6)


def test_single_reachable_cell_matches_the_closed_form_with_periodic_angles(grid):
    mask = np.zeros(grid.shape, bool)
    c = (2, 2, 1, 0, 3, 5)  # pitch/yaw near the wrap
    mask[c] = True
    a = metric_steps(grid, res_lin=0.1, res_rot=PI / 4, r=3.0)
    v = signed_distance_grid(mask, grid, res_lin=0.1, res_rot=PI / 4, r=3.0)
    idx = np.indices(grid.shape).reshape(6, -1).T
    d = np.abs(idx - np.array(c))
    n = np.array(grid.shape)
    d = np.where(grid.periodic, np.minimum(d, n - d), d)
    expect = -np.sqrt(((np.maximum(d - 0.5, 0) * a) ** 2).sum(axis=1)).reshape(grid.shape)
    expect[c] = 0.5 * a.min()  # the one reachable cell: half a step to its nearest face
    np.testing.assert_allclose(v, expect, atol=1e-12)


def test_edt_numba_and_numpy_match_brute_force_on_a_random_mask():
    g = small_grid(4, 3, 3, 2, 4, 6)
    mask = np.random.default_rng(3).random(g.shape) < 0.3
    a = metric_steps(g, 0.1, PI / 4, 2.0)
    ref = brute_force(mask, g, a)
    np.testing.assert_allclose(S._edt_signed(mask, a, g.periodic, use_numba=False), ref, atol=1e-12)
    if S.HAVE_NUMBA:
        np.testing.assert_allclose(S._edt_signed(mask, a, g.periodic, use_numba=True), ref, atol=1e-12)


def test_fmm_agrees_with_edt_in_sign_and_roughly_in_size(grid, blob):
    e = signed_distance_grid(blob, grid, method="edt")
    f = signed_distance_grid(blob, grid, method="fmm")
    assert np.array_equal(e > 0, blob) and np.array_equal(f > 0, blob)
    # Next to the boundary both put zero half-way (|value| = half a step); further out first-order fast
    # marching over-estimates diagonal distances in 6-D, so only ask for the same ordering there.
    near = np.abs(e) <= 0.51
    assert near.any() and np.max(np.abs(f - e)[near]) < 0.3
    assert np.corrcoef(e.ravel(), f.ravel())[0, 1] > 0.9


def test_sign_convention_positive_inside_zero_half_way(blob_sdf, grid, blob):
    v = blob_sdf.values
    assert np.all(v[blob] > 0) and np.all(v[~blob] < 0)
    # An axis-neighbour pair across the boundary: +-half a step, so the midpoint reads zero.
    i = np.argwhere(blob[:-1] & ~blob[1:])[0]
    j = i.copy()
    j[0] += 1
    a = blob_sdf.metric_steps
    assert v[tuple(i)] == pytest.approx(0.5 * a[0], abs=1e-6)
    assert v[tuple(j)] == pytest.approx(-0.5 * a[0], abs=1e-6)
    mid = 0.5 * (grid.poses(np.ravel_multi_index(i, grid.shape)) + grid.poses(np.ravel_multi_index(j, grid.shape)))
    assert blob_sdf.query(mid)[0] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("fill", [False, True])
def test_degenerate_masks_warn_and_give_a_constant(grid, fill):
    mask = np.full(grid.shape, fill)
    with pytest.warns(UserWarning, match="degenerate"):
        sdf = ReachabilitySDF.from_mask(mask, grid)
    v = sdf.values
    assert np.all(v == v.flat[0]) and (v.flat[0] > 0) == fill and np.isfinite(v.flat[0])
    inside = grid.poses([0, 17, 123])
    np.testing.assert_allclose(sdf.query(inside), v.flat[0], rtol=1e-6)
    out = inside.copy()
    out[:, 2] = -1.0  # below the grid box
    assert np.all(sdf.query(out) < 0)


def test_bad_masks_and_params_are_rejected(grid):
    with pytest.raises(ValueError, match="shape"):
        ReachabilitySDF.from_mask(np.zeros((2, 2), bool), grid)
    with pytest.raises(ValueError, match="boolean"):
        ReachabilitySDF.from_mask(np.zeros(grid.shape), grid)
    with pytest.raises(ValueError, match="method"):
        ReachabilitySDF.from_mask(np.zeros(grid.shape, bool), grid, method="magic")


# -- lookup -------------------------------------------------------------------------------------------------
def test_interpolation_is_exact_at_grid_nodes(blob_sdf, grid):
    got = blob_sdf.query(grid.poses())
    np.testing.assert_allclose(got, blob_sdf.values.ravel().astype(np.float64), rtol=0, atol=1e-12)


def test_query_accepts_4x4_and_quaternion_poses(blob_sdf, grid):
    p = grid.poses(np.arange(0, grid.n_poses, 97))
    p = p[np.abs(p[:, 4]) < PI / 2 - 1e-6]  # keep the canonical-RPY branch so 4x4 round trips to the same cell
    T = pose6_to_matrix(p)
    np.testing.assert_allclose(blob_sdf.query(T), blob_sdf.query(p), atol=1e-9)


def test_angles_wrap_at_lookup(blob_sdf):
    rng = np.random.default_rng(0)
    p = np.column_stack([rng.uniform(0.05, 0.45, 50), rng.uniform(-0.15, 0.15, 50), rng.uniform(0.05, 0.25, 50),
                         rng.uniform(-PI, PI, (50, 3))])
    shifted = p.copy()
    shifted[:, 3:] += 2 * PI * np.array([1, -1, 3])
    np.testing.assert_allclose(blob_sdf.query(shifted), blob_sdf.query(p), atol=1e-9)
    eps = 1e-7
    a, b = p.copy(), p.copy()
    a[:, 5], b[:, 5] = PI - eps, -PI + eps
    np.testing.assert_allclose(blob_sdf.query(a), blob_sdf.query(b), atol=1e-5)
    a[:, 5], b[:, 5] = PI, -PI
    np.testing.assert_array_equal(blob_sdf.query(a), blob_sdf.query(b))


def test_outside_the_grid_is_negative_and_decreasing(grid):
    mask = np.ones(grid.shape, bool)
    mask[0, 0, 0, 0, 0, 0] = False  # nearly everything reachable, including the boundary cells
    sdf = ReachabilitySDF.from_mask(mask, grid)
    base = np.array([0.3, 0.0, 0.2, 0.1, 0.2, 0.3])
    for axis, edge, direction in [(0, grid.maxs[0] - grid.steps[0], 1), (1, grid.mins[1], -1), (2, grid.mins[2], -1)]:
        dists = np.array([1e-6, 0.01, 0.1, 0.5, 2.0])
        q = np.repeat(base[None], len(dists), 0)
        q[:, axis] = edge + direction * dists
        v = sdf.query(q)
        assert np.all(v < 0), (axis, v)
        assert np.all(np.diff(v) < 0)
        # beyond the box the value drops by the metric distance
        np.testing.assert_allclose(np.diff(v), -np.diff(dists) / sdf.params.res_lin, rtol=1e-9)


def test_outside_continues_the_negative_field(blob_sdf, grid):
    q = grid.poses([0])  # corner cell, unreachable
    v0 = blob_sdf.query(q)[0]
    assert v0 < 0
    q2 = q.copy()
    q2[0, 0] -= 0.05
    assert blob_sdf.query(q2)[0] == pytest.approx(v0 - 0.05 / blob_sdf.params.res_lin, abs=1e-9)


def test_gradient_matches_finite_differences(blob_sdf):
    rng = np.random.default_rng(1)
    n = 40
    p = np.column_stack([rng.uniform(-0.08, 0.6, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-0.1, 0.4, n),
                         rng.uniform(-PI, PI, (n, 3))])
    v, g = blob_sdf.query(p, return_gradient=True)
    np.testing.assert_allclose(v, blob_sdf.query(p))
    h = 1e-6
    for ax in range(6):
        e = np.zeros(6)
        e[ax] = h
        fd = (blob_sdf.query(p + e) - blob_sdf.query(p - e)) / (2 * h)
        np.testing.assert_allclose(g[:, ax], fd, atol=1e-4, rtol=1e-4)


@pytest.mark.skipif(not S.HAVE_NUMBA, reason="numba not installed")
def test_numba_and_numpy_lookup_agree(blob_sdf):
    rng = np.random.default_rng(2)
    p = rng.uniform([-0.3, -0.6, -0.3, -7, -7, -7], [1.0, 0.6, 0.7, 7, 7, 7], (3000, 6))
    v1, g1 = blob_sdf.query(p, True, backend="numba")
    v2, g2 = blob_sdf.query(p, True, backend="numpy")
    np.testing.assert_allclose(v1, v2, atol=1e-12)
    np.testing.assert_allclose(g1, g2, atol=1e-10)


@pytest.mark.skipif(not S.HAVE_NUMBA, reason="numba not installed")
def test_cell_ordered_batch_lookup_gives_the_same_values(blob_sdf, monkeypatch):
    # Large batches on large fields are evaluated in (x, y, z)-cell order; force that path on the small field.
    rng = np.random.default_rng(3)
    p = rng.uniform([-0.3, -0.6, -0.3, -7, -7, -7], [1.0, 0.6, 0.7, 7, 7, 7], (5000, 6))
    v0, g0 = blob_sdf.query(p, True, backend="numba")
    monkeypatch.setattr(S, "SORT_MIN_QUERIES", 1)
    monkeypatch.setattr(S, "SORT_MIN_FIELD_BYTES", 0)
    order = S._xyz_bucket_order(p, np.asarray(blob_sdf.grid.mins), np.asarray(blob_sdf.grid.steps), np.asarray(blob_sdf.grid.shape, dtype=np.int64))
    assert sorted(order) == list(range(len(p))) and not np.array_equal(order, np.arange(len(p)))
    v1, g1 = blob_sdf.query(p, True, backend="numba")
    np.testing.assert_array_equal(v1, v0)
    np.testing.assert_array_equal(g1, g0)


def test_query_rejects_bad_poses(blob_sdf):
    with pytest.raises(ValueError):
        blob_sdf.query(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="non-finite"):
        blob_sdf.query(np.full((1, 6), np.nan))


def test_classify(blob_sdf, grid, blob):
    assert np.array_equal(classify(blob_sdf, grid.poses()), blob.ravel())


# -- persistence / construction -------------------------------------------------------------------------------
def test_save_load_round_trip(tmp_path, blob_sdf):
    path = blob_sdf.save(tmp_path / "f.npz")
    back = ReachabilitySDF.load(path)
    np.testing.assert_array_equal(back.values, blob_sdf.values)
    np.testing.assert_array_equal(back.mask, blob_sdf.mask)
    assert back.grid == blob_sdf.grid and back.params == blob_sdf.params
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError):
        ReachabilitySDF.load(tmp_path / "junk.npz")
    with pytest.raises(ValueError, match="not found"):
        ReachabilitySDF.load(tmp_path / "missing.npz")


def test_from_space_uses_mask_and_grid(grid, blob):
    space = types.SimpleNamespace(mask=blob, grid=grid, joint_solutions=None)
    a = ReachabilitySDF.from_space(space, method="edt")
    np.testing.assert_array_equal(a.values, ReachabilitySDF.from_mask(blob, grid).values)
    with pytest.raises(ValueError, match="mask"):
        ReachabilitySDF.from_space(object())


# -- obstacles ------------------------------------------------------------------------------------------------
def test_paper_embedding_removes_exactly_the_cells_inside_the_box(grid, blob):
    box = Box((0.2, 0.25, 0.12), pose6_to_matrix([0.3, 0.0, 0.2, 0, 0, 0.4]))
    new = embed_obstacles(blob, grid, [box], hand_radius=0.03)
    pos = grid.poses()[:, :3]
    inside = box.contains(pos, inflate=0.03).reshape(grid.shape)
    assert inside.any() and (blob & ~inside).any()
    np.testing.assert_array_equal(new, blob & ~inside)
    assert blob.sum() > new.sum()  # input not modified, something removed
    sdf2 = ReachabilitySDF.from_mask(blob, grid).with_obstacles([box], hand_radius=0.03)
    np.testing.assert_array_equal(sdf2.mask, new)
    assert np.all(sdf2.values[inside] < 0)


def test_hand_embedding_with_coal_geometry(grid):
    coal = pytest.importorskip("coal")
    mask = np.ones(grid.shape, bool)
    wall = Box((0.05, 1.0, 1.0), pose6_to_matrix([0.3, 0, 0.2, 0, 0, 0]))
    finger = [(coal.Box(0.14, 0.02, 0.02), pose6_to_matrix([0.07, 0, 0, 0, 0, 0]))]  # sticks out along ee +x
    new = embed_obstacles(mask, grid, [wall], mode="hand", hand_geometry=finger)
    P = grid.poses().reshape(grid.shape + (6,))
    x = P[..., 0]
    # A hand at x=0.2 pointing +x (roll/pitch/yaw 0) reaches 0.34 > wall face at 0.275: blocked;
    # pointing -x (yaw = pi) it stays free. Far away (x = 0.0) nothing is blocked.
    i_x = int(round(0.2 / 0.1))
    iy, iz = 2, 2
    assert not new[i_x, iy, iz, 1, 2, 3]  # roll 0, pitch 0, yaw 0
    assert new[i_x, iy, iz, 1, 2, 0]  # yaw = -pi
    assert np.all(new[x < 0.05])
    assert not np.all(new)


def test_arm_embedding_calls_back_with_reachable_cells_only(grid, blob):
    seen = []

    def arm_collides(idx):
        seen.append(idx.copy())
        return grid.poses(idx)[:, 5] > 0  # pretend positive yaw collides

    obs = [Sphere(0.1, pose6_to_matrix([0.25, 0, 0.15, 0, 0, 0]))]
    new = embed_obstacles(blob, grid, obs, mode="arm", arm_collides=arm_collides, reach=0.05)
    called = np.concatenate(seen)
    assert np.all(blob.ravel()[called])
    near = obs[0].contains(grid.poses(called)[:, :3], inflate=0.05)
    assert np.all(near)
    expect = blob.ravel().copy()
    expect[called[grid.poses(called)[:, 5] > 0]] = False
    np.testing.assert_array_equal(new.ravel(), expect)
    with pytest.raises(ValueError, match="arm_collides"):
        embed_obstacles(blob, grid, obs, mode="arm")
    with pytest.raises(ValueError, match="mode"):
        embed_obstacles(blob, grid, obs, mode="legs")


def test_embedding_without_obstacles_is_a_copy(grid, blob):
    new = embed_obstacles(blob, grid, [], 0.1)
    assert new is not blob and np.array_equal(new, blob)


def test_without_numba_the_numpy_routes_warn_and_agree(grid, blob, blob_sdf, monkeypatch):
    monkeypatch.setattr(S, "HAVE_NUMBA", False)
    monkeypatch.setattr(S, "_warned_no_numba", False)
    with pytest.warns(UserWarning, match="numba"):
        sdf = ReachabilitySDF.from_mask(blob, grid, res_lin=0.1, res_rot=PI / 4, r=2.0)
    np.testing.assert_allclose(sdf.values, blob_sdf.values, atol=1e-6)
    p = grid.poses([1, 50, 700])
    np.testing.assert_allclose(sdf.query(p), blob_sdf.query(p), atol=1e-9)


def test_module_imports_without_numba():
    import subprocess
    import sys

    code = "import sys; sys.modules['numba'] = None; import reachgrasp.reachability.sdf as s; assert not s.HAVE_NUMBA"
    subprocess.run([sys.executable, "-c", code], check=True)


# -- plotting and CLI -----------------------------------------------------------------------------------------
def test_plot_cross_sections_writes_a_png(tmp_path, grid, blob, blob_sdf):
    from reachgrasp.reachability.plotting import orientation_indices, plot_cross_sections

    out = plot_cross_sections(blob, grid, blob_sdf, 0.15, [(1, 2, 0), (0.0, 0.0, PI / 2)], tmp_path / "x.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert orientation_indices(grid, (0.0, 0.0, PI - 0.01)) == [(1, 2, 0)]  # nearest, wrapping to -pi
    with pytest.raises(ValueError, match="out of range"):
        orientation_indices(grid, (0, 0, 99))


@pytest.fixture
def fake_space_module(monkeypatch, grid, blob):
    """Stand-in for reachgrasp.reachability.space (written elsewhere): ReachabilitySpace.load(path) -> .mask, .grid."""
    import json as _json
    import sys

    class ReachabilitySpace:
        def __init__(self, mask, g):
            self.mask, self.grid, self.joint_solutions = mask, g, None

        @classmethod
        def load(cls, path):
            z = np.load(path)
            return cls(z["mask"], GridSpec.from_dict(_json.loads(str(z["grid"]))))

    mod = types.ModuleType("reachgrasp.reachability.space")
    mod.ReachabilitySpace = ReachabilitySpace
    monkeypatch.setitem(sys.modules, "reachgrasp.reachability.space", mod)
    return lambda path: np.savez(path, mask=blob, grid=_json.dumps(grid.to_dict()))


def test_cli_build_info_plot(tmp_path, fake_space_module, blob):
    import json as _json

    from typer.testing import CliRunner

    from reachgrasp.cli import app

    fake_space_module(tmp_path / "space.npz")
    scene = tmp_path / "scene.toml"
    scene.write_text('[[obstacles]]\ntype = "sphere"\nradius = 0.1\npose = [0.25, 0, 0.15, 0, 0, 0]\n')
    run = CliRunner().invoke
    r = run(app, ["sdf", "build", str(tmp_path / "space.npz"), "-o", str(tmp_path / "f.npz"), "--res-rot", "pi/4",
                  "--r", "2", "--obstacles", str(scene), "--json"])
    assert r.exit_code == 0, r.output
    out = _json.loads(r.output.strip().splitlines()[-1])
    assert out["cells_blocked_by_obstacles"] > 0 and out["reachable_cells"] == blob.sum() - out["cells_blocked_by_obstacles"]
    r = run(app, ["sdf", "info", str(tmp_path / "f.npz"), "--json"])
    assert r.exit_code == 0 and _json.loads(r.output)["params"]["r"] == 2.0
    r = run(app, ["sdf", "plot", str(tmp_path / "f.npz"), "-o", str(tmp_path / "p.png"), "--z", "0.1", "--rpy", "0,0,pi/2"])
    assert r.exit_code == 0 and (tmp_path / "p.png").is_file()


@pytest.mark.parametrize(
    "args",
    [
        ["sdf", "info", "missing.npz"],
        ["sdf", "build", "missing.npz", "-o", "x.npz"],
        ["sdf", "build", "SPACE", "-o", "x.npz", "--res-lin", "-1"],
        ["sdf", "build", "SPACE", "-o", "x.npz", "--method", "magic"],
        ["sdf", "build", "SPACE", "-o", "x.npz", "--obstacles", "missing.toml"],
    ],
)
def test_cli_bad_input_exits_2_without_traceback(tmp_path, fake_space_module, args):
    from typer.testing import CliRunner

    from reachgrasp.cli import app

    fake_space_module(tmp_path / "space.npz")
    args = [str(tmp_path / "space.npz") if a == "SPACE" else a for a in args]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert r.exception is None or isinstance(r.exception, SystemExit)


def test_single_transform_kernel_matches_batched_query(blob_sdf, grid):
    """The planner's in-loop kernel reads the same field as ReachabilitySDF.query (inside, outside, wrapped)."""
    pytest.importorskip("numba")
    rng = np.random.default_rng(3)
    lo, hi = np.asarray(grid.mins), np.asarray(grid.maxs)
    poses = rng.uniform(lo - [0.2, 0.2, 0.2, 0, 0, 0], hi + [0.2, 0.2, 0.2, 0, 0, 0], size=(300, 6))
    T = pose6_to_matrix(poses)
    g = blob_sdf.grid
    args = (
        np.ascontiguousarray(blob_sdf.values).reshape(-1),
        np.asarray(g.shape, dtype=np.int64),
        np.asarray(g.mins, dtype=np.float64),
        np.asarray(g.steps, dtype=np.float64),
        np.asarray(blob_sdf.metric_steps, dtype=np.float64),
        np.asarray(g.periodic, dtype=np.bool_),
    )
    one = np.array([S.sdf_value_at_transform(*args, np.ascontiguousarray(t)) for t in T])
    np.testing.assert_allclose(one, blob_sdf.query(T), atol=1e-5)
