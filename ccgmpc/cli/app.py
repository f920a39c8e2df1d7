"""The typer application ``ccgmpc`` and what its commands share.

Each command imports what it needs inside its body, so ``ccgmpc --help`` stays
fast and no command pays for cvxpy unless it uses it.  A command reports bad
input as ``error: <one line>`` on stderr with exit code 2.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, NoReturn

import typer

if TYPE_CHECKING:
    from ccgmpc.design.model import Model

app = typer.Typer(
    name="ccgmpc",
    help="Robust MPC for quadrotors with constrained convex generator (CCG) sets.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

SpecPath = Annotated[Path, typer.Argument(help="YAML vehicle spec, e.g. configs/phantom4pro.yaml.")]
CacheOrSpecPath = Annotated[
    Path,
    typer.Argument(
        help="Cache file written by `ccgmpc build` (.h5), or a YAML spec: its robust "
        "build is taken from cache/ (built first if missing)."
    ),
]
"""The FILE argument of the commands that load a controller (see ``cli.design.cache_file``)."""
EXIT_BAD_INPUT = 2
EXIT_VIOLATION = 1

TimeBudget = Annotated[
    str | None,
    typer.Option(
        "--time-budget",
        help="Hard budget of one tick in milliseconds, or inf for none (default: half of Ts).",
    ),
]
"""The --time-budget option of the commands that step a controller."""


def time_budget(text: str | None) -> float | None:
    """Seconds for ``Controller.load(time_budget=…)`` from the --time-budget text (ms);
    None for the default.  A value that is not a positive number of ms exits with code 2."""
    if text is None:
        return None
    try:
        ms = float(text)
    except ValueError:
        ms = float("nan")
    if not ms > 0:
        fail(ValueError(f"--time-budget must be a positive number of ms or inf, got {text!r}"))
    return ms / 1e3


@app.callback(no_args_is_help=True)
def main() -> None:
    """Offline build and online runtime of a precompiled robust MPC (docs/design.md)."""


def load_model(spec_path: Path) -> Model:
    """Load and build the model of ``spec_path``; a bad spec exits with code 2."""
    from ccgmpc.design.model import build_model
    from ccgmpc.design.spec import SpecError, load_spec

    try:
        return build_model(load_spec(spec_path))
    except SpecError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(EXIT_BAD_INPUT) from None


def fail(err: Exception) -> NoReturn:
    """Report ``err`` as one ``error: ...`` line on stderr and exit with code 2."""
    typer.echo(f"error: {' '.join(str(err).split())}", err=True)
    raise typer.Exit(EXIT_BAD_INPUT)
