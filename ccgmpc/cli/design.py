"""The offline commands: ``sets``, ``build`` and ``info``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import typer

from ccgmpc.cli.app import SpecPath, app, fail, load_model
from ccgmpc.cli.render import matrix_table, print_summary, sets_table

if TYPE_CHECKING:
    from ccgmpc.data.artifacts import Artifacts


@app.command()
def sets(
    spec: SpecPath,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Write the projections of X, U, D to this PNG.")
    ] = None,
) -> None:
    """Show the admissible sets X, U, D (eq. 4.4–4.11), A, B and the LQR gain K."""
    from rich.console import Console

    model = load_model(spec)
    console = Console()
    console.print(sets_table(model))
    console.print(matrix_table("A (x⁺ = A x + B u + d)", model.A, model.state_labels))
    console.print(matrix_table("B", model.B, model.input_labels, model.state_labels))
    console.print(
        matrix_table(
            f"K (LQR u = −K x, A_cl = A − B K, ρ(A_cl) = {model.spectral_radius():.4f})",
            model.K,
            model.state_labels,
            model.input_labels,
        )
    )
    if plot is not None:
        from ccgmpc.plotting import figure_sets

        console.print(f"wrote {figure_sets(model, plot)}")


@app.command()
def build(
    spec: SpecPath,
    mode: Annotated[
        Literal["robust", "thesis"],
        typer.Option(help="robust: guarantees under D; thesis: the thesis' nominal sets."),
    ] = "robust",
    cache_dir: Annotated[Path, typer.Option(help="Directory of the HDF5 cache files.")] = Path(
        "cache"
    ),
    force: Annotated[bool, typer.Option(help="Rebuild even if the cache file exists.")] = False,
    compare_finf: Annotated[
        bool,
        typer.Option(
            "--compare-finf",
            help="Note the terminal set's distance to F_∞ (10 001 terms) in the certificate; "
            "costs seconds (add --force if the cache file exists).",
        ),
    ] = False,
    codegen: Annotated[
        bool,
        typer.Option(
            "--codegen/--no-codegen",
            help="Also compile a generated QOCOGEN solver per problem (needs the [codegen] "
            "extra and a C compiler; minutes). Off by default: the dense solver built at "
            "install is faster (docs/performance.md).",
            show_default=False,
        ),
    ] = False,
) -> None:
    """Compute the sets, the certificate and the compiled MPC problems into one HDF5 file.

    The file is cache/<name>-<hash>.h5, named by the spec text, the mode, the
    schema and the package version.  An existing file is reused only if its
    checksum, spec, mode and code fingerprint match (docs/cache.md); otherwise
    the reason is printed and it is rebuilt.  Its path is printed on the last line.
    """
    from rich.console import Console

    from ccgmpc.data.artifacts import CacheError
    from ccgmpc.design.designer import NoRobustDesign
    from ccgmpc.design.spec import SpecError
    from ccgmpc.offline.pipeline import BuildError
    from ccgmpc.offline.pipeline import build as run_build

    console = Console()
    with console.status("build") as status:

        def progress(stage: str, seconds: float | None) -> None:
            if seconds is None:
                status.update(f"{stage} …")
            else:
                console.print(f"[green]✓[/green] {stage:<8} {seconds:9.3f} s")

        try:
            report = run_build(spec, mode, cache_dir, force, progress, compare_finf, codegen)
        except (SpecError, BuildError, CacheError, NoRobustDesign) as err:
            fail(err)
    if report.cache_hit:
        console.print(f"cache hit: {report.path} (spec, mode, code fingerprint and checksum match)")
    elif report.rebuilt_because:
        console.print(f"rebuilt ({report.rebuilt_because})", markup=False, highlight=False)
    print_summary(console, build_facts(report.artifacts))
    if report.codegen:
        console.print(report.codegen, markup=False, highlight=False)
    typer.echo(str(report.path))


def cached_build(spec: Path) -> Path:
    """The robust cache file of ``spec`` in cache/, building it if missing."""
    from ccgmpc.data.artifacts import CacheError
    from ccgmpc.design.designer import NoRobustDesign
    from ccgmpc.design.spec import SpecError
    from ccgmpc.offline.pipeline import BuildError
    from ccgmpc.offline.pipeline import build as run_build

    try:
        report = run_build(spec, "robust", Path("cache"), False)
    except (SpecError, BuildError, CacheError, NoRobustDesign) as err:
        fail(err)
    if report.rebuilt_because:
        typer.echo(f"rebuilt ({report.rebuilt_because})")
    typer.echo(f"{'cache hit' if report.cache_hit else 'built'}: {report.path}")
    return report.path


def cache_file(file: Path) -> Path:
    """``file`` itself, or for a YAML spec (.yaml, .yml) its :func:`cached_build`."""
    return cached_build(file) if file.suffix in (".yaml", ".yml") else file


def build_facts(artifacts: Artifacts) -> dict[str, Any]:
    """The cache file's summary, with the handover tolerance τ_c the runtime will certify
    (``handover.tolerance``; None when the handover is off or no τ_c can be certified: then
    every tick is an MPC tick).  docs/runtime.md, "The handover certificate"."""
    from ccgmpc.data.reader import summary
    from ccgmpc.runtime.handover import lqr_tolerance

    facts = summary(artifacts)
    a, d = artifacts, artifacts.design
    tau = math.nan
    if d.handover.lqr_allowed:
        tau = lqr_tolerance(d.terminal, float(d.handover.tol), a.A, a.B, a.K)
    facts["handover"]["tolerance"] = tau if math.isfinite(tau) else None
    return facts


@app.command()
def info(
    file: Annotated[Path, typer.Argument(help="A cache file written by `ccgmpc build`.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Show what a cache file holds: sets, certificate, problem sizes and build times."""
    import json

    from rich.console import Console

    from ccgmpc.data.artifacts import CacheError
    from ccgmpc.data.reader import read_artifacts
    from ccgmpc.runtime.policy import choose_backend
    from ccgmpc.runtime.polish import compiled_library

    try:
        artifacts = read_artifacts(file)
    except CacheError as err:
        fail(err)
    library, why = compiled_library()
    polish = "compiled (C)" if library is not None else f"numpy ({why})"
    facts = {
        **build_facts(artifacts),
        "backend": choose_backend("auto", artifacts.problems, cache_file=file).note,
        "polish": f"on by default, {polish}",
    }
    if as_json:
        typer.echo(json.dumps({**facts, "path": str(file)}, indent=2, ensure_ascii=False))
        return
    print_summary(Console(), facts)
    typer.echo(f"backend: {facts['backend']}")
    typer.echo(f"polish: {facts['polish']}")
    typer.echo(str(file))
