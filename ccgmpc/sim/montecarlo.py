"""Monte Carlo campaigns: many closed-loop runs of one compiled controller.

A campaign runs :func:`~ccgmpc.sim.linear.simulate` from ``runs`` start states
and condenses the outcome into one :class:`RunRecord` per run and a
:class:`Summary` computed from those records alone.

**Determinism.**  Run i draws everything (its start state, then its
disturbances) from ``numpy.random.default_rng(SeedSequence(seed).spawn(runs)[i])``,
i.e. from ``SeedSequence(seed, spawn_key=(i,))``, so run i is reproducible on
its own and the records do not depend on the number of workers or the order
in which runs finish.  Only the solver wall times differ between repetitions;
they are excluded from record and summary equality.

**Workers.**  ``executor="local"`` uses a
:class:`concurrent.futures.ProcessPoolExecutor` (``spawn`` context) with
``workers`` processes, or the calling process itself when ``workers == 1``.
``executor="dask"`` submits the same tasks to a Dask distributed cluster: the
one at ``scheduler``, or a fresh local one with ``workers`` single-threaded
processes.  Tasks carry only the cache path and the run's seed; each worker
thread loads the :class:`~ccgmpc.runtime.Controller` once and keeps it, keyed
by the file's path and modification time (a controller holds solver state, so
threads never share one).  The file must be readable at the same path on every
worker.

**Start kinds.**  ``boundary``, ``interior`` and ``terminal`` are those of
:func:`~ccgmpc.sim.linear.start_state` (``boundary`` is the support point of
the region of attraction S_J in a random direction, as the thesis samples).
``outside`` pushes that support point x* outwards, c₀ + (1 + OUTSIDE_PUSH)(x* − c₀)
with c₀ the region's central point: a point strictly outside S_J, where no
guarantee applies and fallback ticks are expected.

Only numpy, the runtime and the simulation are imported; no cvxpy.
"""

from __future__ import annotations

import csv
import json
import multiprocessing
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from ccgmpc.runtime import Controller
from ccgmpc.sim.linear import DISTURBANCES, DisturbanceKind, simulate, start_state

StartKind = Literal["boundary", "interior", "terminal", "outside"]
ExecutorKind = Literal["local", "dask"]
STARTS: tuple[StartKind, ...] = ("boundary", "interior", "terminal", "outside")
EXECUTORS: tuple[ExecutorKind, ...] = ("local", "dask")
OUTSIDE_PUSH = 0.05
"""``outside`` starts lie this fraction of (x* − c₀) beyond the boundary point x*."""

Progress = Callable[[int, int], None]
"""Called as ``progress(done, total)`` each time a run finishes."""


@dataclass(frozen=True)
class RunRecord:
    """The outcome of one closed-loop run.

    ``reached_at`` is the first tick with x ∈ X_0 (None if never within
    ``steps``).  ``violations`` counts the ticks with x ∉ X or u ∉ U (plus one
    if the final state is outside X).  ``fallback_ticks`` counts the ticks on
    which no problem was solved; ``infeasible_ticks`` the ticks on which the
    index rule's first-choice problem was not solved (recovered by the ladder
    or fallen back).  ``solve_times`` are the solver wall times in seconds of
    the MPC and fallback ticks (LQR ticks solve nothing); they are not compared.
    """

    run: int
    seed: int
    start: StartKind
    disturbance: DisturbanceKind
    steps: int
    x0: tuple[float, ...]
    reached_at: int | None
    violations: int
    fallback_ticks: int
    infeasible_ticks: int
    last_status: str
    solve_times: tuple[float, ...] = field(compare=False, repr=False)

    @property
    def max_solve_time(self) -> float | None:
        """The longest solver time of the run, in s (None without a solve)."""
        return max(self.solve_times) if self.solve_times else None

    @property
    def p50_solve_time(self) -> float | None:
        """The median solver time of the run, in s (None without a solve)."""
        return float(np.median(self.solve_times)) if self.solve_times else None


