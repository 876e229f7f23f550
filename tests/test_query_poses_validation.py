"""`reachgrasp reachability query --poses FILE.npy` refuses arrays that are not real, finite, sane rigid poses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from reachgrasp.cli import app

runner = CliRunner()
SPACE = Path(__file__).resolve().parents[1] / "robots" / "fetch" / "reachability" / "paper.npz"


def _rot_z(a: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    T[:3, 3] = (0.6, 0.0, 0.8)
    return T


def _bad_arrays() -> dict[str, tuple[object, str]]:
    shear = _rot_z(0.3)
    shear[0, 1] += 1e-3
    scaled = _rot_z(0.0)
    scaled[:3, :3] *= 1.01
    mirror = _rot_z(0.0)
    mirror[2, 2] = -1.0  # orthonormal, det -1
    last = _rot_z(0.0)
    last[3, 0] = 0.5
    return {
        "complex": (np.zeros((2, 6), dtype=complex) + 1j, "dtype must be real"),
        "complex_zero_imag": (np.zeros((2, 6), dtype=complex), "dtype must be real"),
        "bool": (np.ones((2, 6), dtype=bool), "dtype must be real"),
        "text": (np.array([["1"] * 6]), "dtype must be real"),
        "huge": (np.full((1, 6), 1e300), "within"),
        "over_limit": (np.array([[2e6, 0, 0, 0, 0, 0]]), "within"),
        "nan": (np.array([[0.5, np.nan, 0, 0, 0, 0]]), "finite"),
        "inf_matrix": (np.stack([_rot_z(0.0), np.full((4, 4), np.inf)]), "finite"),
        "shear": (np.stack([_rot_z(0.1), shear]), "rigid"),
        "scaled": (scaled[None], "rigid"),
        "mirror": (mirror[None], "rigid"),
        "last_row": (last[None], "rigid"),
        "zero_quaternion": (np.zeros((1, 7)), "zero quaternion"),
        "shape": (np.zeros((3, 5)), "shape"),
    }


@pytest.mark.parametrize("case", sorted(_bad_arrays()))
def test_query_rejects_bad_pose_arrays(case: str, tmp_path: Path) -> None:
    arr, needle = _bad_arrays()[case]
    f = tmp_path / f"{case}.npy"
    np.save(f, arr)
    r = runner.invoke(app, ["reachability", "query", str(SPACE), "--poses", str(f)])
    assert r.exit_code == 2, r.output
    err = r.stderr.strip()
    assert err.startswith("error: --poses:") and needle in err and len(err.splitlines()) == 1, err
    assert "Traceback" not in r.output


def test_query_rejects_npz_archive(tmp_path: Path) -> None:
    f = tmp_path / "p.npz"
    np.savez(f, poses=np.zeros((1, 6)))
    r = runner.invoke(app, ["reachability", "query", str(SPACE), "--poses", str(f)])
    assert r.exit_code == 2 and r.stderr.startswith("error: --poses:"), r.output


def test_query_accepts_rigid_float32_and_quaternions(tmp_path: Path) -> None:
    T = np.stack([_rot_z(0.0), _rot_z(0.7)]).astype(np.float32)  # float32 rounding is well within 1e-6
    f = tmp_path / "T.npy"
    np.save(f, T)
    q = tmp_path / "q.npy"
    np.save(q, np.array([[0.6, 0.0, 0.8, 0.0, 0.0, 0.0, 2.0]]))  # any non-zero quaternion (normalised)
    i = tmp_path / "i.npy"
    np.save(i, np.array([[1, 0, 1, 0, 0, 0]], dtype=np.int64))
    for path, n in ((f, 2), (q, 1), (i, 1)):
        r = runner.invoke(app, ["reachability", "query", str(SPACE), "--poses", str(path), "--json"])
        assert r.exit_code == 0, r.output
        res = json.loads(r.stdout.strip().splitlines()[-1])["results"]
        assert len(res) == n
    assert np.allclose(res[0]["pose"], [1, 0, 1, 0, 0, 0])
