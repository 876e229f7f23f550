"""NaN / inf inputs give defined answers in the numba kernels, never an out-of-bounds read or a crash.

The closest-point kernel once turned a NaN coordinate into an arbitrary grid index (``int(nan)``) and read
past its arrays; ``reachgrasp rank`` with NaN dofs died with SIGSEGV. The crash tests run in a subprocess and
place the distance grid just before an inaccessible page, so any read past its end faults deterministically.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import trimesh

from reachgrasp.grasping.objects import GraspObject, closest_points_kernel

ROOT = Path(__file__).resolve().parents[1]

_GUARDED_KERNEL = textwrap.dedent(
    """
    import ctypes, json, mmap, sys
    import numpy as np
    from reachgrasp.grasping.objects import closest_points_kernel

    libc = ctypes.CDLL(None, use_errno=True)
    libc.mmap.restype = ctypes.c_void_p
    libc.mmap.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_long]
    libc.mprotect.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]

    def guarded(shape, dtype):
        # array whose last byte is followed by 64 pages with no access: any read past its end faults
        dt = np.dtype(dtype)
        nbytes = int(np.prod(shape)) * dt.itemsize
        page = mmap.PAGESIZE
        pages = -(-nbytes // page)
        addr = libc.mmap(None, (pages + 64) * page, mmap.PROT_READ | mmap.PROT_WRITE,
                         mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS, -1, 0)
        assert addr not in (None, ctypes.c_void_p(-1).value)
        assert libc.mprotect(addr + pages * page, 64 * page, 0) == 0  # PROT_NONE
        buf = (ctypes.c_char * nbytes).from_address(addr + pages * page - nbytes)
        return np.frombuffer(buf, dtype=dt).reshape(shape)

    n = 8
    values = guarded((n, n, n), np.float64)
    values[:] = 0.01
    normals = guarded((n, n, n, 3), np.float32)
    normals[:] = 0.0
    normals[..., 2] = 1.0
    offsets = guarded((n, n, n, 3), np.float32)
    offsets[:] = 0.0
    P = np.array([[float(v) for v in row.split(",")] for row in sys.argv[1:]])
    C, D, N = np.empty_like(P), np.empty(len(P)), np.empty_like(P)
    ok = np.empty(len(P), dtype=np.bool_)
    closest_points_kernel(values, normals, offsets, np.zeros(3), 0.01, P, C, D, N, ok)
    print(json.dumps({"dist": D.tolist(), "inside": ok.tolist(), "no_point": np.isnan(C).all(axis=1).tolist()}))
    """
)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def test_closest_kernel_nan_does_not_read_out_of_bounds() -> None:
    points = ["nan,0,0", "0,nan,0", "0,0,nan", "nan,nan,nan", "inf,0,0", "-inf,0.02,0.02", "0.02,0.03,0.04"]
    r = subprocess.run([sys.executable, "-c", _GUARDED_KERNEL, *points], capture_output=True, text=True,
                       env=_env(), timeout=240)
    assert r.returncode == 0, f"kernel died (returncode {r.returncode}): {r.stderr[-2000:]}"
    out = json.loads(r.stdout)  # json reads Infinity
    D, ok, no_point = out["dist"], out["inside"], out["no_point"]
    assert D[:6] == [math.inf] * 6 and ok[:6] == [False] * 6 and no_point[:6] == [True] * 6
    assert ok[6] and not no_point[6] and math.isclose(D[6], 0.01, abs_tol=1e-9)  # a normal point is unaffected


def test_closest_points_non_finite_and_far() -> None:
    box = GraspObject(trimesh.creation.box([0.06, 0.08, 0.10]), name="box")
    C, D, N = box.closest_points([[np.nan, 0.0, 0.0], [0.0, np.inf, 0.0], [1e10, 0.0, 0.0], [1e300, 0.0, 0.0],
                                  [0.5, 0.0, 0.0]])
    assert np.all(np.isnan(C[:2])) and np.all(np.isnan(N[:2])) and np.all(D[:2] == np.inf)
    # very far points: the grid answer (the exact query has no precision left there)
    assert np.allclose(C[2:], [0.03, 0.0, 0.0], atol=1e-6) and np.allclose(N[2:], [1.0, 0.0, 0.0], atol=1e-6)
    assert np.isclose(D[2], 1e10, rtol=1e-9) and D[3] > 1e299
    assert np.isclose(D[4], 0.47, atol=1e-6)  # beyond the grid margin, within the limit: exact fallback


def test_contact_energy_of_nan_contacts_is_inf() -> None:
    from reachgrasp.grasping.energy import _energy_kernel
    from reachgrasp.grasping.quality import force_edges

    K = 3
    edges = force_edges(np.full(K, 0.4), [np.eye(6)[:4] for _ in range(K)])
    pos = np.zeros((K, 3))
    nrm = np.tile([0.0, 0.0, 1.0], (K, 1))
    closest = np.tile([0.0, 0.0, 5.0], (K, 1))
    closest[1] = np.nan  # e.g. the kernel's answer for a NaN contact
    bufs = (np.empty(K), np.empty(K), np.empty((K, 3)), np.empty((K, 3)), np.empty((K * edges.coef.shape[1] + 1, 3)))
    for kind, R in ((0, 0.0), (1, 0.0), (2, 0.0), (3, 0.5), (3, -0.5)):
        terms = np.empty(3)
        e = _energy_kernel(kind, 0.1, 10.0, 10.0, R, pos, nrm, closest, nrm, edges.coef, edges.count, *bufs, terms)
        assert e == math.inf and terms[0] == math.inf, kind
    closest[1] = (0.0, 0.0, 5.0)
    terms = np.empty(3)
    e = _energy_kernel(3, 0.1, 10.0, 10.0, math.nan, pos, nrm, closest, nrm, edges.coef, edges.count, *bufs, terms)
    assert e == math.inf  # SA-Ours with an undefined reachability value
    e = _energy_kernel(0, 0.1, 10.0, 10.0, 0.0, pos, nrm, closest, nrm, edges.coef, edges.count, *bufs, terms)
    assert math.isclose(e, 5.0)  # finite input unchanged: d = 5 mm, aligned (cos = 1)


def test_quality_kernels_nan() -> None:
    from reachgrasp.grasping.quality import force_edges, hull_epsilon_3d, potential_epsilon, scale_factor

    assert np.all(scale_factor([np.nan, 1.0, 1.0], [1.0, np.nan, 1.0])[:2] == 0.0)
    P = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    assert hull_epsilon_3d(P, 6) > 0
    P[2, 1] = np.nan
    assert hull_epsilon_3d(P, 6) == -1.0
    K = 4
    edges = force_edges(np.full(K, 0.4), [np.eye(6)[:4] for _ in range(K)])
    n = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
    assert potential_epsilon(n, [np.nan] * K, [1.0] * K, edges) == -1.0
    assert potential_epsilon(np.full((K, 3), np.nan), [1.0] * K, [1.0] * K, edges) == -1.0


def test_collision_world_non_finite_query_is_far() -> None:
    coal = pytest.importorskip("coal")
    from reachgrasp.kinematics.collision_world import CollisionWorld

    w = CollisionWorld()
    w.add("a", coal.Box(0.2, 0.2, 0.2))
    probe = coal.Box(0.05, 0.05, 0.05)
    for bad in (np.nan, np.inf, -np.inf):
        T = np.eye(4)
        T[0, 3] = bad
        assert not w.collides([(probe, T)])
        R = np.eye(4)
        R[1, 1] = bad
        assert w.colliding_pairs([probe, probe], np.stack([R, np.eye(4)])) == [(1, 0)]  # the finite one still hits


def test_rank_cli_with_nan_dofs_does_not_crash(tmp_path: Path) -> None:
    # fetch's gripper has one dof; JSON's NaN token as Python writes it
    f = tmp_path / "F.json"
    f.write_text(json.dumps([{"pose_in_object": [0.0, 0.0, 0.15, 0, 0, 0, 1], "dofs": [math.nan]},
                             {"pose_in_object": [0.0, 0.0, 0.15, 0, 0, 0, 1], "dofs": [0.02]}]))
    cmd = [sys.executable, "-c", "from reachgrasp.cli import main; main()", "rank", "--robot", "fetch",
           "--mesh", str(ROOT / "objects/006_mustard_bottle/mesh.obj"), "--object-pose", "0.75 0 0.8 0 0 0 1",
           "--grasps", str(f)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=_env(), cwd=tmp_path, timeout=280)
    assert r.returncode >= 0, f"rank died by signal {-r.returncode}: {r.stderr[-2000:]}"
    assert r.returncode in (0, 2) and "Traceback" not in r.stderr, r.stderr[-2000:]
    if r.returncode == 0:  # accepted: the NaN grasp gets the worst energy and ranks last
        rows = [line.split() for line in r.stdout.splitlines()[1:]]
        assert [int(row[1]) for row in rows] == [1, 0] and rows[1][2] == "inf"
