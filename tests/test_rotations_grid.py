"""Rotation conventions and GridSpec edge cases (quaternion branches, gimbal lock, wrap, pi expressions)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from reachgrasp.reachability.grid import GRID_PRESETS, GridSpec
from reachgrasp.rotations import (
    as_pose6,
    as_transforms,
    invert_transform,
    matrix_to_pose7,
    matrix_to_quat,
    matrix_to_rpy,
    pose6_to_matrix,
    quat_to_matrix,
    rpy_to_matrix,
)


def test_rpy_is_ros_fixed_axis_xyz():
    rpy = np.random.default_rng(0).uniform(-3, 3, (200, 3))
    np.testing.assert_allclose(rpy_to_matrix(rpy), Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-12)


def test_quaternion_xyzw_matches_scipy_on_every_branch():
    R = Rotation.random(500, random_state=1)
    # include the four near-180-degree branches explicitly
    R = Rotation.concatenate([R, Rotation.from_rotvec(np.pi * np.eye(3)), Rotation.identity()])
    q = matrix_to_quat(R.as_matrix())
    ref = R.as_quat()  # scipy is (x, y, z, w)
    ref *= np.where(ref[:, 3:4] < 0, -1, 1)
    same = np.minimum(np.abs(q - ref).max(1), np.abs(q + ref).max(1))
    assert same.max() < 1e-9
    np.testing.assert_allclose(quat_to_matrix(q), R.as_matrix(), atol=1e-12)


def test_one_rotation_gives_the_same_bits_as_a_batch():
    """matrix_to_quat's scalar path for one matrix computes exactly what the batched path does."""
    R = np.concatenate([Rotation.random(2000, random_state=11).as_matrix(), np.eye(3)[None],
                        np.diag([1.0, -1.0, -1.0])[None], np.diag([-1.0, 1.0, -1.0])[None], np.diag([-1.0, -1.0, 1.0])[None]])  # fmt: skip
    batch = matrix_to_quat(R)
    one = np.array([matrix_to_quat(r) for r in R])
    np.testing.assert_array_equal(one, batch)
    assert np.isnan(matrix_to_quat(np.full((3, 3), np.nan))).all()  # non-finite input keeps the batched path


def test_gimbal_lock_round_trips_the_rotation():
    for pitch in (math.pi / 2, -math.pi / 2):
        R = rpy_to_matrix([0.3, pitch, -1.1])
        np.testing.assert_allclose(rpy_to_matrix(matrix_to_rpy(R)), R, atol=1e-9)


def test_pose_helpers_accept_6_7_and_4x4():
    p6 = np.array([[0.1, -0.2, 0.3, 0.4, -0.5, 0.6]])
    T = pose6_to_matrix(p6)
    p7 = matrix_to_pose7(T)
    for form in (p6, p7, T):
        np.testing.assert_allclose(as_transforms(form), T, atol=1e-12)
        np.testing.assert_allclose(as_pose6(form), p6, atol=1e-12)
    np.testing.assert_allclose(invert_transform(T)[0] @ T[0], np.eye(4), atol=1e-12)
    with pytest.raises(ValueError, match="N x 6"):
        as_transforms(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="quaternion"):
        quat_to_matrix([0, 0, 0, 0])


def test_presets_shapes_and_periodicity():
    assert GRID_PRESETS["paper"].shape == (12, 22, 20, 2, 8, 8)
    assert GRID_PRESETS["paper"].n_poses == 675_840
    assert GRID_PRESETS["dense"].n_poses == 21_626_880
    assert GRID_PRESETS["paper"].periodic == (False, False, False, True, True, True)


def test_from_dict_takes_pi_expressions_and_names_bad_fields():
    g = GridSpec.from_dict({"x": [0, 1, 0.5], "y": [0, 1, 0.5], "z": [0, 1, 0.5],
                            "roll": ["-pi", "pi", "pi"], "pitch": ["-pi", "pi", "pi/2"], "yaw": ["-pi", "pi", "2*pi/3"]})
    assert g.shape == (2, 2, 2, 2, 4, 3)
    with pytest.raises(ValueError, match="grid.yaw"):
        GridSpec.from_dict({"x": [0, 1, 0.5], "y": [0, 1, 0.5], "z": [0, 1, 0.5],
                            "roll": [0, 1, 1], "pitch": [0, 1, 1], "yaw": ["-pi", "import os", 1]})
    with pytest.raises(ValueError, match="max"):
        GridSpec((0, 0, 0, 0, 0, 0), (1, 1, -1, 1, 1, 1), (1, 1, 1, 1, 1, 1))


def test_nearest_index_wraps_angles_and_rejects_positions_outside():
    g = GRID_PRESETS["paper"]
    poses = g.poses([0, 12345, g.n_poses - 1])
    flat, inside = g.nearest_index(poses)
    assert inside.all() and list(flat) == [0, 12345, g.n_poses - 1]
    a = poses[1].copy()
    a[5] += 2 * math.pi  # same yaw, one turn later
    b = poses[1].copy()
    b[0] = -0.5  # behind the grid box
    flat2, inside2 = g.nearest_index(np.stack([a, b]))
    assert flat2[0] == 12345 and inside2.tolist() == [True, False] and flat2[1] == -1
