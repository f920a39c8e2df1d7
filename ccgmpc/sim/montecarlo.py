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
worker.  Campaign controllers have a time budget of an hour
(:data:`CAMPAIGN_TIME_BUDGET`), not the runtime's Ts/2: a run's record must not
depend on how busy the machine was.

**Start kinds.**  Those of :func:`~ccgmpc.sim.linear.start_state`: ``boundary``
(the support point of the region of attraction S_J in a random direction, as
the thesis samples), ``interior``, ``terminal``, and ``outside`` (that support
point pushed 5 % outwards: no guarantee applies, fallback ticks are expected).

**Incremental results.**  With ``out``, :func:`run_campaign` writes
``summary.json`` (the settings, marked incomplete) before the first run,
appends each record to ``runs.csv`` as its run finishes (flushed at once), and
at the end, or when interrupted (Ctrl-C) or stopped by a failed run, rewrites
``summary.json`` from the records written so far.  A completed campaign's
``runs.csv`` is rewritten in run order, so it equals :meth:`Campaign.write`.
``resume=True`` continues a campaign in the same directory: the settings
must equal the stored ones (workers, executor and scheduler may differ: they
do not change any record), finished run ids are skipped, and a line cut short
by a kill is dropped.  Because run i depends only on ``SeedSequence(seed,
spawn_key=(i,))``, the resumed campaign's records equal those of an
uninterrupted one.

Only numpy, the runtime and the simulation are imported; no cvxpy.
"""

from __future__ import annotations

import csv
import hashlib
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
from typing import Any, Literal

import numpy as np

from ccgmpc.plant.disturbance import DISTURBANCES, DisturbanceKind
from ccgmpc.runtime import Controller
from ccgmpc.sim.linear import STARTS, StartKind, simulate, start_state

ExecutorKind = Literal["local", "dask"]
EXECUTORS: tuple[ExecutorKind, ...] = ("local", "dask")
RUNS_CSV, SUMMARY_JSON = "runs.csv", "summary.json"
CAMPAIGN_TIME_BUDGET = 3600.0
"""Time budget of a tick in campaigns, in s: large, so that records do not depend on the
machine's load (the solve times are recorded; compare them with the runtime's budget)."""

Progress = Callable[[int, int], None]
"""Called as ``progress(done, total)`` each time a run finishes."""


class CampaignDirError(ValueError):
    """An ``out`` directory that cannot be written, or resumed with these settings."""


@dataclass(frozen=True)
class RunRecord:
    """The outcome of one closed-loop run.

    ``reached_at`` is the first tick with x ∈ X_0 (None if never within
    ``steps``).  ``violations`` counts the ticks with x ∉ X or u ∉ U (plus one
    if the final state is outside X).  ``fallback_ticks`` counts the ticks on
    which no problem was solved; ``first_choice_missed_ticks`` the ticks on
    which the index rule's first-choice problem was not solved (recovered by
    the ladder or fallen back).  ``solve_times`` are the solver wall times in seconds of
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
    first_choice_missed_ticks: int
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
    runs_first_choice_missed: int
    first_choice_missed_ticks: int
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
            runs_first_choice_missed=sum(r.first_choice_missed_ticks > 0 for r in records),
            first_choice_missed_ticks=sum(r.first_choice_missed_ticks for r in records),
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
    cluster supplies them.  ``cache_sha256`` identifies the controller's file."""

    path: str
    runs: int
    seed: int
    start: StartKind
    disturbance: DisturbanceKind
    steps: int
    workers: int | None
    executor: ExecutorKind
    scheduler: str | None
    cache_sha256: str = ""

    def differences(self, other: Settings) -> list[str]:
        """``name: ours vs theirs`` for each field that changes the records."""
        return [
            f"{name} {getattr(self, name)!r} (asked: {getattr(other, name)!r})"
            for name in ("path", "cache_sha256", "runs", "seed", "start", "disturbance", "steps")
            if getattr(self, name) != getattr(other, name)
        ]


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
        n_x = len(self.records[0].x0) if self.records else 0
        csv_path = _write_rows(out / RUNS_CSV, self.records, n_x)
        json_path = _write_summary(out, self.settings, self.records, self.wall_time, True)
        return csv_path, json_path


def _header(n_x: int) -> list[str]:
    return [
        "run", "seed", "start", "disturbance", "steps", *(f"x0_{i}" for i in range(n_x)),
        "reached_at", "violations", "fallback_ticks", "first_choice_missed_ticks",
        "max_solve_time_s", "p50_solve_time_s", "last_status", "solve_times_s",
    ]  # fmt: skip


def _row(r: RunRecord) -> list[object]:
    return [
        r.run, r.seed, r.start, r.disturbance, r.steps, *map(repr, r.x0),
        _cell(r.reached_at), r.violations, r.fallback_ticks, r.first_choice_missed_ticks,
        _cell(r.max_solve_time), _cell(r.p50_solve_time), r.last_status,
        " ".join(map(repr, r.solve_times)),
    ]  # fmt: skip


