"""The ``reachgrasp`` command line. Each sub-module registers its commands on the root app.

Heavy imports (pinocchio, coal, numba) happen inside commands, so ``--help`` stays fast.
"""

from __future__ import annotations

import typer

from . import reachability, sdf, plan, plots, eval, robot

app = typer.Typer(
    name="reachgrasp",
    help="Workspace-aware online grasp planning: reachability spaces, reachability SDFs, grasp planning.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

for _module in (reachability, sdf, plan, plots, eval, robot):
    _module.register(app)


def main() -> None:
    app()