@dataclass(frozen=True)
class Summary:
    """Counts over a campaign's records.

    ``runs_*`` count the runs with at least one such tick, the unprefixed names
    the ticks summed over all runs.  Ticks to reach X_0 are over the runs that
    reached it (None if none did).  Solve-time percentiles pool the
    ``solve_ticks`` timed ticks of all runs (None if there are none); they are
    wall times and excluded from equality.
    """

    runs: int
    reached: int
    runs_infeasible: int
    infeasible_ticks: int
    runs_violating: int
    violations: int
    runs_fallback: int
    fallback_ticks: int
    ticks_to_reach_median: float | None
    ticks_to_reach_max: int | None
    solve_ticks: int
    solve_time_p50: float | None = field(compare=False)
    solve_time_p99: float | None = field(compare=False)

    @classmethod
    def from_records(cls, records: list[RunRecord]) -> Summary:
        """The summary of ``records`` (nothing else is consulted)."""
        reach = [r.reached_at for r in records if r.reached_at is not None]
        times = np.array([t for r in records for t in r.solve_times])
        return cls(
            runs=len(records),
            reached=len(reach),
            runs_infeasible=sum(r.infeasible_ticks > 0 for r in records),
            infeasible_ticks=sum(r.infeasible_ticks for r in records),
            runs_violating=sum(r.violations > 0 for r in records),
            violations=sum(r.violations for r in records),
            runs_fallback=sum(r.fallback_ticks > 0 for r in records),
            fallback_ticks=sum(r.fallback_ticks for r in records),
            ticks_to_reach_median=float(np.median(reach)) if reach else None,
            ticks_to_reach_max=max(reach) if reach else None,
            solve_ticks=times.size,
            solve_time_p50=float(np.percentile(times, 50)) if times.size else None,
            solve_time_p99=float(np.percentile(times, 99)) if times.size else None,
        )


@dataclass(frozen=True)
class Settings:
    """What a campaign was asked to do; ``workers`` is None when a Dask scheduler's
    cluster supplies them."""

    path: str
    runs: int
    seed: int
    start: StartKind
    disturbance: DisturbanceKind
    steps: int
    workers: int | None
    executor: ExecutorKind
    scheduler: str | None


@dataclass(frozen=True)
class Campaign:
    """The records of a campaign in run order, their summary, and its wall time in s."""

    records: list[RunRecord]
    summary: Summary
    settings: Settings
    wall_time: float

    def write(self, out_dir: str | Path) -> tuple[Path, Path]:
        """Write ``runs.csv`` (one row per run) and ``summary.json`` into ``out_dir``.

        Times are in seconds, floats are written with ``repr`` (exact round trip),
        missing values as empty cells (CSV) or null (JSON).  The ``solve_times_s``
        column lists a run's solver times separated by spaces.
        """
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        csv_path, json_path = out / "runs.csv", out / "summary.json"
        n_x = len(self.records[0].x0) if self.records else 0
        header = [
            "run", "seed", "start", "disturbance", "steps", *(f"x0_{i}" for i in range(n_x)),
            "reached_at", "violations", "fallback_ticks", "infeasible_ticks",
            "max_solve_time_s", "p50_solve_time_s", "last_status", "solve_times_s",
        ]  # fmt: skip
        with csv_path.open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(header)
            for r in self.records:
                writer.writerow(
                    [
                        r.run, r.seed, r.start, r.disturbance, r.steps, *map(repr, r.x0),
                        _cell(r.reached_at), r.violations, r.fallback_ticks, r.infeasible_ticks,
                        _cell(r.max_solve_time), _cell(r.p50_solve_time), r.last_status,
                        " ".join(map(repr, r.solve_times)),
                    ]
                )  # fmt: skip
        document = {
            "settings": asdict(self.settings),
            "wall_time_s": self.wall_time,
            "runs_per_s": self.summary.runs / self.wall_time if self.wall_time > 0 else None,
            "summary": asdict(self.summary),
        }
        json_path.write_text(json.dumps(document, indent=2) + "\n")
        return csv_path, json_path


def _cell(value: float | None) -> str:
    return "" if value is None else repr(value)


# One Controller per (worker thread, file path, file mtime); see the module docstring.
_local = threading.local()


def load_controller(path: str) -> Controller:
    """The calling thread's Controller for the cache file at ``path``, loaded on first use."""
    cache: dict[tuple[str, int], Controller] = _local.__dict__.setdefault("controllers", {})
    key = (path, os.stat(path).st_mtime_ns)
    if key not in cache:
        cache.clear()
        cache[key] = Controller.load(path)
    return cache[key]


def start_point(controller: Controller, kind: StartKind, rng: np.random.Generator) -> np.ndarray:
    """A start state of the given kind (module docstring), drawn from ``rng``."""
    if kind != "outside":
        return start_state(controller, kind, rng)
    region = controller.sequence[controller.sequence_length]
    direction = rng.standard_normal(controller.n_x)
    x_star = region.support_point(direction / np.linalg.norm(direction))
    centre = region.center_point()
    return centre + (1.0 + OUTSIDE_PUSH) * (x_star - centre)


