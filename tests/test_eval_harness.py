"""Evaluation harness (issue 5): scene files, resumable run matrix, metric aggregation, `reachgrasp eval --quick`."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

from reachgrasp.cli import app
from reachgrasp.evaluation.harness import Backends, EvalSettings, RunKey, read_records, run_matrix
from reachgrasp.evaluation.report import aggregate, markdown, write_outputs
from reachgrasp.evaluation.scenes import SceneFileError, load_scene_file, parse_scene_list
from reachgrasp.grasping.autograsp import CONTACT_MODEL

REPO = Path(__file__).resolve().parents[1]
SCENES = REPO / "scenes"
MESH = str(REPO / "objects" / "025_mug" / "mesh.obj")


def _scene(**kw):
    d = {"name": "s0", "robot": "fetch", "object": {"mesh": MESH, "pose": [0.8, 0.0, 0.75, 0, 0, 0, 1]},
         "obstacles": [{"type": "box", "size": [0.8, 1.6, 0.04], "pose": [0.82, 0, 0.70, 0, 0, 0, 1]}]}  # fmt: skip
    d.update(kw)
    return d


# -- scene files --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("robot,top", [("fetch", 0.72), ("staubli_barrett", -0.425)])
def test_shipped_scene_files(robot, top):
    """36 scenes (4 targets x 9 poses), unique names, every target resting on the table top."""
    import trimesh

    from reachgrasp.rotations import pose7_to_matrix

    specs = load_scene_file(SCENES / f"{robot}.toml", robot=robot)
    assert len(specs) == 36 and len({s.name for s in specs}) == 36
    assert {s.object_id for s in specs} == {"001_chips_can", "003_cracker_box", "006_mustard_bottle", "021_bleach_cleanser"}
    assert {s.kind for s in specs} == {"far", "near"}
    verts = {}
    for s in specs:
        assert s.mesh_path.is_file()
        if s.mesh_path not in verts:
            verts[s.mesh_path] = np.asarray(trimesh.load(s.mesh_path, force="mesh", process=False).vertices)
        T = pose7_to_matrix(np.asarray(s.data["object"]["pose"], dtype=float))
        z = verts[s.mesh_path] @ T[:3, :3].T + T[:3, 3]
        assert z[:, 2].min() == pytest.approx(top, abs=1.5e-3), s.name
        assert len(s.data["obstacles"]) == (3 if robot == "fetch" else 2)  # Staubli: table + walls are its environment


def test_scene_file_errors(tmp_path):
    def err(items):
        with pytest.raises(SceneFileError) as e:
            parse_scene_list({"scenes": items}, tmp_path)
        return e.value

    e = err([_scene(), _scene(name="s1", object={"mesh": "missing/mesh.obj", "pose": [0, 0, 0, 0, 0, 0, 1]})])
    assert (e.index, e.field) == (1, "object.mesh") and "file not found" in str(e) and str(e).startswith("scenes[1].object.mesh")
    e = err([_scene(object={"mesh": MESH, "pose": [0, 0, 0, 0, 0, 0, 0]})])
    assert (e.index, e.field) == (0, "object.pose.quaternion_xyzw") and "unit quaternion" in e.reason
    e = err([_scene(object={"mesh": MESH, "pose": [0, 0, 0, 0, 0, 0, 1.01]})])
    assert e.field == "object.pose.quaternion_xyzw" and "norm" in e.reason
    assert err([_scene(object={"mesh": MESH, "pose": [0, 0, 0, 0, 0, 0, float("nan")]})]).field == "object.pose"
    e = err([_scene(object={"mesh": MESH, "pose": [1, 2, 3]})])
    assert e.field == "object.pose"
    e = err([_scene(), _scene(name="s1"), _scene(name="s2", robot="no_such_robot")])
    assert (e.index, e.field) == (2, "robot") and "no_such_robot" in str(e)
    e = err([_scene(), _scene()])
    assert (e.index, e.field) == (1, "name") and "duplicate" in e.reason
    e = err([_scene(obstacles=[{"type": "box", "size": [1, 1, 1], "pose": [0, 0, 0, 0, 0, 0, 1]}, {"type": "cone", "pose": [0] * 7}])])
    assert e.field == "obstacles[1]"
    e = err([_scene(colour="red")])
    assert "unknown field" in e.reason
    with pytest.raises(SceneFileError) as ei:
        parse_scene_list({"scenes": [_scene()]}, tmp_path, robot="staubli_barrett")
    assert ei.value.field == "robot"
    with pytest.raises(SceneFileError, match="file not found"):
        load_scene_file(tmp_path / "none.toml")
    (tmp_path / "bad.toml").write_text("[[scenes]\nname=")
    with pytest.raises(SceneFileError, match="cannot parse"):
        load_scene_file(tmp_path / "bad.toml")


def test_scene_file_json_relative_paths(tmp_path):
    d = tmp_path / "sub"
    d.mkdir()
    shutil.copy(MESH, d / "mug.obj")
    (d / "s.json").write_text(json.dumps([_scene(object={"mesh": "mug.obj", "pose": [0.8, 0, 0.75, 0, 0, 0]})]))
    (spec,) = load_scene_file(d / "s.json")
    assert spec.mesh_path == (d / "mug.obj").resolve() and spec.object_id == "mug" and spec.name == "s0"


# -- resumable matrix on fake backends ------------------------------------------------------------------------------
CALLS: list[tuple] = []


def _fake_build(spec):
    return SimpleNamespace(robot=SimpleNamespace(home=np.zeros(2)), sdf="base", obstacles=[], name=spec.name)


def _fake_plan(scene, planner, steps, n_grasps, seed):
    CALLS.append((scene.name, planner, scene.sdf, steps, seed))
    gs = [SimpleNamespace(R=1.0 if i % 2 == 0 else -1.0, epsilon=0.1, force_closure=True, dofs=[0.0]) for i in range(n_grasps)]
    return SimpleNamespace(grasps=gs, dropped_in_collision=0)


def _fake_ik(scene, grasps):
    # sa-cp (plans on the unembedded "base" field): only the last 5 grasps have IK; others all but rank 0
    first = len(grasps) - 5 if scene.sdf == "base" and CALLS[-1][1] == "sa-cp" else 1
    return [SimpleNamespace(success=i >= first, q=np.ones(2) * i, reason="ok" if i >= first else "no_ik") for i in range(len(grasps))]


def _fake_motion(scene, grasp, q0, q1, time_limit, seed):
    return SimpleNamespace(success=bool(q1[0] % 2 == 0))  # odd ranks fail


def _fake_lift(scene, grasp, mass, lift_height, hold_seconds, seed):
    return SimpleNamespace(success=True, object_rise_m=lift_height)


def _fake_mass(spec):
    return 0.2


def _fake_embed(scene, mode):
    return f"embedded-{mode}"


def _fake_cross_check(scene, grasps):
    # the independent solver: agrees except on rank 0, where it finds no IK
    return [SimpleNamespace(success=(i > 0), reason="ok" if i > 0 else "no_ik") for i in range(len(grasps))]


FAKES = Backends(build_scene=_fake_build, plan=_fake_plan, grasp_ik=_fake_ik, motion=_fake_motion, lift=_fake_lift,
                 mass=_fake_mass, embed=_fake_embed, cross_check=_fake_cross_check)  # fmt: skip


def _specs(tmp_path, n=2):
    return parse_scene_list({"scenes": [_scene(name=f"s{i}") for i in range(n)]}, tmp_path)


def test_run_matrix_resumes(tmp_path):
    specs = _specs(tmp_path)
    CALLS.clear()
    kw = dict(backends=FAKES, progress=False)
    st = run_matrix(specs, "fetch", ["sa-cp", "sa-ours-embedded"], [100, 200], [0, 1], tmp_path / "out", **kw)
    assert st["ran"] == 16 and st["errors"] == 0 and len(CALLS) == 16
    recs = read_records(tmp_path / "out")
    assert len(recs) == 16
    r = recs[RunKey("s0", "sa-cp", 100, 0).id]
    assert r["n_grasps"] == 20 and r["reachable_fraction"] == pytest.approx(0.25)
    assert r["attempts"] == 17 and r["first_valid_rank"] == 16 and r["motion_failures"] == 1 and r["lift_success"] is True
    e = recs[RunKey("s1", "sa-ours-embedded", 200, 1).id]
    assert e["reachable_fraction"] == pytest.approx(0.95) and e["attempts"] == 3 and e["sdf_reachable"] == 0.5
    assert {c[2] for c in CALLS if c[1] == "sa-ours"} == {"embedded-paper"}
    # both verdicts per grasp and their disagreement: the evaluation's IK verifies ranks 1..19, TRAC-IK 1..19
    assert e["tracik_status"] == "ok" and e["ik_verdicts"] == e["tracik_verdicts"] == [False] + [True] * 19
    assert e["ik_only"] == e["tracik_only"] == 0 and e["reachable_fraction_tracik"] == pytest.approx(0.95)
    # sa-cp: the evaluation's IK verifies only ranks 15..19; TRAC-IK also ranks 1..14 (14 TRAC-IK-only grasps)
    assert r["n_reachable_tracik"] == 19 and r["tracik_only"] == 14 and r["ik_only"] == 0
    assert r["n_feasible"] == 5 and r["fc_verdicts"] == [True] * 20  # embedded planner plans on the embedded field
    # rerun: nothing new
    CALLS.clear()
    st = run_matrix(specs, "fetch", ["sa-cp", "sa-ours-embedded"], [100, 200], [0, 1], tmp_path / "out", **kw)
    assert st["ran"] == 0 and st["skipped"] == 16 and CALLS == []
    # delete one line: only that run is redone
    path = tmp_path / "out" / "runs.jsonl"
    lines = path.read_text().splitlines()
    gone = json.loads(lines[5])
    path.write_text("\n".join(lines[:5] + lines[6:]) + "\n")
    st = run_matrix(specs, "fetch", ["sa-cp", "sa-ours-embedded"], [100, 200], [0, 1], tmp_path / "out", **kw)
    assert st["ran"] == 1 and [c[0::3] for c in CALLS] == [(gone["scene"], gone["steps"])]
    assert len(read_records(tmp_path / "out")) == 16
    # a half-written last line (killed run) is ignored and redone; a grown matrix runs only the new runs
    with open(path, "a") as f:
        f.write('{"scene": "s0", "plan')
    CALLS.clear()
    st = run_matrix(specs, "fetch", ["sa-cp", "sa-ours-embedded"], [100, 200, 300], [0, 1], tmp_path / "out", **kw)
    assert st["ran"] == 8 and {c[3] for c in CALLS} == {300}


def test_plan_options_and_the_object_mass_reach_plan_and_are_recorded(tmp_path):
    seen = []

    def plan_kw(scene, planner, steps, n_grasps, seed, **kw):
        seen.append(kw)
        return _fake_plan(scene, planner, steps, n_grasps, seed)

    be = dataclasses.replace(FAKES, plan=plan_kw)
    settings = EvalSettings(plan_options={"preshape": "search"}, plan_with_mass=True)
    run_matrix(_specs(tmp_path, 1), "fetch", ["reachgrasp"], [100], [0], tmp_path / "out", backends=be, progress=False,
               settings=settings)  # fmt: skip
    assert seen == [{"preshape": "search", "object_mass_kg": _fake_mass(None)}]
    rec = next(iter(read_records(tmp_path / "out").values()))
    assert rec["settings"]["plan_options"] == {"preshape": "search"} and rec["settings"]["plan_with_mass"] is True
    assert "plan_options" not in EvalSettings().to_dict()  # unset: recorded as before


def test_run_matrix_changed_scene_and_errors_rerun(tmp_path):
    specs = _specs(tmp_path)
    run_matrix(specs, "fetch", ["sa-ours"], [100], [0], tmp_path / "out", backends=FAKES, progress=False)
    changed = parse_scene_list({"scenes": [_scene(name="s0"), _scene(name="s1", object={"mesh": MESH, "pose": [0.9, 0, 0.75, 0, 0, 0, 1]})]}, tmp_path)
    CALLS.clear()
    st = run_matrix(changed, "fetch", ["sa-ours"], [100], [0], tmp_path / "out", backends=FAKES, progress=False)
    assert st["ran"] == 1 and CALLS[0][0] == "s1"

    def boom(*a):
        raise RuntimeError("planner exploded")

    bad = dataclasses.replace(FAKES, plan=boom)
    st = run_matrix(specs, "fetch", ["sa-cp"], [100], [0], tmp_path / "out2", backends=bad, progress=False)
    assert st["errors"] == 2
    assert read_records(tmp_path / "out2")[RunKey("s0", "sa-cp", 100, 0).id]["error"] == "RuntimeError: planner exploded"
    st = run_matrix(specs, "fetch", ["sa-cp"], [100], [0], tmp_path / "out2", backends=FAKES, progress=False)
    assert st["ran"] == 2 and st["errors"] == 0  # errored runs are retried


def test_run_matrix_parallel_workers(tmp_path):
    specs = _specs(tmp_path)
    st = run_matrix(specs, "fetch", ["sa-cp", "sa-ours"], [100], [0, 1], tmp_path / "out", workers=2,
                    backends=FAKES, progress=False, start_method="fork")  # fmt: skip
    assert st["ran"] == 8 and st["errors"] == 0
    serial = tmp_path / "serial"
    run_matrix(specs, "fetch", ["sa-cp", "sa-ours"], [100], [0, 1], serial, backends=FAKES, progress=False)
    drop = ("total_seconds", "plan_seconds", "ik_seconds", "motion_seconds", "lift_seconds", "embed_seconds", "tracik_seconds")
    par = {k: {f: v for f, v in r.items() if f not in drop} for k, r in read_records(tmp_path / "out").items()}
    ser = {k: {f: v for f, v in r.items() if f not in drop} for k, r in read_records(serial).items()}
    assert par == ser


# -- aggregation ----------------------------------------------------------------------------------------------------
def _rec(planner, steps, seed, scene, frac, attempts, lift, kind="far", secs=1.0, tried=20):
    return {"scene": scene, "planner": planner, "steps": steps, "seed": seed, "kind": kind, "reachable_fraction": frac,
            "n_reachable": round(20 * frac), "attempts": attempts, "attempts_tried": attempts or tried,
            "plan_found": attempts is not None, "lift_success": lift if attempts is not None else None,
            "plan_seconds": secs, "error": None, "n_grasps": 20}  # fmt: skip


def test_aggregate_metrics():
    recs = [
        _rec("sa-cp", 10000, 0, "a", 0.5, 3, True), _rec("sa-cp", 10000, 0, "b", 0.0, None, None, kind="near", tried=20),
        _rec("sa-cp", 40000, 0, "a", 0.6, 2, False, secs=4.0), _rec("sa-cp", 40000, 0, "b", 0.2, 5, True, secs=4.0),
        _rec("sa-ours", 10000, 0, "a", 1.0, 1, True), _rec("sa-ours", 10000, 0, "b", 0.9, 2, False, kind="near"),
        _rec("sa-ours-embedded", 10000, 0, "a", 1.0, 1, True), _rec("sa-ours-embedded", 10000, 0, "b", 0.95, 1, True),
        {**_rec("sa-ours", 10000, 1, "a", 1.0, 1, True), "error": "RuntimeError: x"},
    ]  # fmt: skip
    s = aggregate(recs, "fetch")
    assert s["runs"] == 9 and s["errors"] == 1 and s["report_steps"] == 10000
    cp = s["by_planner_steps"]["sa-cp"]["10000"]
    assert cp["reachable_pct"] == pytest.approx(25.0) and cp["plan_attempts"] == 3 and cp["plan_success"] == 0.5
    assert cp["plan_attempts_penalised"] == pytest.approx((3 + 21) / 2) and cp["lift_success"] == 1.0 and cp["useful"] == 0.5
    ours = s["headline"]["sa-ours"]
    assert ours["runs"] == 2 and ours["plan_attempts"] == 1.5 and ours["lift_success"] == 0.5
    assert s["by_kind"]["near"]["sa-ours"]["reachable_pct"] == pytest.approx(90.0)
    emb = s["targets_sa_ours_embedded"]
    assert emb["reachable_pct"]["value"] == pytest.approx(97.5) and emb["reachable_pct"]["met"] is True
    assert emb["plan_attempts"]["met"] is True and emb["lift_success"]["met"] is True
    c = s["crowded"]
    assert c["sa-ours@10000"]["success_rate"] == 0.5 and c["sa-cp@10000"]["success_rate"] == 0.5
    assert c["sa-cp@40000"]["success_rate"] == 0.5 and c["sa-cp@40000"]["plan_seconds"] == 4.0
    assert s["steps"]["sa-cp"] == [10000, 40000]
    md = markdown(s, command="reachgrasp eval ...", machine="test box")
    for needle in ("48.2", "84.3", "95.7", "2.75", "1.10", "0.95", "0.93", "33.3%", "66.6%", "32.31", "test box", "| 97.5"):
        assert needle in md, needle
    b = aggregate(recs, "staubli_barrett", report_steps=40000)
    assert b["headline"]["sa-ours"] is None and b["headline"]["sa-cp"]["reachable_pct"] == pytest.approx(40.0)
    assert "18.8" in markdown(b) and "6.20" in markdown(b)
    assert json.loads(json.dumps(s, allow_nan=False)) == s


def test_write_outputs_from_records(tmp_path):
    recs = [_rec(p, n, 0, sc, f, 1, True) for p, f in (("sa-cp", 0.3), ("sa-ours", 0.8)) for n in (1000, 2000) for sc in "ab"]
    s = write_outputs(recs, tmp_path, "fetch")
    assert s["report_steps"] == 2000
    for name in ("runs.csv", "summary.json", "summary.md", "reachable_vs_steps.png", "plan_attempts.png", "lift_success.png", "planning_time.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    rows = (tmp_path / "runs.csv").read_text().splitlines()
    assert len(rows) == 9 and rows[0].startswith("scene,")


# -- CLI ------------------------------------------------------------------------------------------------------------
runner = CliRunner()


def _bad(args, option):
    r = runner.invoke(app, ["eval", *args])
    assert r.exit_code == 2, r.output
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {option}"), err
    return err[0]


def test_cli_bad_input(tmp_path):
    base = ["--robot", "fetch", "--scenes", str(SCENES / "fetch.toml"), "--out", str(tmp_path / "o")]
    _bad(["--robot", "nope", *base[2:]], "--robot")
    _bad([*base, "--planners", "sa-cp,sa-magic"], "--planners")
    _bad([*base, "--steps", "10,abc"], "--steps")
    _bad([*base, "--steps", "-5"], "--steps")
    _bad([*base, "--seeds", "x"], "--seeds")
    _bad([*base, "--workers", "0"], "--workers")
    _bad([*base, "--only", "no_such_scene*"], "--only")
    _bad([*base, "--sdf", str(tmp_path / "no_such_sdf.npz")], "--sdf")
    _bad([*base, "--label-feasibility", "--steps", "10000,40000"], "--steps")
    _bad([*base, "--label-feasibility", "--label-quick-steps", "-1"], "--label-quick-steps")
    _bad([*base, "--feasibility", str(tmp_path / "none.json")], "--feasibility")
    _bad([*base, "--plan-option", "no_such_field=1"], "--plan-option")
    _bad([*base, "--plan-option", "steps=5"], "--plan-option")  # the evaluation sets it
    _bad([*base, "--plan-option", "preshape=sideways"], "--plan-option")
    _bad([*base, "--plan-option", "preshape"], "--plan-option")
    _bad([*base, "--compare-with", str(tmp_path / "no_such_dir")], "--compare-with")
    _bad(["--robot", "staubli_barrett", *base[2:]], "--scenes")  # scenes are for fetch
    (tmp_path / "f").write_text("x")
    _bad([*base[:4], "--out", str(tmp_path / "f")], "--out")
    bad = tmp_path / "bad.toml"
    bad.write_text('[[scenes]]\nname = "x"\nrobot = "fetch"\nobject = { mesh = "gone.obj", pose = [0, 0, 0, 0, 0, 0, 1] }\n')
    msg = _bad(["--robot", "fetch", "--scenes", str(bad), "--out", str(tmp_path / "o")], "--scenes")
    assert "scenes[0].object.mesh: file not found" in msg
    _bad(["--robot", "fetch", "--scenes", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")], "--scenes")


def test_cli_quick_writes_everything(tmp_path):
    """The real pipeline (planner, IK ground truth, RRT-Connect, MuJoCo lift) on 2 scenes x 4 planners x 2 steps."""
    pytest.importorskip("mujoco", reason="MuJoCo (the 'eval' extra) runs the lift test")
    pytest.importorskip("ompl", reason="OMPL (the 'eval' extra) plans the arm motions")
    out = tmp_path / "quick"
    r = runner.invoke(app, ["eval", "--robot", "fetch", "--scenes", str(SCENES / "fetch.toml"), "--out", str(out),
                            "--quick", "--json", "--no-progress"])  # fmt: skip
    assert r.exit_code == 0, r.output + (r.stderr or "")
    s = json.loads(r.stdout)
    assert s["runs"] == 16 and s["errors"] == 0, s["error_examples"]
    assert s["planners"] == ["sa-cp", "sa-ours", "sa-ours-embedded", "reachgrasp"] and s["report_steps"] == 1000
    for name in ("runs.jsonl", "runs.csv", "summary.json", "summary.md", "reachable_vs_steps.png", "plan_attempts.png",
                 "lift_success.png", "planning_time.png"):  # fmt: skip
        assert (out / name).stat().st_size > 0, name
    assert (out / "reachable_vs_steps.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    recs = list(read_records(out).values())
    assert all(0.0 <= x["reachable_fraction"] <= 1.0 for x in recs)
    assert all(x["lift_success"] is None or isinstance(x["lift_success"], bool) for x in recs)
    assert any(x["plan_found"] for x in recs) and any(x["lift_success"] is not None for x in recs)
    assert all(math.isfinite(x["plan_seconds"]) and x["plan_seconds"] > 0 for x in recs)
    from reachgrasp.evaluation.tracik_check import tracik_available

    # the independent check ran on every run (or is reported unavailable), with one verdict per returned grasp
    want = "ok" if tracik_available() else "unavailable"
    assert all(x["tracik_status"] == want for x in recs), {x["tracik_status"] for x in recs}
    if want == "ok":
        assert all(len(x["tracik_verdicts"]) == len(x["ik_verdicts"]) == x["n_grasps"] for x in recs)
        assert all(x["ik_only"] + x["tracik_only"] <= x["n_grasps"] for x in recs)
        assert s["headline"]["sa-ours"]["tracik_runs"] == s["headline"]["sa-ours"]["runs"]
    # resumable from the CLI too: a rerun does nothing new
    r2 = runner.invoke(app, ["eval", "--robot", "fetch", "--scenes", str(SCENES / "fetch.toml"), "--out", str(out), "--quick", "--json", "--no-progress"])
    assert r2.exit_code == 0 and json.loads(r2.stdout)["run_stats"]["ran"] == 0


def test_scene_hash_follows_file_contents_not_the_checkout_path(tmp_path):
    """The same scene file and mesh in two directories (a moved checkout) hash alike; a renamed mesh with the same
    bytes too; changed mesh bytes or a changed pose give a new hash."""
    text = '[[scenes]]\nname = "s0"\nrobot = "fetch"\nobject = {{ mesh = "{m}", pose = [0.8, 0, 0.75, 0, 0, 0, 1] }}\n'
    hashes = {}
    for name, mesh in (("a", "mug.obj"), ("b", "mug.obj"), ("renamed", "cup.obj")):
        d = tmp_path / name / "scenes"
        d.mkdir(parents=True)
        shutil.copy(MESH, d / mesh)
        (d / "s.toml").write_text(text.format(m=mesh))
        (spec,) = load_scene_file(d / "s.toml")
        hashes[name] = spec.hash
    assert hashes["a"] == hashes["b"] == hashes["renamed"]
    d = tmp_path / "a" / "scenes"
    with open(d / "mug.obj", "a") as f:
        f.write("v 0.0 0.0 0.0\n")
    (changed,) = load_scene_file(d / "s.toml")
    assert changed.hash != hashes["a"]
    (d / "t.toml").write_text(text.format(m="mug.obj").replace("0.8, 0,", "0.9, 0,"))
    assert load_scene_file(d / "t.toml")[0].hash not in (hashes["a"], changed.hash)


def test_missing_or_failing_independent_check_is_never_agreement(tmp_path):
    """Without pytracik (the check returns None) or when it raises, a run records no TRAC-IK verdicts and the report
    shows the check as unavailable, not as 0 disagreements."""
    specs = _specs(tmp_path, 1)

    def boom(scene, grasps):
        raise RuntimeError("solver crashed")

    for name, cc, status in (("none", lambda scene, grasps: None, "unavailable"), ("boom", boom, "error: RuntimeError: solver crashed")):
        out = tmp_path / name
        run_matrix(specs, "fetch", ["sa-ours"], [100], [0], out, backends=dataclasses.replace(FAKES, cross_check=cc), progress=False)
        (rec,) = read_records(out).values()
        assert rec["error"] is None and rec["tracik_status"] == status
        assert rec["tracik_verdicts"] is None and rec["ik_only"] is None and rec["tracik_only"] is None
        s = aggregate([rec], "fetch")
        h = s["headline"]["sa-ours"]
        assert h["tracik_runs"] == 0 and h["reachable_pct_tracik"] is None and h["ik_only"] is None
        assert h["tracik_unavailable_runs"] == 1
        assert "TRAC-IK: not available" in markdown(s)


# -- feasibility labels ---------------------------------------------------------------------------------------------
def _label_plan(scene, planner, steps, n_grasps, seed):
    """s0: only sa-cp at seed 1 returns a force-closure grasp with IK (rank 3); s1: force closure never has IK."""
    CALLS.append((scene.name, planner, scene.sdf, steps, seed))
    good = scene.name == "s0" and planner == "sa-cp" and seed == 1
    gs = [SimpleNamespace(R=1.0, epsilon=0.1 * i, force_closure=(i == 3) if good else (i % 2 == 0), dofs=[0.0],
                          ik=good and i == 3) for i in range(n_grasps)]  # fmt: skip
    return SimpleNamespace(grasps=gs, dropped_in_collision=0)


def _label_ik(scene, grasps):
    return [SimpleNamespace(success=bool(g.ik), q=np.zeros(2), reason="ok" if g.ik else "no_ik") for g in grasps]


def test_feasibility_labels_stop_at_the_first_feasible_grasp_and_resume(tmp_path):
    from reachgrasp.evaluation.feasibility import LabelSettings, label_scenes, read_labels

    specs = _specs(tmp_path, 2)
    be = dataclasses.replace(FAKES, plan=_label_plan, grasp_ik=_label_ik)
    ls = LabelSettings(steps=400, seeds=(0, 1, 2), planners=("reachgrasp", "sa-ours", "sa-ours-embedded", "sa-cp"), quick_steps=None)
    CALLS.clear()
    st = label_scenes(specs, "fetch", tmp_path / "out", ls, backends=be, command="reachgrasp eval --label-feasibility", progress=False)
    assert (st["feasible"], st["infeasible"], st["undecided"]) == (1, 1, 0)
    s0 = [c for c in CALLS if c[0] == "s0"]
    assert len(s0) == 8 and s0[-1][1:] == ("sa-cp", "base", 400, 1)  # stopped at the witness: seed 0 x 4, seed 1 x 4
    assert len([c for c in CALLS if c[0] == "s1"]) == 12  # infeasible: every planner at every seed
    doc = json.loads((tmp_path / "out" / "feasibility.json").read_text())
    assert doc["commands"] == ["reachgrasp eval --label-feasibility"] and doc["settings"]["steps"] == 400
    assert doc["scenes"]["s0"]["witness"] == {"planner": "sa-cp", "seed": 1, "steps": 400, "rank": 3, "epsilon": pytest.approx(0.3)}
    assert doc["scenes"]["s1"]["feasible"] is False and doc["scenes"]["s1"]["plans"] == 12
    assert read_labels(tmp_path / "out", specs) == {"s0": True, "s1": False}
    CALLS.clear()
    st = label_scenes(specs, "fetch", tmp_path / "out", ls, backends=be, progress=False)
    assert st["ran"] == 0 and CALLS == []
    # the cheap first pass (each planner at the first seed, fewer steps) comes before the exhaustive one
    CALLS.clear()
    quick = dataclasses.replace(ls, quick_steps=100, seeds=(1, 2))
    label_scenes(specs[:1], "fetch", tmp_path / "q", quick, backends=be, progress=False)
    assert [c[1::2] for c in CALLS] == [("reachgrasp", 100), ("sa-ours", 100), ("sa-ours", 100), ("sa-cp", 100)]  # embedded: sa-ours
    assert read_labels(tmp_path / "q") == {"s0": True}
    changed = parse_scene_list({"scenes": [_scene(name="s0", object={"mesh": MESH, "pose": [0.9, 0, 0.75, 0, 0, 0, 1]}), _scene(name="s1")]}, tmp_path)
    assert read_labels(tmp_path / "out", changed) == {"s1": False}  # a changed scene's label is stale


def test_feasibility_labels_take_witnesses_from_recorded_runs(tmp_path):
    """A recorded run of the same scene that returned an IK-verified grasp with force closure labels it feasible
    without a search; a run with none, of a changed scene or of another contact model, does not."""
    from reachgrasp.evaluation.feasibility import LabelSettings, label_scenes, read_labels

    specs = _specs(tmp_path, 4)
    out = tmp_path / "out"
    out.mkdir()
    now = {"contact_model": CONTACT_MODEL}
    recs = [{"scene": "s0", "scene_hash": specs[0].hash, "planner": "reachgrasp", "seed": 0, "steps": 400, "error": None,
             "ik_verdicts": [False, True], "fc_verdicts": [True, True], "settings": now},
            {"scene": "s1", "scene_hash": specs[1].hash, "planner": "sa-ours", "seed": 0, "steps": 400, "error": None,
             "ik_verdicts": [True, False], "fc_verdicts": [False, True], "settings": now},
            {"scene": "s2", "scene_hash": "stale", "planner": "sa-ours", "seed": 0, "steps": 400, "error": None,
             "ik_verdicts": [True], "fc_verdicts": [True], "settings": now},
            {"scene": "s3", "scene_hash": specs[3].hash, "planner": "sa-ours", "seed": 0, "steps": 400, "error": None,
             "ik_verdicts": [True], "fc_verdicts": [True], "settings": {"n_grasps": 20}}]  # the earlier model
    (out / "runs.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    be = dataclasses.replace(FAKES, plan=_label_plan, grasp_ik=_label_ik)
    ls = LabelSettings(steps=400, seeds=(0,), planners=("sa-ours",), quick_steps=None)
    CALLS.clear()
    label_scenes(specs, "fetch", out, ls, backends=be, progress=False)
    assert {c[0] for c in CALLS} == {"s1", "s2", "s3"}  # s0 needed no plan
    doc = json.loads((out / "feasibility.json").read_text())
    assert doc["scenes"]["s0"]["witness"] == {"planner": "reachgrasp", "seed": 0, "steps": 400, "rank": 1, "from": "runs.jsonl"}
    assert read_labels(out, specs)["s0"] is True
    assert read_labels(out, specs)["s1"] is False  # the search found none
    # a later run of s1 that returned a feasible grasp overturns the search's "infeasible", without a search
    with (out / "runs.jsonl").open("a") as f:
        f.write(json.dumps({**recs[1], "seed": 3, "ik_verdicts": [True], "fc_verdicts": [True]}) + "\n")
    CALLS.clear()
    st = label_scenes(specs, "fetch", out, ls, backends=be, progress=False)
    assert CALLS == [] and read_labels(out, specs)["s1"] is True and st["overturned"] == 1
    assert json.loads((out / "feasibility.json").read_text())["scenes"]["s1"]["witness"]["seed"] == 3


def test_feasibility_labels_of_another_contact_model_are_not_used(tmp_path):
    """Force closure depends on the contact model: a label made in another one (or in none, the earlier model) is
    neither read nor kept, and the scene is searched again."""
    from reachgrasp.evaluation.feasibility import LABELS_FILE, LabelSettings, label_scenes, read_labels

    specs = _specs(tmp_path, 2)
    out = tmp_path / "out"
    out.mkdir()
    old = {s.name: {"scene": s.name, "scene_hash": s.hash, "feasible": True, "complete": True,
                    "settings": {"steps": 400}} for s in specs}  # fmt: skip
    (out / LABELS_FILE).write_text(json.dumps({"scenes": old}))
    assert read_labels(out, specs) == {}
    assert read_labels(out, specs, contact_model=None) == {"s0": True, "s1": True}
    be = dataclasses.replace(FAKES, plan=_label_plan, grasp_ik=_label_ik)
    CALLS.clear()
    label_scenes(specs, "fetch", out, LabelSettings(steps=400, seeds=(1,), planners=("sa-cp",), quick_steps=None),
                 backends=be, progress=False)  # fmt: skip
    assert {c[0] for c in CALLS} == {"s0", "s1"}
    assert read_labels(out, specs) == {"s0": True, "s1": False}
    labels = json.loads((out / LABELS_FILE).read_text())["scenes"]
    assert all(lab["settings"]["contact_model"] == CONTACT_MODEL for lab in labels.values())


def test_report_targets_over_feasible_scenes_seeds_and_set_comparison():
    from reachgrasp.evaluation.report import compare_sets

    def rec(scene, seed, frac, fc, n_feasible, attempts=1, lift=True):
        return {**_rec("reachgrasp", 10000, seed, scene, frac, attempts, lift), "force_closure": fc, "n_feasible": n_feasible}

    recs = [rec(s, sd, 1.0, 0.9, 20) for s in ("a", "b") for sd in (0, 1, 2)] + [rec("x", sd, 0.0, 0.0, 0, None) for sd in (0, 1, 2)]
    labels = {"a": True, "b": True, "x": False}
    s = aggregate(recs, "fetch", feasibility=labels)
    h = s["headline"]["reachgrasp"]
    assert h["runs"] == 9 and h["seeds"] == [0, 1, 2] and set(h["by_seed"]) == {"0", "1", "2"}
    assert h["reachable_pct"] == pytest.approx(200 / 3) and h["any_feasible_rate"] == pytest.approx(6 / 9)
    f = s["feasibility"]
    assert f["labelled"] and f["feasible_scenes"] == 2 and f["infeasible_scenes"] == ["x"]
    fh = f["feasible_headline"]["reachgrasp"]
    assert fh["runs"] == 6 and fh["reachable_pct"] == 100.0 and fh["force_closure_pct"] == pytest.approx(90.0)
    t = f["targets"]["reachgrasp"]
    assert t["reachable_pct"]["met"] and t["any_feasible_rate"]["met"] and t["plan_attempts"]["met"]
    assert t["force_closure_pct"]["met"] is True and f["infeasible_headline"]["reachgrasp"]["runs"] == 3
    md = markdown(s)
    assert "over feasible scenes" in md and "`x`" in md and "seed 2" in md
    unl = aggregate(recs, "fetch")["feasibility"]
    assert not unl["labelled"] and unl["targets"]["reachgrasp"]["reachable_pct"]["met"] is False  # all scenes
    other = aggregate([rec(sc, 0, 0.9, 0.9, 20) for sc in ("c", "d")] + [rec("y", 0, 0.0, 0.0, 0, None)], "fetch",
                      feasibility={"c": True, "d": True, "y": False})  # fmt: skip
    c = compare_sets(s, other, ("tuning", "report"))["planners"]["reachgrasp"]
    assert c["reachable_pct"]["points"] == pytest.approx(10.0) and c["reachable_pct"]["within"] is False
    assert c["force_closure_pct"]["within"] is True and c["plan_attempts"]["points"] == 0.0
    s["comparison"] = compare_sets(s, other, ("tuning", "report"))
    assert "tuning vs report set" in markdown(s)


def test_report_names_runs_of_an_earlier_contact_model():
    """Force closure depends on the contact model: a planner whose runs were judged in another one is flagged."""
    now = {"contact_model": CONTACT_MODEL}
    recs = [{**_rec("reachgrasp", 10000, 0, "a", 1.0, 1, True), "settings": now},
            {**_rec("sa-ours", 10000, 0, "a", 1.0, 1, True), "settings": {"n_grasps": 20}}]  # fmt: skip
    s = aggregate(recs, "fetch")
    assert s["headline"]["reachgrasp"]["contact_models"] == [CONTACT_MODEL]
    assert s["headline"]["sa-ours"]["contact_models"] == ["point-normal"]
    md = markdown(s)
    assert "Contact model" in md and "`point-normal`" in md and "reachgrasp:" not in md.split("Contact model")[1].split("\n")[0]


def test_feasibility_search_of_infeasible_scenes_again(tmp_path):
    """An 'infeasible' label is only as good as its search: searching again with other seeds turns a scene
    feasible when they find a witness, and otherwise keeps both searches' plans in the label."""
    from reachgrasp.evaluation.feasibility import LABELS_FILE, LabelSettings, label_scenes, read_labels

    specs = _specs(tmp_path, 2)
    out = tmp_path / "out"
    be = dataclasses.replace(FAKES, plan=_label_plan, grasp_ik=_label_ik)
    first = LabelSettings(steps=400, seeds=(0,), planners=("sa-cp",), quick_steps=None)
    label_scenes(specs, "fetch", out, first, backends=be, progress=False)
    assert read_labels(out, specs) == {"s0": False, "s1": False}
    more = LabelSettings(steps=400, seeds=(1,), planners=("sa-cp",), quick_steps=None)
    CALLS.clear()
    label_scenes(specs, "fetch", out, more, backends=be, progress=False)
    assert CALLS == []  # decided labels are not searched again unless asked
    st = label_scenes(specs, "fetch", out, more, backends=be, progress=False, search_infeasible=True)
    assert {c[0] for c in CALLS} == {"s0", "s1"} and st["feasible"] == 1
    assert read_labels(out, specs) == {"s0": True, "s1": False}
    s1 = json.loads((out / LABELS_FILE).read_text())["scenes"]["s1"]
    assert [t["seed"] for t in s1["tried"]] == [0, 1] and s1["plans"] == 2
    assert s1["earlier_settings"][0]["seeds"] == [0] and s1["settings"]["seeds"] == [1]
