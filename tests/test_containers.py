"""The container files, without a container engine: the compose file parses and names its services, volumes,
health checks and start conditions; the Dockerfile installs with exactly the README's commands, as a non-root
user, with the kernels compiled at build time into a baked NUMBA_CACHE_DIR."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

yaml = pytest.importorskip("yaml")

ROOT = Path(__file__).resolve().parents[1]


def _dockerfile() -> list[tuple[str, str]]:
    """(instruction, arguments) with line continuations joined and comments dropped."""
    text = re.sub(r"\\\n\s*", " ", (ROOT / "docker" / "Dockerfile").read_text())
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            word, _, rest = line.partition(" ")
            out.append((word.upper(), rest.strip()))
    return out


def _readme_install() -> list[str]:
    text = (ROOT / "README.md").read_text()
    m = re.search(r"### Install for the service and workers\n.*?```bash\n(.*?)```", text, re.S)
    assert m, "README has no 'Install for the service and workers' block"
    return [ln.strip() for ln in m.group(1).splitlines() if ln.strip()]


def test_dockerfile_installs_like_the_readme():
    runs = [args for ins, args in _dockerfile() if ins == "RUN"]
    ours = [r for r in runs if "venv" in r]
    assert not [r for r in runs if r not in ours and ("pip " in r or "reachgrasp warmup" in r)]
    assert [shlex.split(r) for r in ours] == [shlex.split(c) for c in _readme_install()]


def test_dockerfile_user_cache_health_and_commands():
    df = _dockerfile()
    ins = [i for i, _ in df]
    env = " ".join(a for i, a in df if i == "ENV")
    assert "NUMBA_CACHE_DIR=/opt/numba-cache" in env and "REACHGRASP_DATA_DIR=/data" in env
    user_at = ins.index("USER")
    warmup_at = next(k for k, (i, a) in enumerate(df) if i == "RUN" and "reachgrasp warmup" in a)
    assert df[user_at][1] not in ("root", "0") and warmup_at > user_at  # the cache is written as that user
    assert any(i == "RUN" and "useradd" in a for i, a in df)
    health = next(a for i, a in df if i == "HEALTHCHECK")
    assert "/healthz" in health
    assert next(a for i, a in df if i == "CMD") == '["reachgrasp", "serve"]'


def test_compose_stack():
    d = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = d["services"]
    assert set(services) == {"redis", "api", "worker"}
    assert set(d["volumes"]) == {"redis-data", "reachgrasp-data"}
    redis_cmd = services["redis"]["command"]
    joined = " ".join(redis_cmd)
    assert "--appendonly yes" in joined and "--maxmemory-policy volatile-lru" in joined and "--maxmemory" in redis_cmd
    assert "allkeys" not in joined
    assert any(v.startswith("redis-data:") for v in services["redis"]["volumes"])
    for name in ("api", "worker"):
        s = services[name]
        assert s["environment"]["REDIS_URL"].startswith("redis://redis:")
        assert "reachgrasp-data:/data" in s["volumes"]
        assert s["depends_on"]["redis"]["condition"] == "service_healthy"
    assert services["worker"]["command"][:2] == ["reachgrasp", "worker"]
    assert services["api"]["build"]["dockerfile"] == "docker/Dockerfile"
    assert services["worker"]["image"] == services["api"]["image"]  # one image, two commands
    for name in ("redis", "api", "worker"):
        assert services[name]["healthcheck"]["test"], name
    assert "/healthz" in " ".join(services["api"]["healthcheck"]["test"])
    assert "--scale worker=4" in (ROOT / "README.md").read_text()
