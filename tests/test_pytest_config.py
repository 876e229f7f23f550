"""The test run itself: a hung test fails (pytest-timeout) instead of stalling, and an import bug in the project is
a failure, not a skip."""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_default_timeout_is_set(pytestconfig: pytest.Config) -> None:
    assert float(pytestconfig.getini("timeout")) > 0
    assert pytestconfig.getini("timeout_method") == "signal"


def test_a_hanging_test_fails_and_the_run_goes_on(tmp_path: Path) -> None:
    (tmp_path / "test_hang.py").write_text(textwrap.dedent(
        """
        import subprocess, sys, time

        def test_sleeps():
            time.sleep(120)

        def test_waits_on_a_child():
            subprocess.run([sys.executable, "-c", "import time; time.sleep(120)"])

        def test_after():
            pass
        """
    ))  # fmt: skip
    # the project's settings (method, plugins), with a short timeout so this test stays quick
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-c", str(ROOT / "pyproject.toml"),
           "--rootdir", str(tmp_path), "-o", "timeout=2", str(tmp_path / "test_hang.py")]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=100)
    assert r.returncode == 1, r.stdout[-3000:] + r.stderr[-2000:]
    assert "2 failed, 1 passed" in r.stdout and r.stdout.count("Timeout (>2.0s)") >= 2, r.stdout[-3000:]


def test_tests_do_not_skip_on_project_import_errors() -> None:
    """``pytest.importorskip`` is for optional third-party packages; the project's own modules are imported plainly."""
    offenders = []
    for path in sorted((ROOT / "tests").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", None)) == "importorskip"
                    and node.args and isinstance(node.args[0], ast.Constant)
                    and str(node.args[0].value).split(".")[0] == "reachgrasp"):
                offenders.append(f"{path.name}:{node.lineno}")
    assert not offenders, offenders
