"""How the solve cost grows with the horizon, the number of horizons and the terminal set.

Usage::

    python scripts/bench_scaling.py [configs/phantom4pro.yaml]
        [--backend portable|generated|both] [--configs N:n_horizons[:terms] ...]
        [--states 20] [--seed 0] [--json docs/bench/bench_scaling.json]

Configurations are (N, n_horizons, terms of Ω_k) around the spec, robust mode.
The full set, :data:`SWEEPS`, is three sweeps: N = 2…10 (n_horizons = 3),
n_horizons = 1…4 (N = 4), and terminal sets Ω_k with k = 2, 10, 40 terms (15, 39
and 129 generators on the Phantom spec; N = 4, n_horizons = 3).  ``--configs``
picks others, e.g. ``--configs 2:3 4:1 4:3:40`` (no third field: the spec's
``terminal_terms``).  In every configuration the largest problem is the one of
index J = N·n_horizons, the first choice at tick 0, and the states are ``--states``
states of S_J: half boundary points pulled in by 1e-6, half interior samples.

``--backend portable`` (the default; all of :data:`SWEEPS`): problem J is compiled,
put in compact form, and solved by Clarabel on the states once in each form, all
in this process: p50/p99 of the solve (``update(b)`` + ``solve()``), iterations
and size (variables × rows); then, on the compact form and the same states, the
compiled dense interior-point solver (:mod:`ccgmpc.runtime.ipm`; its columns stay
empty without the extension): p50/p99 of ``solve(b)``, iterations and n_w, the
unknowns left after the elimination of the equality rows.

``--backend generated`` (by default the configurations of :data:`GENERATED_CONFIGS`:
a compile takes from seconds to minutes per problem index, growing with its size):
each configuration is built as by ``ccgmpc build --codegen`` (one QOCOGEN C solver
per problem index, ``-O1``, two compilers at once) into a temporary cache
directory, removed afterwards.  Two controllers load the file, the generated
backend (``solver="generated"``, Clarabel behind each generated solver) and the
portable one (``solver="clarabel"``), as loaded (``polish`` in the JSON), and step
the same states at tick 0 in this process, taking turns at going first.
Only states where both answer from problem J count.  Reported per backend: step
p50/p99, solve p50 and median iterations; the ratio generated / portable of the
step p50s and the per-state median of step_generated / step_portable; the largest
|Δu(0)| between the two; how often a generated solver handed over to Clarabel;
the compile seconds (sum over indices, longest) from the manifest.  Without
qocogen or a C compiler one line says why, and only the portable column is filled.

``--backend both`` runs both, each on its own default configurations unless
``--configs`` is given.  The load average (1, 5, 15 min) at the start and the end
is printed and written to the JSON: the CPU may be shared.  The garbage collector
is off while timing.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import clarabel
import numpy as np
import scipy.sparse as sp
from rich.console import Console
from rich.table import Table

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_step import stats

from ccgmpc.data.conic import ConicProblem, clarabel_cones, clarabel_settings
from ccgmpc.data.documents import load_yaml_document
from ccgmpc.design.designer import make_design
from ccgmpc.design.model import build_model
from ccgmpc.design.spec import MAX_BYTES, MAX_DEPTH, SpecError, load_spec
from ccgmpc.offline import compile as cc
from ccgmpc.offline.compact import compact
from ccgmpc.runtime.ipm import DenseIPM
from ccgmpc.runtime.ipm import compiled_library as ipm_library

Config = tuple[int, int, int | None]
"""(N, n_horizons, terms of Ω_k); ``None`` terms: the spec's own."""

SWEEPS: list[tuple[str, int, int, int | None]] = (
    [("N", n, 3, None) for n in range(2, 11)]
    + [("n_horizons", 4, h, None) for h in range(1, 5)]
    + [("terms", 4, 3, k) for k in (2, 10, 40)]
)
GENERATED_CONFIGS: tuple[Config, ...] = (
    (2, 3, None),
    (4, 3, None),
    (6, 3, None),
    (4, 1, None),
    (4, 2, None),
)
"""The generated sweep's default: N ∈ {2, 4, 6} at n_horizons = 3, n_horizons ∈ {1, 2, 3}
at N = 4; 48 problem indices to compile, most of the time in the 18 of N = 6."""
BACKENDS = ("portable", "generated", "both")


def parse_config(text: str) -> Config:
    """``"N:n_horizons"`` or ``"N:n_horizons:terms"`` as a :data:`Config`."""
    parts = text.split(":")
    try:
        values = [int(p) for p in parts]
    except ValueError:
        values = []
    if len(values) not in (2, 3) or min(values) < 1:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not N:n_horizons or N:n_horizons:terms with positive integers"
        )
    return values[0], values[1], values[2] if len(values) == 3 else None


