"""The ``ccgmpc`` command line: one module per group of commands, all on one typer app."""

from ccgmpc.cli import calibrate, design, export, fly, simulate
from ccgmpc.cli.app import app

__all__ = ["app", "calibrate", "design", "export", "fly", "simulate"]
