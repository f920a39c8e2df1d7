"""The ``export`` command: a build as a self-contained C99 library (docs/export.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ccgmpc.cli.app import app, fail


@app.command()
def export(
    file: Annotated[Path, typer.Argument(help="A cache file of a robust build (`ccgmpc build`).")],
    c: Annotated[
        Path,
        typer.Option("--c", help="Directory to write the C library, its Makefile and example to."),
    ],
    prefix: Annotated[
        str | None,
        typer.Option(
            help="C identifier prefixing every exported name (default: the build's name)."
        ),
    ] = None,
    build: Annotated[
        bool, typer.Option(help="Compile the library there (make) to measure its sizes.")
    ] = True,
) -> None:
    """Write the whole tick (handover, ladder, solver, polish, successor certificate,
    fallback) as C99 with the build's data, and print its flash and RAM sizes."""
    from ccgmpc.export import export_c

    try:
        report = export_c(file, c, prefix=prefix, build=build)
    except ValueError as err:  # a CacheError is one
        fail(err)
    typer.echo(f"wrote {len(report.files)} files to {report.directory} (prefix {report.prefix})")
    typer.echo(f"build: {report.build_id}")
    typer.echo(f"flash: {report.flash} bytes ({report.flash_source})")
    typer.echo(f"RAM: {report.ram} bytes per workspace ({report.ram_source})")
