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
    with pytest.raises(ValueError, match="N x 6"):
        blob_sdf.query(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="N x 6"):
        blob_sdf.query(np.zeros((2, 3, 3)))


BAD = [np.nan, np.inf, -np.inf]


def _with_bad_rows(grid, n=40, seed=5):
    """Random poses in and around the grid, every third row with one NaN/inf entry; returns (poses, bad rows)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(grid.mins), np.asarray(grid.maxs)
    p = rng.uniform(lo - 0.3, hi + 0.3, (n, 6))
    bad = np.zeros(n, bool)
    for i in range(0, n, 3):
        p[i, i % 6] = BAD[i % 3]
        bad[i] = True
    return p, bad


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_non_finite_poses_read_minus_inf(blob_sdf, grid, backend, monkeypatch):
    if backend == "numba":
        pytest.importorskip("numba")
    p, bad = _with_bad_rows(grid)
    ref, gref = blob_sdf.query(p[~bad], return_gradient=True, backend=backend)
    for sort in (False, True):  # the cell-order route too (NaN/inf keys must stay inside the bucket table)
        if sort:
            if backend == "numpy":
                continue
            monkeypatch.setattr(S, "SORT_MIN_QUERIES", 1)
            monkeypatch.setattr(S, "SORT_MIN_FIELD_BYTES", 0)
        v, g = blob_sdf.query(p, return_gradient=True, backend=backend)
        assert np.all(v[bad] == -np.inf) and np.all(g[bad] == 0.0)
        np.testing.assert_array_equal(v[~bad], ref)
        np.testing.assert_array_equal(g[~bad], gref)
        np.testing.assert_array_equal(blob_sdf.query(p, backend=backend), v)
    # 4x4 and quaternion inputs: a non-finite entry anywhere in the row (rotation included) gives -inf
    T = pose6_to_matrix(np.nan_to_num(p, posinf=0.0, neginf=0.0, nan=0.0))
    T[bad, 0, 0] = np.inf
    vT = blob_sdf.query(T, backend=backend)
    assert np.all(vT[bad] == -np.inf) and np.all(np.isfinite(vT[~bad]))
    q7 = np.tile([0.3, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0], (3, 1))
    q7[1, 4] = np.nan
    v7 = blob_sdf.query(q7, backend=backend)
    assert v7[1] == -np.inf and v7[0] == v7[2] == blob_sdf.query(q7[:1], backend=backend)[0]


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_huge_finite_poses_stay_in_range(blob_sdf, grid, backend):
    """Angles of 1e300 rad wrap to some valid cell; positions far outside decay to -inf, never read out of bounds."""
    if backend == "numba":
        pytest.importorskip("numba")
    p = np.tile([0.25, 0.0, 0.15, 0.1, 0.2, 0.3], (8, 1))
    p[0, 3:] = 1e300
    p[1, 3:] = -1e300
    p[2, 5] = 1e17
    p[3, 0] = 1e300
    p[4, :3] = -1e300
    p[5, 5] = -5e-324  # subnormal angle offsets
    p[6, 4] = np.nextafter(-PI, 0.0)
    p[7, 2] = 1e-300
    v = blob_sdf.query(p, backend=backend)
    lo, hi = blob_sdf.values.min(), blob_sdf.values.max()
    assert np.all((v[[0, 1, 2, 5, 6, 7]] >= lo - 1e-6) & (v[[0, 1, 2, 5, 6, 7]] <= hi + 1e-6))
    assert v[3] == -np.inf and v[4] == -np.inf  # d_box overflows: the limit of the outside rule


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
    assert a.robot_name is None and a.robot_hash is None
    with pytest.raises(ValueError, match="mask"):
        ReachabilitySDF.from_space(object())


def test_from_space_records_the_robot_of_the_space(grid, blob):
    space = types.SimpleNamespace(mask=blob, grid=grid, robot_name="fetch", robot_hash="0123456789abcdef")
    a = ReachabilitySDF.from_space(space)
    assert (a.robot_name, a.robot_hash) == ("fetch", "0123456789abcdef")
    b = a.with_obstacles([Sphere(0.1, pose6_to_matrix([0.25, 0, 0.15, 0, 0, 0]))])
    assert (b.robot_name, b.robot_hash) == ("fetch", "0123456789abcdef")
    assert a.info()["robot_name"] == "fetch" and a.info()["robot_hash"] == "0123456789abcdef"


def test_shipped_space_gives_an_sdf_keyed_on_the_robot_hash():
    """ReachabilitySpace stores the robot hash; Robot.hash (and its alias space.robot_hash) is that same hash."""
    from pathlib import Path

    from reachgrasp.kinematics.robot import Robot
    from reachgrasp.reachability.space import ReachabilitySpace, robot_hash

    robot = Robot.load("fetch")
    path = Path(robot.config.root) / "reachability" / "paper.npz"
    sdf = ReachabilitySDF.from_space(ReachabilitySpace.load(path))
    assert sdf.robot_name == "fetch" and sdf.robot_hash == robot.hash == robot_hash(robot)
    assert ReachabilitySDF.from_bytes(sdf.to_bytes(), robot=robot).robot_hash == robot.hash


FETCH = types.SimpleNamespace(name="fetch", hash="0123456789abcdef")
OTHER_HASH = types.SimpleNamespace(name="fetch", hash="fedcba9876543210")
OTHER_NAME = types.SimpleNamespace(name="ur5", hash="0123456789abcdef")


@pytest.fixture(scope="module")
def fetch_sdf(grid, blob) -> ReachabilitySDF:
    return ReachabilitySDF.from_mask(blob, grid, res_lin=0.1, res_rot=PI / 4, r=2.0, robot_name=FETCH.name,
                                     robot_hash=FETCH.hash)


def _same_field(a: ReachabilitySDF, b: ReachabilitySDF) -> None:
    """Bit-identical values and mask, same grid, parameters and robot."""
    assert a.values.dtype == b.values.dtype
    assert a.values.tobytes() == b.values.tobytes()
    np.testing.assert_array_equal(a.mask, b.mask)
    assert a.grid == b.grid and a.params == b.params
    assert (a.robot_name, a.robot_hash) == (b.robot_name, b.robot_hash)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_bytes_round_trip_is_bit_identical(grid, blob, fetch_sdf, dtype):
    sdf = fetch_sdf if dtype is np.float32 else ReachabilitySDF(
        fetch_sdf.values, grid, blob, fetch_sdf.params, np.float64, robot_name="fetch", robot_hash=FETCH.hash)
    data = sdf.to_bytes()
    assert isinstance(data, bytes) and data.startswith(S.BYTES_MAGIC) and b"pickle" not in data
    for back in (ReachabilitySDF.from_bytes(data), ReachabilitySDF.from_bytes(bytearray(data), robot=FETCH),
                 ReachabilitySDF.from_bytes(memoryview(data))):
        _same_field(back, sdf)
        assert back.digest() == sdf.digest()
    unknown = ReachabilitySDF(sdf.values, grid, blob, sdf.params, dtype)
    back = ReachabilitySDF.from_bytes(unknown.to_bytes(), robot=FETCH)  # robot unknown: loads, not checked
    _same_field(back, unknown)
    assert back.robot_name is None and back.robot_hash is None


def _header(data: bytes) -> tuple[dict, bytes]:
    import json
    import struct

    n0 = len(S.BYTES_MAGIC) + 4
    (hlen,) = struct.unpack("<I", data[len(S.BYTES_MAGIC) : n0])
    return json.loads(data[n0 : n0 + hlen]), data[n0 + hlen :]


def _pack(header: dict, payload: bytes) -> bytes:
    import json
    import struct

    hb = json.dumps(header).encode()
    return S.BYTES_MAGIC + struct.pack("<I", len(hb)) + hb + payload


def test_from_bytes_refuses_bad_blobs(fetch_sdf):
    from reachgrasp.errors import ReachgraspError

    data = fetch_sdf.to_bytes()
    header, payload = _header(data)
    flipped = bytearray(data)
    flipped[-10] ^= 0x01
    v2 = dict(header, version=2)
    cases = {
        "digest": bytes(flipped),
        "digest ": data[:-1],  # truncated payload
        "bad magic": b"PK\x03\x04" + data[4:],
        "format version 2": _pack(v2, payload),
        "corrupt SDF blob header": data[: len(S.BYTES_MAGIC) + 4] + b"x" + data[len(S.BYTES_MAGIC) + 5 :],
        "truncated": data[: len(S.BYTES_MAGIC) + 10],
        "expected bytes": "a string",
    }
    for what, blob in cases.items():
        with pytest.raises(ReachgraspError, match=what.strip()) as e:
            ReachabilitySDF.from_bytes(blob)  # type: ignore[arg-type]
        assert e.value.field == "sdf"
    # a header that lies about the grid is caught even with a matching digest
    lie = dict(header, shape=[1, 2, 3, 4, 5, 6])
    with pytest.raises(ReachgraspError, match="shape"):
        ReachabilitySDF.from_bytes(_pack(lie, payload))


def test_from_bytes_and_load_refuse_another_robot(tmp_path, fetch_sdf):
    from reachgrasp.errors import ReachgraspError

    data = fetch_sdf.to_bytes()
    path = fetch_sdf.save(tmp_path / "f.npz")
    for robot in (OTHER_HASH, OTHER_NAME):
        with pytest.raises(ReachgraspError, match="built for robot 'fetch'") as e:
            ReachabilitySDF.from_bytes(data, robot=robot)
        assert e.value.field == "sdf"
        with pytest.raises(ReachgraspError, match="built for robot 'fetch'"):
            ReachabilitySDF.load(path, robot=robot)
    _same_field(ReachabilitySDF.load(path, robot=FETCH), fetch_sdf)
    _same_field(ReachabilitySDF.from_bytes(data, robot=FETCH), fetch_sdf)


def test_load_reads_files_written_before_the_robot_was_recorded(tmp_path, fetch_sdf):
    import json

    meta = {"format": "reachgrasp.reachability.sdf/1", "grid": fetch_sdf.grid.to_dict(), "params": fetch_sdf.params.to_dict()}
    np.savez_compressed(tmp_path / "old.npz", values=fetch_sdf.values, mask_bits=np.packbits(fetch_sdf.mask.ravel()),
                        meta=np.array(json.dumps(meta)))
    old = ReachabilitySDF.load(tmp_path / "old.npz", robot=OTHER_NAME)  # robot unknown: not checked
    assert old.robot_name is None and old.robot_hash is None
    assert old.values.tobytes() == fetch_sdf.values.tobytes() and old.digest() == fetch_sdf.digest()


def test_digest_covers_grid_params_and_mask_only(grid, blob, fetch_sdf):
    d = fetch_sdf.digest()
    assert len(d) == 64 and int(d, 16) >= 0
    same = ReachabilitySDF(fetch_sdf.values, grid, blob.copy(), fetch_sdf.params, np.float64)  # dtype/robot differ
    assert same.digest() == d
    flipped = blob.copy()
    flipped.flat[123] = not flipped.flat[123]
    assert ReachabilitySDF(fetch_sdf.values, grid, flipped, fetch_sdf.params).digest() != d
    other_r = S.SDFParams(fetch_sdf.params.res_lin, fetch_sdf.params.res_rot, 1.0, "edt", 1)
    assert ReachabilitySDF(fetch_sdf.values, grid, blob, other_r).digest() != d
    g2 = small_grid(nx=6, ny=5, nz=4, n_roll=2, n_pitch=4, n_yaw=6)
    assert g2 == grid and ReachabilitySDF(fetch_sdf.values, g2, blob, fetch_sdf.params).digest() == d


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


def test_hand_embedding_keeps_a_cell_whose_hand_clears_the_obstacle_within_it(grid):
    """A fingertip grazing a wall at the cell's centre (5 mm deep) clears it a quarter step back: the cell stays
    reachable; a cell whose hand crosses the wall at every sample is blocked, as is every cell without the rule."""
    coal = pytest.importorskip("coal")
    from reachgrasp.reachability.embedding import cell_offsets

    mask = np.ones(grid.shape, bool)
    wall = Box((0.05, 1.0, 1.0), pose6_to_matrix([0.36, 0, 0.2, 0, 0, 0]))  # faces at x = 0.335 and 0.385
    finger = [(coal.Box(0.14, 0.02, 0.02), pose6_to_matrix([0.07, 0, 0, 0, 0, 0]))]  # ee x in [0, 0.14]
    within = embed_obstacles(mask, grid, [wall], mode="hand", hand_geometry=finger, within_cell=True)
    centre = embed_obstacles(mask, grid, [wall], mode="hand", hand_geometry=finger)
    i_x, iy, iz = int(round(0.2 / 0.1)), 2, 2
    assert not centre[i_x, iy, iz, 1, 2, 3]  # yaw 0 at x = 0.2: the tip reaches 0.34 > 0.335
    assert within[i_x, iy, iz, 1, 2, 3]  # at x = 0.175 it reaches 0.315: clear
    assert not within[i_x + 1, iy, iz, 1, 2, 3] and not centre[i_x + 1, iy, iz, 1, 2, 3]  # x = 0.3: through it
    assert np.all(within >= centre)  # the rule only ever keeps more cells
    off = cell_offsets(grid)
    assert off.shape == (13, 6) and not off[0].any()
    np.testing.assert_allclose(np.abs(off[1:]).sum(axis=0), 0.5 * np.asarray(grid.steps))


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
    # non-finite transforms read -inf (translation or rotation entry), huge ones stay in range
    for r, c, x in [(0, 3, np.nan), (1, 3, np.inf), (2, 3, -np.inf), (0, 0, np.nan), (2, 1, np.inf), (1, 0, -np.inf)]:
        Tb = T[0].copy()
        Tb[r, c] = x
        assert S.sdf_value_at_transform(*args, Tb) == -np.inf
        assert blob_sdf.query(Tb[None])[0] == -np.inf
    Tf = T[0].copy()
    Tf[0, 3] = 1e300
    assert S.sdf_value_at_transform(*args, Tf) == -np.inf


def test_scene_refuses_an_sdf_file_of_another_robot(tmp_path, fetch_sdf):
    from pathlib import Path

    from reachgrasp.kinematics.robot import Robot
    from reachgrasp.scene import Scene, SceneError

    mug = Path(__file__).resolve().parents[1] / "objects" / "025_mug" / "mesh.obj"
    fetch = Robot.load("fetch")
    ours = ReachabilitySDF(fetch_sdf.values, fetch_sdf.grid, fetch_sdf.mask, fetch_sdf.params,
                           robot_name="fetch", robot_hash=fetch.hash)
    ours.save(tmp_path / "ours.npz")
    fetch_sdf.save(tmp_path / "theirs.npz")  # "fetch" with another hash: other robot files
    scene = {"robot": "fetch", "object": {"mesh": str(mug), "pose": [0.3, 0, 0.2, 0, 0, 0, 1]}}  # inside the small grid
    assert Scene.from_dict(scene, sdf=tmp_path / "ours.npz").sdf.robot_hash == fetch.hash
    with pytest.raises(SceneError, match="built for robot") as e:
        Scene.from_dict(scene, sdf=tmp_path / "theirs.npz")
    assert e.value.field == "sdf"


def test_split_modules_are_re_exported_from_sdf():
    """sdf.py keeps exporting what moved to _sdf_kernels.py and embedding.py (same objects)."""
    from reachgrasp.reachability import _sdf_kernels as K
    from reachgrasp.reachability import embedding as E

    for name in ("embed_obstacles", "obstacle_cells"):
        assert getattr(S, name) is getattr(E, name)
    for name in ("HAVE_NUMBA", "_edt_signed", "_query_numpy") + (
        ("sdf_value_at_transform", "_query_numba", "_xyz_bucket_order") if K.HAVE_NUMBA else ()
    ):
        assert getattr(S, name) is getattr(K, name)
    import reachgrasp.reachability as R

    assert R.embed_obstacles is E.embed_obstacles and R.ReachabilitySDF is ReachabilitySDF


# -- the hand's point model and the embedding fallback ------------------------------------------------------------
@pytest.fixture(scope="module")
def fetch_robot():
    from reachgrasp.resources import load_robot

    return load_robot("fetch")


def test_point_hand_never_misses_a_contact_coal_finds(fetch_robot):
    pytest.importorskip("coal")
    from reachgrasp.reachability.embedding import _coal_hand_collides, _grid_rotations
    from reachgrasp.reachability.hand_sweep import hand_points_from_geometry, posed_hand_hits
    from reachgrasp.obstacles import Cylinder
    from reachgrasp.reachability.scene_field import hand_geometry_ee

    hg = hand_geometry_ee(fetch_robot)
    hp = hand_points_from_geometry(hg)
    obs = [Box((0.06, 0.3, 0.2), pose6_to_matrix([0.3, 0.0, 0.1, 0, 0, 0.3])),
           Cylinder(0.04, 0.12, pose6_to_matrix([0.0, 0.25, 0.0, 0.4, 0, 0])), Sphere(0.05, pose6_to_matrix([0, -0.2, 0.1, 0, 0, 0]))]
    rng = np.random.default_rng(0)
    pos = rng.uniform([-0.2, -0.4, -0.2], [0.5, 0.4, 0.3], size=(400, 3))
    g = GridSpec((0, 0, 0, -math.pi, -math.pi, -math.pi), (1, 1, 1, math.pi, math.pi, math.pi), (1, 1, 1, math.pi, math.pi / 4, math.pi / 4))
    rots = _grid_rotations(g)
    cp, co = np.arange(400), rng.integers(0, len(rots), 400)
    fast = posed_hand_hits(hp, pos, rots, cp, co, obs)
    T = np.tile(np.eye(4), (400, 1, 1))
    T[:, :3, :3], T[:, :3, 3] = rots[co], pos
    exact = _coal_hand_collides(hg, obs)(T)
    assert exact.sum() > 20 and (~exact).sum() > 20  # both outcomes exercised
    assert np.all(fast[exact])  # conservative: every real contact is found
    assert (fast & ~exact).sum() <= 0.1 * exact.sum()  # and only a margin's worth more


def _border_scene():
    """A reachable region ending at x = 0.8 m, a target just beyond it at x = 0.95 m and a thin box standing 17 cm in
    front of the target on the robot's side, covering every reachable position near the target once grown by the
    Fetch hand radius (0.10 m); above the box the hand still reaches over it."""
    g = GridSpec((0.5, -0.3, 0.6, -math.pi, -math.pi, -math.pi), (1.2, 0.3, 1.3, math.pi, math.pi, math.pi),
                 (0.1, 0.1, 0.1, math.pi, math.pi / 4, math.pi / 4))  # fmt: skip
    x = g.poses()[:, 0].reshape(g.shape)
    mask = x <= 0.8 + 1e-9
    box = Box((0.06, 0.3, 0.3), pose6_to_matrix([0.78, 0.0, 0.85, 0, 0, 0]))
    return ReachabilitySDF.from_mask(mask, g), [box], np.array([0.95, 0.0, 0.8])


def test_fallback_keeps_approaches_the_paper_embedding_deletes(fetch_robot):
    from reachgrasp.reachability import scene_field as SF

    base, obs, target = _border_scene()
    poses = SF.approach_poses(fetch_robot, target)
    ok0 = base.query(poses) > 0
    paper = SF.embed_scene_obstacles(base, fetch_robot, obs, "paper")
    assert ok0.any() and not (paper.query(poses) > 0).any()  # the paper's embedding leaves no approach
    c = SF.choose_embedding(base, fetch_robot, obs, "paper", target)
    assert c.used in ("hand", "none") and c.fallback and "paper" in c.fallback and c.used in c.fallback
    assert c.kept["paper"] == 0 and c.kept[c.used] > 0 and c.approaches == int(ok0.sum())
    used = base if c.used == "none" else SF.embed_scene_obstacles(base, fetch_robot, obs, c.used)
    assert int((used.query(poses[ok0]) > 0).sum()) == c.kept[c.used]  # the planner's field keeps those approaches
    # A cached field tells which embedding made it.
    assert SF.infer_choice(used, base, fetch_robot, obs, "paper").used == c.used
    assert SF.infer_choice(paper, base, fetch_robot, obs, "paper").used == "paper"
    # Far from any obstacle nothing falls back.
    small = [Box((0.05, 0.05, 0.05), pose6_to_matrix([0.5, -0.3, 0.6, 0, 0, 0]))]
    far = SF.choose_embedding(base, fetch_robot, small, "paper", np.array([0.6, 0.0, 1.0]))
    assert far.approaches > 0 and far.used == "paper" and far.fallback is None


def test_fallback_and_hand_embedding_are_deterministic(fetch_robot):
    from reachgrasp.reachability import scene_field as SF

    base, obs, target = _border_scene()
    a = SF.choose_embedding(base, fetch_robot, obs, "paper", target)
    b = SF.choose_embedding(base, fetch_robot, obs, "paper", target)
    assert a == b
    h1 = SF.embed_scene_obstacles(base, fetch_robot, obs, "hand")
    h2 = SF.embed_scene_obstacles(base, fetch_robot, obs, "hand")
    assert h1.digest() == h2.digest() and 0 < h1.mask.sum() < base.mask.sum()


def test_cache_key_names_the_mode_the_fallback_rule_and_the_target(fetch_robot, monkeypatch):
    from reachgrasp.models import SceneSpec, validate
    from reachgrasp.reachability import scene_field as SF

    base, _, _ = _border_scene()
    box = {"type": "box", "size": [0.06, 0.3, 0.3], "pose": [0.78, 0.0, 0.85, 0, 0, 0, 1]}

    def spec(pose=(0.95, 0.0, 0.8), embedding="paper", mesh="a.obj", obstacles=(box,)):
        return validate(SceneSpec, {"robot": "fetch", "object": {"mesh": mesh, "pose": [*pose, 0, 0, 0, 1]},
                                    "obstacles": list(obstacles), "embedding": embedding})  # fmt: skip

    k = SF.sdf_cache_key(spec(), base, fetch_robot)
    assert SF.sdf_cache_key(spec(pose=(0.95, 1e-8, 0.8)), base, fetch_robot) == k  # below the rounding
    assert SF.sdf_cache_key(spec(pose=(0.93, 0.0, 0.8)), base, fetch_robot) != k  # the target decides the fallback
    assert SF.sdf_cache_key(spec(mesh="b.obj"), base, fetch_robot) != k
    assert SF.sdf_cache_key(spec(embedding="hand"), base, fetch_robot) != k
    # One embedding's own field does not depend on the object.
    assert SF.field_key(spec(), base, fetch_robot, "paper") == SF.field_key(spec(pose=(0.6, 0.1, 0.9), mesh="b.obj"), base, fetch_robot, "paper")
    assert SF.field_key(spec(), base, fetch_robot, "paper") != SF.field_key(spec(), base, fetch_robot, "hand")
    monkeypatch.setattr(SF, "FALLBACK_MIN_SHARE", 0.5)
    assert SF.sdf_cache_key(spec(), base, fetch_robot) != k
    monkeypatch.undo()
    monkeypatch.setattr(SF, "FALLBACK_CHAIN", {"paper": ("none",)})
    assert SF.sdf_cache_key(spec(), base, fetch_robot) != k
    monkeypatch.undo()
    monkeypatch.setattr(SF, "APPROACH_DIRECTIONS", 32)
    assert SF.sdf_cache_key(spec(), base, fetch_robot) != k