def sweep_label(config: Config) -> str:
    """The sweeps of :data:`SWEEPS` that contain ``config`` (``"/"``-joined), else ``custom``."""
    names = [s for s, *rest in SWEEPS if tuple(rest) == config]
    return "/".join(dict.fromkeys(names)) or "custom"


def codegen_missing() -> str | None:
    """``None`` when generated solvers can be built here, else the one-line reason."""
    from ccgmpc.offline.codegen import codegen_available

    return codegen_available()


def load_average() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def _states(S: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    centre = S.center_point()
    boundary = [S.support_point(d) for d in rng.normal(size=(n - n // 2, S.dim))]
    return np.vstack([S.sample(n // 2, rng), *(p + 1e-6 * (centre - p) for p in boundary)])


def _timed(problem: ConicProblem, states: np.ndarray, solve: Any) -> dict[str, float]:
    """p50/p99 (ms) and median iterations of ``solve(b) -> iterations`` over the states."""
    times, iters = [], []
    gc.disable()
    try:
        for x in states:
            b = problem.b(x)
            t0 = time.perf_counter()
            iters.append(solve(b))
            times.append(time.perf_counter() - t0)
    finally:
        gc.enable()
    ms = np.asarray(times) * 1e3
    return {
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "iterations_median": float(np.median(iters)),
    }


def _time(problem: ConicProblem, states: np.ndarray) -> dict[str, float]:
    """Clarabel's ``update(b)`` + ``solve()`` on the states, and the problem's size."""
    solver = clarabel.DefaultSolver(
        sp.triu(problem.P, format="csc"), problem.q, problem.A, problem.b0,
        clarabel_cones(problem.cones), clarabel_settings(),
    )  # fmt: skip

    def solve(b: np.ndarray) -> int:
        solver.update(b=b)
        return int(solver.solve().iterations)

    figures = _timed(problem, states, solve)
    return {**figures, "variables": problem.n_variables, "rows": problem.n_rows}


def _time_ipm(problem: ConicProblem, states: np.ndarray) -> dict[str, float] | None:
    """The compiled dense interior-point solver's ``solve(b)`` on the states, and its
    number of unknowns n_w; None when the extension is missing."""
    if ipm_library()[0] is None:
        return None
    solver = DenseIPM(problem)
    return {**_timed(problem, states, lambda b: solver.solve(b)[3]), "unknowns": solver.unknowns}


def run(
    spec_path: Path,
    n_states: int,
    seed: int,
    sweeps: Sequence[tuple[str, int, int, int | None]] = SWEEPS,
) -> list[dict[str, Any]]:
    """The portable sweep: one record per configuration of ``sweeps``."""
    spec = load_spec(spec_path)
    rng = np.random.default_rng(seed)
    out = []
    for sweep, N, h, k in sweeps:
        controller = spec.controller.model_copy(update={"N": N, "n_horizons": h})
        model = build_model(spec.model_copy(update={"controller": controller}))
        design = make_design(model, mode="robust", terms=k)
        member = cc.family(model, design)[-1]
        original = cc.compile_problem(
            cc.mpc_problem(model, member.stage_sets), member.index, member.role
        )
        small = compact(original, model.A, model.B, model.U, member.stage_sets).problem
        states = _states(member.region, n_states, rng)
        out.append(
            {
                "sweep": sweep,
                "N": N,
                "n_horizons": h,
                "terminal_generators": design.terminal.n_generators,
                "index": member.index,
                "original": _time(original, states),
                "compact": _time(small, states),
                "ipm": _time_ipm(small, states),
            }
        )
    return out


def write_spec(spec_path: Path, config: Config, directory: Path) -> Path:
    """The spec at ``spec_path`` with N, n_horizons (and terminal_terms) of ``config``,
    written to ``directory`` as JSON (a YAML 1.2 document)."""
    data = load_yaml_document(
        spec_path, name=spec_path.stem, max_bytes=MAX_BYTES, max_depth=MAX_DEPTH,
        error_cls=SpecError,
    )  # fmt: skip
    N, h, k = config
    data["controller"] = {**data["controller"], "N": N, "n_horizons": h}
    if k is not None:
        data["controller"]["terminal_terms"] = k
    data.pop("name", None)
    out = directory / f"scaling-N{N}-h{h}-k{k or 'spec'}.yaml"
    out.write_text(json.dumps(data))
    return out


def _backend_figures(steps: list[Any]) -> dict[str, Any]:
    step = stats([r.step_time for r in steps])
    return {
        "step_ms": step,
        "solve_ms": stats([r.solve_time for r in steps]),
        "iterations_median": float(np.median([r.iterations for r in steps])),
    }


def time_controllers(
    portable: Any, fast: Any | None, n_states: int, rng: np.random.Generator
) -> dict[str, Any]:
    """Step ``portable`` and ``fast`` (``None``: portable only) on the same ``n_states``
    states of S_J at tick 0, in turns, and the figures of the module docstring."""
    from ccgmpc.sim.linear import start_state

    J = portable.sequence_length
    kinds = ["boundary"] * (n_states - n_states // 2) + ["interior"] * (n_states // 2)
    states = [start_state(portable, kind, rng, index=J) for kind in kinds]
    controllers = [c for c in (portable, fast) if c is not None]
    for x in states[:2]:
        for c in controllers:
            c.step(x, 0)
    pairs: list[list[Any]] = []
    gc.disable()
    try:
        for i, x in enumerate(states):
            order = controllers if i % 2 == 0 else controllers[::-1]
            results = {id(c): c.step(x, 0) for c in order}
            row = [results[id(c)] for c in controllers]
            if all(r.mode == "mpc" and r.index == J for r in row):
                pairs.append(row)
    finally:
        gc.enable()
    out: dict[str, Any] = {"states": len(states), "compared": len(pairs)}
    if not pairs:
        return out
    out["portable"] = _backend_figures([p[0] for p in pairs])
    if fast is None:
        return out
    gen = [p[1] for p in pairs]
    out["generated"] = {
        **_backend_figures(gen),
        "handed_to_clarabel": sum("(Clarabel;" in r.status for r in gen),
    }
    out["ratio_step_p50"] = out["generated"]["step_ms"]["p50"] / out["portable"]["step_ms"]["p50"]
    out["ratio_step_median_per_state"] = float(
        np.median([g.step_time / p.step_time for p, g in pairs])
    )
    out["max_du0"] = max(float(np.abs(g.u - p.u).max()) for p, g in pairs)
    return out


def run_generated(
    spec_path: Path,
    configs: Sequence[Config],
    n_states: int,
    seed: int,
    console: Console,
) -> tuple[list[dict[str, Any]], str | None]:
    """The generated sweep (module docstring): one record per configuration and the
    reason the generated column is empty (``None`` when it is not)."""
    from ccgmpc.data.codegen_layout import MANIFEST, codegen_dir
    from ccgmpc.offline.pipeline import build
    from ccgmpc.runtime import Controller

    missing = codegen_missing()
    if missing is not None:
        console.print(f"generated backend skipped: {missing}", soft_wrap=True, markup=False)
    rng = np.random.default_rng(seed)
    out = []
    for config in configs:
        N, h, k = config
        with tempfile.TemporaryDirectory(prefix="ccgmpc-scaling-") as tmp:
            spec_file = write_spec(spec_path, config, Path(tmp))
            t0 = time.perf_counter()
            report = build(spec_file, "robust", Path(tmp) / "cache", codegen=missing is None)
            build_s = time.perf_counter() - t0
            portable = Controller.load(report.path, solver="clarabel")
            fast = None
            note = "not built"
            compile_s: list[float] = []
            if missing is None:
                fast = Controller.load(report.path, solver="generated")
                note = fast.backend_note
                if fast.solver != "generated":
                    console.print(f"N={N} n_horizons={h}: generated backend not used: {note}")
                    fast = None
                else:
                    manifest = json.loads((codegen_dir(report.path) / MANIFEST).read_text())
                    compile_s = [e["compile_seconds"] for e in manifest["libraries"]]
            problem = portable.problems[portable.sequence_length]
            record = {
                "sweep": sweep_label(config),
                "N": N,
                "n_horizons": h,
                "terms": k,
                "terminal_generators": portable.terminal.n_generators,
                "index": problem.index,
                "variables": problem.n_variables,
                "rows": problem.n_rows,
                "indices": len(portable.problems),
                "build_seconds": round(build_s, 1),
                "codegen": report.codegen,
                "backend_note": note,
                "polish": portable.polish,
                "compile_seconds_sum": round(sum(compile_s), 1) if compile_s else None,
                "compile_seconds_max": round(max(compile_s), 1) if compile_s else None,
                **time_controllers(portable, fast, n_states, rng),
            }
            del portable, fast
        out.append(record)
        console.print(
            f"N={N} n_horizons={h} terms={k or 'spec'}: built in {build_s:.0f} s "
            f"({record['codegen'] or 'no codegen'})"
        )
    return out, missing


def render(records: list[dict[str, Any]], console: Console) -> None:
    table = Table(title="Solve of the largest problem: Clarabel original vs compact, dense IPM")
    for col in ("sweep", "N", "n_h", "gens", "size orig", "size compact",
                "p50 orig", "p50 compact", "p99 compact", "its compact", "ratio p50",
                "n_w", "p50 ipm", "p99 ipm", "its ipm"):  # fmt: skip
        table.add_column(col, justify="right")
    for r in records:
        o, c, d = r["original"], r["compact"], r.get("ipm")
        dense = ["—"] * 4 if d is None else [
            str(d["unknowns"]), f"{d['p50_ms']:.3f}", f"{d['p99_ms']:.3f}",
            f"{d['iterations_median']:.0f}",
        ]  # fmt: skip
        table.add_row(
            r["sweep"], str(r["N"]), str(r["n_horizons"]), str(r["terminal_generators"]),
            f"{o['variables']}×{o['rows']}", f"{c['variables']}×{c['rows']}",
            f"{o['p50_ms']:.3f}", f"{c['p50_ms']:.3f}", f"{c['p99_ms']:.3f}",
            f"{c['iterations_median']:.0f}", f"{o['p50_ms'] / c['p50_ms']:.2f}×", *dense,
        )  # fmt: skip
    console.print(table)


def _cells(figures: dict[str, Any] | None) -> list[str]:
    if figures is None:
        return ["—"] * 3
    s = figures["step_ms"]
    return [f"{figures['iterations_median']:.0f}", f"{s['p50']:.3f}", f"{s['p99']:.3f}"]


def render_generated(records: list[dict[str, Any]], console: Console) -> None:
    table = Table(
        title="Controller.step from S_J at tick 0, generated (QOCOGEN) vs portable (Clarabel)"
    )
    for col in ("N", "n_h", "gens", "J", "size", "states", "compile s",
                "its port", "p50 port", "p99 port", "its gen", "p50 gen", "p99 gen",
                "gen/port p50", "max|Δu0|", "to Clarabel"):  # fmt: skip
        table.add_column(col, justify="right")
    for r in records:
        gen = r.get("generated")
        compile_s = (
            f"{r['compile_seconds_sum']:.0f} (≤{r['compile_seconds_max']:.0f})"
            if r["compile_seconds_sum"] is not None
            else "—"
        )
        table.add_row(
            str(r["N"]), str(r["n_horizons"]), str(r["terminal_generators"]), str(r["index"]),
            f"{r['variables']}×{r['rows']}", f"{r['compared']}/{r['states']}", compile_s,
            *_cells(r.get("portable")), *_cells(gen),
            f"{r['ratio_step_p50']:.2f}×" if gen else "—",
            f"{r['max_du0']:.1e}" if gen else "—",
            str(gen["handed_to_clarabel"]) if gen else "—",
        )  # fmt: skip
    console.print(table)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("spec", type=Path, nargs="?", default=Path("configs/phantom4pro.yaml"))
    parser.add_argument("--backend", choices=BACKENDS, default="portable")
    parser.add_argument(
        "--configs",
        type=parse_config,
        nargs="+",
        default=None,
        metavar="N:n_horizons[:terms]",
        help="configurations to run (default: every sweep for portable, "
        "N:n_horizons = 2:3 4:3 6:3 4:1 4:2 for generated)",
    )
    parser.add_argument("--states", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    console = Console(width=max(Console().width, 180))
    configs = None if args.configs is None else list(dict.fromkeys(args.configs))
    result: dict[str, Any] = {
        "command": ["scripts/bench_scaling.py", *(sys.argv[1:] if argv is None else argv)],
        "spec": str(args.spec),
        "states": args.states,
        "seed": args.seed,
        "load_average_start": load_average(),
    }
    console.print(f"load average (1, 5, 15 min): {result['load_average_start']}")
    if args.backend in ("portable", "both"):
        sweeps = SWEEPS if configs is None else [(sweep_label(c), *c) for c in configs]
        result["portable"] = run(args.spec, args.states, args.seed, sweeps)
        render(result["portable"], console)
    if args.backend in ("generated", "both"):
        chosen = list(GENERATED_CONFIGS) if configs is None else configs
        records, missing = run_generated(args.spec, chosen, args.states, args.seed, console)
        result["generated"] = records
        result["generated_skipped"] = missing
        render_generated(records, console)
    result["load_average_end"] = load_average()
    console.print(f"load average at the end: {result['load_average_end']}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return result


if __name__ == "__main__":
    main()
