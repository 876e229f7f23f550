"""The workers' Redis pieces without worker processes: the field codec, the single-flight SDF cache (threads
racing on one key, a dead holder's lock, corrupt entries) and the job store's transitions (claim per attempt,
fenced finish, cancel against claim). A private ``redis-server`` per module."""

from __future__ import annotations

import secrets
import threading
import time

import numpy as np
import pytest

pytest.importorskip("redis")
pytest.importorskip("dramatiq")

from .stack import HAVE_REDIS, RedisServer  # noqa: E402

pytestmark = pytest.mark.skipif(not HAVE_REDIS, reason="needs the redis-server executable (apt-get install redis-server; .ci/run installs it)")


@pytest.fixture(scope="module")
def rds(tmp_path_factory):
    s = RedisServer(tmp_path_factory.mktemp("redis-units")).start()
    yield s.client()
    s.stop()


@pytest.fixture(scope="module")
def field():
    from reachgrasp.reachability.grid import GridSpec
    from reachgrasp.reachability.sdf import ReachabilitySDF

    g = GridSpec.from_dict({"mins": [0, 0, 0, -np.pi, -np.pi / 2, -np.pi], "maxs": [0.4, 0.4, 0.4, np.pi, np.pi / 2, np.pi],
                            "steps": [0.1, 0.1, 0.1, np.pi, np.pi / 2, np.pi / 2]})
    rng = np.random.default_rng(0)
    return ReachabilitySDF.from_mask(rng.random(g.shape) > 0.5, g)


