"""The typer application ``ccgmpc`` and what its commands share.

Each command imports what it needs inside its body, so ``ccgmpc --help`` stays
fast and no command pays for cvxpy unless it uses it.  A command reports bad
input as ``error: <one line>`` on stderr with exit code 2.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(
    name="ccgmpc",
    help="Robust MPC for quadrotors with constrained convex generator (CCG) sets.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

SpecPath = Annotated[Path, typer.Argument(help="YAML vehicle spec, e.g. configs/phantom4pro.yaml.")]
EXIT_BAD_INPUT = 2


@app.callback(no_args_is_help=True)
def main() -> None:
    """Offline build and online runtime of a precompiled robust MPC (docs/design.md)."""