def _from_row(row: dict[str, str], n_x: int) -> RunRecord:
    """The record of one ``runs.csv`` row (the inverse of :func:`_row`); ValueError if bad."""
    reached = row["reached_at"]
    return RunRecord(
        run=int(row["run"]),
        seed=int(row["seed"]),
        start=row["start"],  # type: ignore[arg-type]
        disturbance=row["disturbance"],  # type: ignore[arg-type]
        steps=int(row["steps"]),
        x0=tuple(float(row[f"x0_{i}"]) for i in range(n_x)),
        reached_at=int(reached) if reached else None,
        violations=int(row["violations"]),
        fallback_ticks=int(row["fallback_ticks"]),
        first_choice_missed_ticks=int(row["first_choice_missed_ticks"]),
        last_status=row["last_status"],
        solve_times=tuple(float(t) for t in row["solve_times_s"].split()),
    )


def _cell(value: float | None) -> str:
    return "" if value is None else repr(value)


def _write_rows(path: Path, records: list[RunRecord], n_x: int) -> Path:
    """Write ``records`` to ``path`` atomically (a temporary file, then a rename)."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(_header(n_x))
        writer.writerows(_row(r) for r in records)
    os.replace(tmp, path)
    return path


def _write_summary(
    out: Path, settings: Settings, records: list[RunRecord], wall: float, complete: bool
) -> Path:
    """Write ``summary.json``: settings, progress, wall time and the summary of ``records``."""
    path = out / SUMMARY_JSON
    document = {
        "settings": asdict(settings),
        "complete": complete,
        "runs_done": len(records),
        "wall_time_s": wall,
        "runs_per_s": len(records) / wall if wall > 0 and records else None,
        "summary": asdict(Summary.from_records(records)) if records else None,
    }
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(document, indent=2) + "\n")
    os.replace(tmp, path)
    return path


class _Results:
    """The ``out`` directory of a campaign: the stored records and the open ``runs.csv``."""

    def __init__(self, out: Path, settings: Settings, n_x: int, resume: bool) -> None:
        self.out, self.settings, self.n_x = out, settings, n_x
        self.records: dict[int, RunRecord] = {}
        self.previous_wall = 0.0
        csv_path = out / RUNS_CSV
        try:
            out.mkdir(parents=True, exist_ok=True)
            if resume:
                self._load()
            elif csv_path.exists():
                raise CampaignDirError(
                    f"{out} already holds a campaign ({csv_path.name}); continue it with "
                    "--resume or choose another --out"
                )
            _write_rows(csv_path, self.ordered(), n_x)
            _write_summary(out, settings, self.ordered(), self.previous_wall, False)
            self._fh = csv_path.open("a", newline="")
        except OSError as err:
            raise CampaignDirError(f"{out}: cannot write ({err.strerror or err})") from None
        self._writer = csv.writer(self._fh)

    def _load(self) -> None:
        summary_path, csv_path = self.out / SUMMARY_JSON, self.out / RUNS_CSV
        if not summary_path.is_file() or not csv_path.is_file():
            raise CampaignDirError(
                f"--resume: {self.out} holds no campaign ({RUNS_CSV} and {SUMMARY_JSON} "
                "are needed); start it without --resume"
            )
        try:
            document = json.loads(summary_path.read_text())
            stored = Settings(**document["settings"])
            wall = float(document.get("wall_time_s") or 0.0)
        except (ValueError, TypeError, KeyError) as err:
            raise CampaignDirError(f"--resume: {summary_path} is unreadable ({err})") from None
        changed = stored.differences(self.settings)
        if changed:
            raise CampaignDirError(
                f"--resume: {self.out} was run with {', '.join(changed)}; use the same "
                "settings or another --out"
            )
        self.previous_wall = wall
        text = csv_path.read_text()
        if text and not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]  # the row a kill cut short
        rows = list(csv.DictReader(text.splitlines()))
        for line, row in enumerate(rows, start=2):
            try:
                record = _from_row(row, self.n_x)
            except (ValueError, KeyError, TypeError) as err:
                raise CampaignDirError(
                    f"--resume: {csv_path} line {line} is not a run record ({err}); "
                    "delete the line or start afresh"
                ) from None
            expected = (self.settings.seed, self.settings.start, self.settings.disturbance)
            if (record.seed, record.start, record.disturbance) != expected or not (
                0 <= record.run < self.settings.runs and record.steps == self.settings.steps
            ):
                raise CampaignDirError(
                    f"--resume: {csv_path} line {line} (run {record.run}) does not belong "
                    "to this campaign; delete the line or start afresh"
                )
            self.records.setdefault(record.run, record)

    def append(self, record: RunRecord) -> None:
        """Store ``record`` and append its row to ``runs.csv`` at once."""
        self.records[record.run] = record
        self._writer.writerow(_row(record))
        self._fh.flush()

    def ordered(self) -> list[RunRecord]:
        """The stored records in run order."""
        return [self.records[i] for i in sorted(self.records)]

    def close(self, wall: float, complete: bool) -> None:
        """Close ``runs.csv`` (rewritten in run order when ``complete``) and write the summary."""
        self._fh.close()
        records = self.ordered()
        if complete:
            _write_rows(self.out / RUNS_CSV, records, self.n_x)
        _write_summary(self.out, self.settings, records, self.previous_wall + wall, complete)


# One Controller per (worker thread, file path, file mtime); see the module docstring.
_local = threading.local()


def load_controller(path: str) -> Controller:
    """The calling thread's Controller for the cache file at ``path``, loaded on first use."""
    cache: dict[tuple[str, int], Controller] = _local.__dict__.setdefault("controllers", {})
    key = (path, os.stat(path).st_mtime_ns)
    if key not in cache:
        cache.clear()
        cache[key] = Controller.load(path, time_budget=CAMPAIGN_TIME_BUDGET)
    return cache[key]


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
    x0 = start_state(controller, start, rng)
    traj = simulate(controller, x0, steps, disturbance, rng)
    return RunRecord(
        run=run,
        seed=seed,
        start=start,
        disturbance=disturbance,
        steps=steps,
        x0=tuple(float(v) for v in x0),
        reached_at=traj.reached_terminal_at,
        violations=traj.violations,
        fallback_ticks=traj.fallback_ticks,
        first_choice_missed_ticks=traj.first_choice_missed_ticks,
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
    out: str | Path | None = None,
    resume: bool = False,
) -> Campaign:
    """Run a campaign of ``runs`` closed-loop runs of the controller in the cache file ``path``.

    ``workers`` defaults to all cores; with ``scheduler`` (Dask only) the
    cluster's own workers are used.  With ``out`` the results are written as
    runs finish, and ``resume`` continues the campaign stored there (module
    docstring).  Raises ValueError for bad arguments or a missing file,
    :class:`CampaignDirError` (a ValueError) for an ``out`` that cannot be
    written or resumed, and :class:`ccgmpc.data.artifacts.CacheError` (a
    ValueError) for a file the cache refuses, all in the calling process
    before any worker starts; errors inside a run, and KeyboardInterrupt,
    propagate after the summary of the finished runs is written.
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
    if resume and out is None:
        raise ValueError("resume needs the campaign's out directory")
    n_workers = default_workers() if workers is None else workers
    if n_workers < 1:
        raise ValueError(f"workers must be positive, got {workers}")
    file = str(Path(path).resolve())
    if not Path(file).is_file():
        raise ValueError(f"{path}: no such cache file")
    controller = load_controller(file)
    used = None if scheduler is not None else n_workers
    settings = Settings(
        file, runs, seed, start, disturbance, steps, used, executor, scheduler, _sha256(file)
    )
    results = None if out is None else _Results(Path(out), settings, controller.n_x, resume)
    done: dict[int, RunRecord] = {} if results is None else dict(results.records)
    tasks = [
        (file, i, seed, seq, start, disturbance, steps)
        for i, seq in enumerate(np.random.SeedSequence(seed).spawn(runs))
        if i not in done
    ]
    report = progress or _no_progress

    def finished(record: RunRecord) -> None:
        done[record.run] = record
        if results is not None:
            results.append(record)
        report(len(done), runs)

    t0 = time.perf_counter()
    try:
        execute(tasks, finished, executor, n_workers, scheduler)
    except BaseException:
        if results is not None:
            results.close(time.perf_counter() - t0, complete=False)
        raise
    wall = time.perf_counter() - t0
    if results is not None:
        results.close(wall, complete=True)
        wall += results.previous_wall
    records = [done[i] for i in range(runs)]
    return Campaign(records, Summary.from_records(records), settings, wall)


def execute(
    tasks: list[tuple[object, ...]],
    finished: Callable[[Any], None],
    executor: ExecutorKind,
    workers: int,
    scheduler: str | None,
    run: Callable[..., Any] | None = None,
) -> None:
    """Run ``run(*task)`` for each of ``tasks`` (None: :func:`run_one`), in this process when
    ``workers == 1`` (local), else on the process pool or Dask cluster of the module docstring,
    calling ``finished`` in this process as each ends; ``run`` must be importable by name."""
    if not tasks:
        return
    run = run_one if run is None else run
    if executor == "local" and workers == 1:
        for task in tasks:
            finished(run(*task))
        return
    with ExitStack() as stack:
        pool = stack.enter_context(_executor(executor, workers, scheduler, stack))
        futures: list[Future[Any]] = [pool.submit(run, *task) for task in tasks]
        stack.callback(_cancel, futures)
        for future in as_completed(futures):
            finished(future.result())  # a failed run stops the campaign


def _sha256(path: str) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _cancel(futures: list[Future[Any]]) -> None:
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