def run_one(
    path: str,
    run: int,
    seed: int,
    seq: np.random.SeedSequence,
    start: StartKind,
    disturbance: DisturbanceKind,
    steps: int,
) -> RunRecord:
    """Run ``run`` of a campaign with its seed sequence ``seq``; executed on a worker."""
    controller = load_controller(path)
    rng = np.random.default_rng(seq)
    x0 = start_point(controller, start, rng)
    traj = simulate(controller, x0, steps, disturbance, rng)
    first_choice_failed = sum(
        r.mode == "fallback" or (r.mode == "mpc" and r.index != controller.index_for_tick(r.k))
        for r in traj.records
    )
    return RunRecord(
        run=run,
        seed=seed,
        start=start,
        disturbance=disturbance,
        steps=steps,
        x0=tuple(float(v) for v in x0),
        reached_at=traj.reached_terminal_at,
        violations=traj.violations,
        fallback_ticks=traj.infeasible_ticks,
        infeasible_ticks=first_choice_failed,
        last_status=traj.records[-1].status if traj.records else "",
        solve_times=tuple(float(t) for t in traj.solve_times),
    )


def default_workers() -> int:
    """The number of CPU cores this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def run_campaign(
    path: str | Path,
    runs: int = 100,
    seed: int = 0,
    start: StartKind = "boundary",
    disturbance: DisturbanceKind = "random",
    steps: int = 40,
    workers: int | None = None,
    executor: ExecutorKind = "local",
    scheduler: str | None = None,
    progress: Progress | None = None,
) -> Campaign:
    """Run a campaign of ``runs`` closed-loop runs of the controller in the cache file ``path``.

    ``workers`` defaults to all cores; with ``scheduler`` (Dask only) the
    cluster's own workers are used.  Raises ValueError for bad arguments or a
    missing file and :class:`ccgmpc.data.artifacts.CacheError` (a ValueError) for a file
    the cache refuses, both in the calling process before any worker starts;
    errors inside a run propagate.
    """
    if runs < 1 or steps < 1:
        raise ValueError(f"runs and steps must be positive, got runs={runs}, steps={steps}")
    if seed < 0:
        raise ValueError(f"seed must be non-negative, got {seed}")
    if start not in STARTS:
        raise ValueError(f"start must be one of {STARTS}, got {start!r}")
    if disturbance not in DISTURBANCES:
        raise ValueError(f"disturbance must be one of {DISTURBANCES}, got {disturbance!r}")
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    if scheduler is not None and executor != "dask":
        raise ValueError("a scheduler address needs executor='dask'")
    n_workers = default_workers() if workers is None else workers
    if n_workers < 1:
        raise ValueError(f"workers must be positive, got {workers}")
    file = str(Path(path).resolve())
    if not Path(file).is_file():
        raise ValueError(f"{path}: no such cache file")
    load_controller(file)
    used = None if scheduler is not None else n_workers
    settings = Settings(file, runs, seed, start, disturbance, steps, used, executor, scheduler)
    tasks = [
        (file, i, seed, seq, start, disturbance, steps)
        for i, seq in enumerate(np.random.SeedSequence(seed).spawn(runs))
    ]
    report = progress or _no_progress

    t0 = time.perf_counter()
    if executor == "local" and n_workers == 1:
        records: list[RunRecord] = []
        for task in tasks:
            records.append(run_one(*task))
            report(len(records), runs)
    else:
        with ExitStack() as stack:
            pool = stack.enter_context(_executor(executor, n_workers, scheduler, stack))
            futures: list[Future[RunRecord]] = [pool.submit(run_one, *task) for task in tasks]
            stack.callback(_cancel, futures)
            for done, future in enumerate(as_completed(futures), start=1):
                future.result()  # a failed run stops the campaign
                report(done, runs)
            records = [f.result() for f in futures]
    wall = time.perf_counter() - t0
    return Campaign(records, Summary.from_records(records), settings, wall)


def _cancel(futures: list[Future[RunRecord]]) -> None:
    """Cancel the runs not yet started (after a failed run; no-op when all are done)."""
    for future in futures:
        future.cancel()


def _no_progress(done: int, total: int) -> None:
    """The default progress callback."""


def _executor(
    kind: ExecutorKind, workers: int, scheduler: str | None, stack: ExitStack
) -> Executor:
    """A process pool, or a Dask client's executor (its client and cluster closed by ``stack``)."""
    if kind == "local":
        return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
    try:
        from distributed import Client, LocalCluster
    except ImportError as err:
        raise ValueError(
            "executor='dask' needs the optional dependency: pip install 'ccgmpc[distributed]'"
        ) from err
    if scheduler is None:
        cluster = stack.enter_context(
            LocalCluster(
                n_workers=workers,
                processes=True,
                threads_per_worker=1,
                host="127.0.0.1",
                dashboard_address=None,
            )
        )
        client = stack.enter_context(Client(cluster))
    else:
        client = stack.enter_context(Client(scheduler))
    return client.get_executor(pure=False)