def test_codec_round_trip_and_refusals(field):
    from workers.sdf_codec import CorruptField, decode, encode

    data = encode(field)
    back = decode(data)
    assert np.array_equal(back.values, field.values) and np.array_equal(back.mask, field.mask)
    assert back.grid == field.grid
    for bad in (b"", b"garbage", data[: len(data) // 2], data[:-3] + b"xyz"):
        with pytest.raises(CorruptField):
            decode(bad)
    assert b'"version":1' in data
    with pytest.raises(CorruptField):  # a blob of another format version (same length, so only the version)
        decode(data.replace(b'"version":1', b'"version":9', 1))


def _key() -> str:
    return secrets.token_hex(32)


def test_single_flight_builds_once(rds, field):
    from workers.sdf_cache import SDFCache

    key, builds, hits = _key(), [], []
    start = threading.Barrier(4)

    def build():
        builds.append(1)
        time.sleep(0.5)  # long enough for every other thread to find the lock held
        return field

    def run():
        cache = SDFCache(rds, ttl_s=60, lock_s=5)
        start.wait()
        sdf, hit = cache.get_or_build(key, build)
        hits.append(hit)
        assert np.array_equal(sdf.values, field.values)

    ts = [threading.Thread(target=run) for _ in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join(30)
    assert len(builds) == 1 and sorted(hits) == [False, True, True, True]
    assert 0 < rds.pttl(f"rg:sdf:{key}") <= 60_000 and not rds.exists(f"rg:sdf-lock:{key}")


def test_dead_holders_lock_is_taken_over(rds, field):
    from workers.sdf_cache import SDFCache

    key = _key()
    rds.set(f"rg:sdf-lock:{key}", "999", px=800)  # a holder that died without releasing
    t0 = time.monotonic()
    sdf, hit = SDFCache(rds, ttl_s=60, lock_s=5).get_or_build(key, lambda: field)
    assert hit is False and time.monotonic() - t0 >= 0.7
    assert rds.exists(f"rg:sdf:{key}")


def test_stale_holder_cannot_overwrite(rds, field):
    """A holder whose lock expired and was taken over writes nothing (fencing)."""
    from workers.sdf_cache import SDFCache

    key = _key()
    cache = SDFCache(rds, ttl_s=60, lock_s=0.3)
    rds.set(f"rg:sdf-lock:{key}", "other", px=10_000)  # the lock now belongs to someone else
    sdf, hit = cache._build(key, "mine", lambda: field, None)
    assert hit is False and sdf is field
    assert not rds.exists(f"rg:sdf:{key}") and rds.get(f"rg:sdf-lock:{key}") == b"other"


def test_corrupt_entry_is_rebuilt(rds, field):
    from workers.sdf_cache import SDFCache

    key = _key()
    cache = SDFCache(rds, ttl_s=60, lock_s=5)
    rds.set(f"rg:sdf:{key}", b"RGSDF\n not a field", px=60_000)
    before = int(rds.hget("rg:stats", "sdf_corrupt") or 0)
    sdf, hit = cache.get_or_build(key, lambda: field)
    assert hit is False and np.array_equal(sdf.values, field.values)
    assert int(rds.hget("rg:stats", "sdf_corrupt")) == before + 1
    assert cache.get(key) is not None  # the rebuilt entry decodes


def test_store_transitions(rds, tmp_path):
    from workers.datadir import DataDir
    from workers.store import JobStore

    store = JobStore(rds, DataDir(tmp_path))
    jid = "j" + "0" * 15 + "1" + secrets.token_hex(4)
    rec = store.create(jid, "a" * 64, {"steps": 300}, time.time())
    assert rec["status"] == "queued" and (tmp_path / "jobs" / f"{jid}.json").is_file()
    assert store.claim(jid, "w1", 2) == (1, "running")
    assert store.claim(jid, "w2", 2) == (2, "running")  # the message came back: a second attempt
    assert store.finish(jid, 1, "succeeded", {}) is False  # attempt 1 no longer owns the job
    assert store.finish(jid, 2, "succeeded", {"total": 1.0}) is True
    assert store.finish(jid, 2, "failed", {}) is False
    assert store.record(jid)["status"] == "succeeded" and store.claim(jid, "w3", 2) == (0, "succeeded")
    assert store.cancel(jid) == "succeeded"

    q = "j" + "0" * 15 + "2" + secrets.token_hex(4)
    store.create(q, "a" * 64, {}, time.time())
    assert store.cancel(q) == "cancelled" and store.claim(q, "w1", 2)[0] == 0  # cancelled before it ran

    r = "j" + "0" * 15 + "3" + secrets.token_hex(4)
    store.create(r, "a" * 64, {}, time.time())
    assert store.claim(r, "w1", 1) == (1, "running")
    assert store.cancel(r) == "running" and store.stop_requested(r)
    assert store.claim(r, "w2", 1)[0] == -3  # redelivered after a stop request: not run again

    d = "j" + "0" * 15 + "4" + secrets.token_hex(4)
    store.create(d, "a" * 64, {}, time.time())
    assert store.claim(d, "w1", 2)[0] == 1 and store.claim(d, "w2", 2)[0] == 2
    assert store.claim(d, "w3", 2) == (-2, "2") and store.record(d)["attempts"] == 2  # ran twice: no third run
    assert store.page(None, 10)[:4] == [d, r, q, jid]


def test_worker_cli_refuses_bad_input(monkeypatch):
    from typer.testing import CliRunner

    from reachgrasp.cli import app

    runner = CliRunner()
    r = runner.invoke(app, ["worker", "--processes", "0"])
    assert r.exit_code == 2 and "error: --processes" in r.output
    r = runner.invoke(app, ["worker", "--redis-url", "redis://127.0.0.1:1/0"])
    assert r.exit_code == 2 and "error: --redis-url: cannot reach Redis" in r.output
    monkeypatch.setenv("REACHGRASP_SDF_TTL_S", "-5")
    r = runner.invoke(app, ["worker"])
    assert r.exit_code == 2 and "error: REACHGRASP_SDF_TTL_S: must be > 0" in r.output


def test_import_edges():
    """The folders are the layers: workers never imports the API; nothing under reachgrasp/ (its CLI included:
    ``serve`` and ``worker`` come in through entry points) imports service or workers; and the core (reachgrasp/
    without cli/ and evaluation/) imports neither the CLI nor the evaluation."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]

    def imported(path: Path) -> set[str]:
        out: set[str] = set()
        pkg = ".".join(path.relative_to(root).parts[:-1])
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                out |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                out.add(mod)
                out |= {f"{mod}.{a.name}" for a in node.names}
        return out

    def tops(path: Path) -> set[str]:
        return {m.split(".")[0] for m in imported(path)}

    assert not [p.name for p in (root / "workers").rglob("*.py") if "service" in tops(p)]
    pkg = list((root / "reachgrasp").rglob("*.py"))
    assert not [str(p) for p in pkg if tops(p) & {"service", "workers"}]
    core = [p for p in pkg if p.name != "__main__.py"  # `python -m reachgrasp` is the CLI
            and not {"cli", "evaluation"} & set(p.relative_to(root / "reachgrasp").parts)]
    bad = [str(p) for p in core
           if any(m.startswith(("reachgrasp.cli", "reachgrasp.evaluation")) for m in imported(p))]
    assert not bad


def test_idle_workers_load_recently_prepared_meshes(rds, tmp_path, monkeypatch):
    """A mesh prepared by one worker is announced; another worker's warmer loads it while idle (not while it
    runs a job), once."""
    import hashlib
    import json

    import trimesh

    from workers import keys, tasks
    from workers.settings import WorkerSettings

    monkeypatch.setenv("REACHGRASP_CACHE", str(tmp_path / "core"))
    data = tmp_path / "data"
    (data / "meshes").mkdir(parents=True)
    raw = trimesh.creation.box((0.05, 0.06, 0.1)).export(file_type="obj").encode()
    mesh_id = hashlib.sha256(raw).hexdigest()
    (data / "meshes" / f"{mesh_id}.obj").write_bytes(raw)
    (data / "meshes" / f"{mesh_id}.json").write_text(json.dumps({"mesh_id": mesh_id, "format": "obj"}))
    url = f"redis://127.0.0.1:{rds.connection_pool.connection_kwargs['port']}/0"
    monkeypatch.setattr(tasks, "_STATE", {})
    tasks._open(WorkerSettings(redis_url=url, data_dir=data))
    assert tasks.prepare_mesh(mesh_id)["error"] is None  # the first worker
    assert rds.zscore(keys.RECENT_MESHES, mesh_id) is not None
    assert (data / "cache" / "objects" / f"{mesh_id}.json").is_file()

    tasks._STATE["resources"] = None  # another worker process: nothing loaded
    tasks._STATE["info"]["job"] = "busy"
    assert tasks.warm_meshes() == []  # a job is running: no loading beside it
    tasks._STATE["info"]["job"] = None
    assert tasks.warm_meshes() == [mesh_id]
    assert ("service-object", mesh_id) in tasks._resources().objects
    assert tasks.warm_meshes() == []  # held already


def test_write_behind_returns_before_the_write_and_waiters_get_that_build(rds, field):
    """With write_behind the builder has its field before it is in Redis; a concurrent request still waits for
    this build (one build) and a later one hits."""
    from workers import sdf_cache
    from workers.sdf_cache import SDFCache

    key, builds = _key(), []
    gate = threading.Event()
    real = sdf_cache.SDFCache._write

    def slow_write(self, k, token, sdf):
        gate.wait(10)
        real(self, k, token, sdf)

    writer = SDFCache(rds, ttl_s=60, lock_s=5, write_behind=True)
    writer._write = slow_write.__get__(writer)  # type: ignore[method-assign]
    sdf, hit = writer.get_or_build(key, lambda: builds.append(1) or field)
    assert hit is False and sdf is field and not rds.exists(f"rg:sdf:{key}")  # returned before the write
    out = []
    waiter = threading.Thread(target=lambda: out.append(SDFCache(rds, ttl_s=60, lock_s=5).get_or_build(key, lambda: builds.append(2) or field)))
    waiter.start()
    time.sleep(0.3)
    gate.set()
    writer.flush()
    waiter.join(10)
    assert builds == [1] and out and out[0][1] is True
    assert not rds.exists(f"rg:sdf-lock:{key}") and SDFCache(rds).get(key) is not None


def test_a_job_waits_for_another_workers_running_preparation(rds, tmp_path, monkeypatch):
    """While a live worker prepares a mesh, a job needing it waits and then loads it instead of computing it too;
    a preparation whose worker has no heartbeat is not waited for."""
    from workers import keys, tasks
    from workers.settings import WorkerSettings

    data = tmp_path / "data"
    monkeypatch.setattr(tasks, "_STATE", {})
    url = f"redis://127.0.0.1:{rds.connection_pool.connection_kwargs['port']}/0"
    tasks._open(WorkerSettings(redis_url=url, data_dir=data))
    mesh_id = "ab" * 32
    rds.set(keys.preparing(mesh_id), "running:otherhost:1", ex=60)
    assert tasks._wait_for_preparation(mesh_id, limit_s=2) < 0.5  # that worker is not alive: no wait
    rds.set(keys.worker("otherhost:1"), "{}", px=60_000)

    def finish():
        time.sleep(0.6)
        m = data / "cache" / "objects" / f"{mesh_id}.json"
        m.parent.mkdir(parents=True, exist_ok=True)
        m.write_text("{}")
        rds.delete(keys.preparing(mesh_id))

    t = threading.Thread(target=finish)
    t.start()
    waited = tasks._wait_for_preparation(mesh_id, limit_s=10)
    t.join()
    assert 0.5 <= waited < 5


class _Msg:
    def __init__(self, mid: str) -> None:
        self.options = {"redis_message_id": mid}


def test_a_lost_fetch_reply_is_requeued_after_the_outage(tmp_path):
    """The fetch script ran on the server but its reply was lost (simulated: the result is dropped), then Redis
    went away and came back. The broker keeps beating, so Dramatiq's dead-worker requeue never returns the
    messages; the sweeper requeues the one this process does not hold, after two looks, and only then."""
    import redis as redis_lib

    from workers.broker import beat, enqueue, make_broker
    from workers.settings import QUEUE, WorkerSettings
    from workers.stranded import HeldMessages, StrandedSweeper, ack_set_key

    server = RedisServer(tmp_path / "redis").start()
    try:
        broker = make_broker(WorkerSettings(redis_url=server.url, broker_heartbeat_s=1.0), middleware=[])
        held = HeldMessages()
        sweeper = StrandedSweeper(broker, held, QUEUE)
        for i in range(2):
            enqueue(broker, "plan_grasps", (f"job-{i}",))
        fetched = broker.do_fetch(QUEUE, 2)  # the reply "lost": nobody processes these two
        assert len(fetched) == 2
        acks = ack_set_key(broker, QUEUE)
        ids = sorted(m.decode() for m in broker.client.smembers(acks))
        assert len(ids) == 2 and broker.client.llen(f"{broker.namespace}:{QUEUE}") == 0
        held.before_process_message(broker, _Msg(ids[0]))  # one of them is being worked on after all
        assert sweeper.sweep() == [] and sweeper.sweep() == []  # no failure seen: nothing to do

        server.stop()
        with pytest.raises(redis_lib.ConnectionError):
            beat(broker)
        assert broker.client.connection_errors >= 1
        server.start()
        for _ in range(3):  # the broker's own maintenance: this broker is alive, so nothing comes back
            beat(broker)
        assert broker.client.llen(f"{broker.namespace}:{QUEUE}") == 0

        assert sweeper.sweep() == []  # first look
        assert sweeper.sweep() == [ids[1]]  # second look: unheld both times
        assert broker.client.lrange(f"{broker.namespace}:{QUEUE}", 0, -1) == [ids[1].encode()]
        assert [m.decode() for m in broker.client.smembers(acks)] == [ids[0]]
        assert sweeper.sweep() == []  # disarmed until the next failure
        held.after_process_message(broker, _Msg(ids[0]))
        assert held.ids() == set()
    finally:
        server.stop()
