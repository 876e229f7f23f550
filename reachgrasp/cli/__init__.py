"""The ``reachgrasp`` command line. Each sub-module registers its commands on the root app.

Heavy imports (pinocchio, coal, numba) happen inside commands, so ``--help`` stays fast.
"""

from __future__ import annotations

import typer

from importlib.metadata import entry_points

from . import reachability, sdf, plan, plots, eval, robot, base, view

app = typer.Typer(
    name="reachgrasp",
    help="Workspace-aware online grasp planning: reachability spaces, reachability SDFs, grasp planning.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

for _module in (reachability, sdf, plan, plots, eval, robot, base, view):
    _module.register(app)

COMMANDS_GROUP = "reachgrasp.commands"
"""Entry-point group through which other packages add commands: ``serve`` (the ``service`` package) and
``worker`` (the ``workers`` package) register themselves there, so the CLI never imports either."""

for _ep in sorted(entry_points(group=COMMANDS_GROUP), key=lambda e: e.name):
    _ep.load()(app)


def _print_version(value: bool) -> None:
    if value:
        from reachgrasp import __version__

        typer.echo(f"reachgrasp {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                 help="Print 'reachgrasp <version>' and exit."),  # fmt: skip
) -> None:
    """Workspace-aware online grasp planning: reachability spaces, reachability SDFs, grasp planning."""


def main() -> None:
    app()
