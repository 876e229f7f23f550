"""``reachgrasp serve``: registered on the root CLI, bad options are one-line errors with exit code 2."""

from __future__ import annotations

from typer.testing import CliRunner

from reachgrasp.cli import app


def test_serve_help_and_bad_options():
    runner = CliRunner()
    r = runner.invoke(app, ["serve", "--help"])
    assert r.exit_code == 0 and "--data-dir" in r.output
    r = runner.invoke(app, ["serve", "--port", "70000"])
    assert r.exit_code == 2 and "error: --port" in r.output
    r = runner.invoke(app, ["serve", "--workers", "0"])
    assert r.exit_code == 2 and "error: --workers" in r.output
