"""Monte Carlo campaigns on a real robust build of configs/phantom4pro.yaml.

Campaigns are small (tens of runs, 20 ticks: boundary starts reach X_0 after
J = 12 ticks) so the module stays well under a minute, most of it the build
and the worker start-up.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ccgmpc.cli import app
from ccgmpc.sim.montecarlo import (
    Campaign,
    RunRecord,
    Summary,
    load_controller,
    run_campaign,
    run_one,
)

RUNS, SEED, STEPS = 12, 7, 20


@pytest.fixture(scope="module")
def pooled(cache_file: Path) -> Campaign:
    """The reference campaign: boundary starts, random disturbance, a pool of 2 processes."""
    return run_campaign(cache_file, RUNS, SEED, "boundary", "random", STEPS, workers=2)


def test_same_seed_same_records_whatever_the_worker_count(
    cache_file: Path, pooled: Campaign
) -> None:
    serial = run_campaign(cache_file, RUNS, SEED, "boundary", "random", STEPS, workers=1)
    again = run_campaign(cache_file, RUNS, SEED, "boundary", "random", STEPS, workers=1)
    assert serial.records == again.records
    assert serial.records == pooled.records
    assert serial.summary == pooled.summary
    assert [r.run for r in pooled.records] == list(range(RUNS))
    # The solve times are measured, not seeded: they exist but are not compared.
    assert all(len(r.solve_times) > 0 for r in pooled.records)
    # Run i is reproducible on its own from SeedSequence(seed, spawn_key=(i,)).
    alone = run_one(
        str(cache_file.resolve()), 5, SEED, np.random.SeedSequence(SEED, spawn_key=(5,)),
        "boundary", "random", STEPS,
    )  # fmt: skip
    assert alone == pooled.records[5]
    other = run_campaign(cache_file, 3, SEED + 1, "boundary", "random", STEPS, workers=1)
    assert other.records[0].x0 != pooled.records[0].x0


def test_boundary_starts_keep_the_robust_guarantee(pooled: Campaign) -> None:
    s = pooled.summary
    assert s.runs == s.reached == RUNS
    assert (s.first_choice_missed_ticks, s.violations, s.fallback_ticks) == (0, 0, 0)
    assert s.ticks_to_reach_max is not None and s.ticks_to_reach_max <= 12
    assert s.solve_time_p50 is not None and s.solve_time_p99 is not None
    assert 0 < s.solve_time_p50 <= s.solve_time_p99


def test_summary_counts_recomputed_from_runs_csv(tmp_path: Path, cache_file: Path) -> None:
    campaign = run_campaign(cache_file, 10, 3, "outside", "vertex", STEPS, workers=1)
    csv_path, json_path = campaign.write(tmp_path)
    with csv_path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    summary = json.loads(json_path.read_text())["summary"]
    assert len(rows) == summary["runs"] == 10
    assert [int(r["run"]) for r in rows] == list(range(10))
    assert {r["start"] for r in rows} == {"outside"} and {r["seed"] for r in rows} == {"3"}

    reach = [int(r["reached_at"]) for r in rows if r["reached_at"]]
    times = np.array([float(t) for r in rows for t in r["solve_times_s"].split()])
    expected = {
        "runs": len(rows),
        "reached": len(reach),
        "runs_first_choice_missed": sum(int(r["first_choice_missed_ticks"]) > 0 for r in rows),
        "first_choice_missed_ticks": sum(int(r["first_choice_missed_ticks"]) for r in rows),
        "runs_violating": sum(int(r["violations"]) > 0 for r in rows),
        "violations": sum(int(r["violations"]) for r in rows),
        "runs_fallback": sum(int(r["fallback_ticks"]) > 0 for r in rows),
        "fallback_ticks": sum(int(r["fallback_ticks"]) for r in rows),
        "ticks_to_reach_median": float(np.median(reach)) if reach else None,
        "ticks_to_reach_max": max(reach) if reach else None,
        "solve_ticks": times.size,
        "solve_time_p50": float(np.percentile(times, 50)),
        "solve_time_p99": float(np.percentile(times, 99)),
    }
    assert summary == expected
    for r in rows:
        per_run = [float(t) for t in r["solve_times_s"].split()]
        assert float(r["max_solve_time_s"]) == max(per_run)
        assert float(r["p50_solve_time_s"]) == float(np.median(per_run))
    assert Summary.from_records(campaign.records) == campaign.summary


def test_outside_starts_report_fallback_honestly(cache_file: Path) -> None:
    campaign = run_campaign(cache_file, 8, 11, "outside", "random", STEPS, workers=1)
    controller = load_controller(str(cache_file.resolve()))
    region = controller.sequence[controller.sequence_length]
    assert all(not region.contains(np.array(r.x0)) for r in campaign.records)
    s = campaign.summary
    assert s.runs == 8
    # Outside S_J no problem is feasible at the first tick: every run falls back.
    assert s.runs_fallback == 8 and s.fallback_ticks >= 8
    assert s.runs_first_choice_missed >= s.runs_fallback
    assert s.first_choice_missed_ticks >= s.fallback_ticks
    assert all(r.last_status for r in campaign.records)


def test_terminal_starts_reach_at_tick_zero(cache_file: Path) -> None:
    s = run_campaign(cache_file, 4, 0, "terminal", "none", 5, workers=1).summary
    assert (s.reached, s.ticks_to_reach_median, s.ticks_to_reach_max) == (4, 0.0, 0)


def test_dask_local_cluster_matches_the_process_pool(cache_file: Path, pooled: Campaign) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None,
        host="127.0.0.1",
    ) as cluster:  # fmt: skip
        done: list[int] = []
        campaign = run_campaign(
            cache_file, RUNS, SEED, "boundary", "random", STEPS, executor="dask",
            scheduler=cluster.scheduler_address, progress=lambda d, total: done.append(d),
        )  # fmt: skip
    assert campaign.summary == pooled.summary
    assert campaign.records == pooled.records
    assert sorted(done) == list(range(1, RUNS + 1))
    assert campaign.settings.executor == "dask"


@pytest.mark.parametrize(
    "kwargs",
    [
        {"runs": 0},
        {"steps": 0},
        {"seed": -1},
        {"start": "sideways"},
        {"disturbance": "gale"},
        {"executor": "mpi"},
        {"scheduler": "tcp://127.0.0.1:8786"},
        {"workers": 0},
    ],
)
def test_bad_arguments_are_refused(cache_file: Path, kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError):
        run_campaign(cache_file, **kwargs)  # type: ignore[arg-type]


def test_cli_writes_runs_and_summary(tmp_path: Path, cache_file: Path) -> None:
    out = tmp_path / "mc"
    args = ["montecarlo", str(cache_file), "--runs", "6", "--seed", "2", "--steps", str(STEPS)]
    result = CliRunner().invoke(app, [*args, "--workers", "1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "reached terminal set" in result.output and "6 (100.0 %)" in result.output
    with (out / "runs.csv").open(newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 6
    document = json.loads((out / "summary.json").read_text())
    assert document["settings"]["runs"] == 6 and document["summary"]["reached"] == 6
    assert document["runs_per_s"] > 0

    bad = CliRunner().invoke(app, [*args, "--start", "sideways", "--out", str(out)])
    assert bad.exit_code == 2
    missing = CliRunner().invoke(app, ["montecarlo", str(tmp_path / "none.h5")])
    assert missing.exit_code == 2


def test_runs_without_solver_ticks_have_no_solve_times() -> None:
    r = RunRecord(0, 1, "boundary", "none", 3, (0.0,), None, 0, 0, 0, "solved", ())
    assert (r.max_solve_time, r.p50_solve_time) == (None, None)
    assert Summary.from_records([r]).solve_time_p50 is None


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _untimed(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    timed = ("max_solve_time_s", "p50_solve_time_s", "solve_times_s")
    return [{k: v for k, v in r.items() if k not in timed} for r in rows]


class _StopAfter:
    """A progress callback that presses Ctrl-C once ``n`` runs have finished."""

    def __init__(self, n: int) -> None:
        self.n, self.seen = n, []

    def __call__(self, done: int, total: int) -> None:
        self.seen.append(done)
        if done == self.n:
            raise KeyboardInterrupt


def test_interrupted_campaign_keeps_its_runs_and_resumes_identically(
    tmp_path: Path, cache_file: Path, pooled: Campaign
) -> None:
    out = tmp_path / "mc"
    args = (cache_file, RUNS, SEED, "boundary", "random", STEPS)
    with pytest.raises(KeyboardInterrupt):
        run_campaign(*args, workers=1, out=out, progress=_StopAfter(5))
    rows = _rows(out / "runs.csv")
    assert [int(r["run"]) for r in rows] == [0, 1, 2, 3, 4]
    document = json.loads((out / "summary.json").read_text())
    assert (document["complete"], document["runs_done"]) == (False, 5)
    assert document["summary"]["reached"] == sum(bool(r["reached_at"]) for r in rows) == 5
    assert document["settings"]["seed"] == SEED
    # a kill in the middle of a write leaves a cut line; resuming drops it
    with (out / "runs.csv").open("a") as fh:
        fh.write("5,7,boundary,ran")

    progress = _StopAfter(-1)
    resumed = run_campaign(*args, workers=2, out=out, resume=True, progress=progress)
    assert progress.seen[0] == 6 and sorted(progress.seen) == list(range(6, RUNS + 1))
    assert resumed.records == pooled.records
    assert resumed.summary == pooled.summary
    reference = tmp_path / "reference"
    pooled.write(reference)
    assert _untimed(_rows(out / "runs.csv")) == _untimed(_rows(reference / "runs.csv"))
    final = json.loads((out / "summary.json").read_text())
    expected = json.loads((reference / "summary.json").read_text())
    assert final["complete"] is True and final["runs_done"] == RUNS
    untimed = {"solve_time_p50", "solve_time_p99"}
    assert {k: v for k, v in final["summary"].items() if k not in untimed} == {
        k: v for k, v in expected["summary"].items() if k not in untimed
    }
    # resuming a finished campaign runs nothing and changes nothing
    again = run_campaign(*args, workers=1, out=out, resume=True)
    assert again.records == pooled.records


def test_resume_checks_the_settings(tmp_path: Path, cache_file: Path) -> None:
    from ccgmpc.sim.montecarlo import CampaignDirError

    out = tmp_path / "mc"
    run_campaign(cache_file, 2, 1, "terminal", "none", 3, workers=1, out=out)
    with pytest.raises(CampaignDirError, match=r"seed 1 \(asked: 2\)"):
        run_campaign(cache_file, 2, 2, "terminal", "none", 3, workers=1, out=out, resume=True)
    with pytest.raises(CampaignDirError, match="already holds a campaign"):
        run_campaign(cache_file, 2, 1, "terminal", "none", 3, workers=1, out=out)
    with pytest.raises(CampaignDirError, match="holds no campaign"):
        run_campaign(cache_file, 2, 1, "terminal", "none", 3, out=tmp_path / "new", resume=True)
    with (out / "runs.csv").open("a") as fh:
        fh.write("1,1,terminal,none,3,not-a-number\n")
    with pytest.raises(CampaignDirError, match="line 4 is not a run record"):
        run_campaign(cache_file, 2, 1, "terminal", "none", 3, workers=1, out=out, resume=True)


def test_cli_interrupt_then_resume(
    tmp_path: Path, cache_file: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import ccgmpc.sim.montecarlo as mc

    out = tmp_path / "mc"
    args = ["montecarlo", str(cache_file), "--runs", "4", "--seed", "3", "--steps", "8"]
    args += ["--workers", "1", "--out", str(out)]
    real, calls = mc.run_one, []

    def interrupted(*task: object) -> RunRecord:
        calls.append(task)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*task)  # type: ignore[arg-type]

    monkeypatch.setattr(mc, "run_one", interrupted)
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 130, result.output
    assert "--resume" in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert len(_rows(out / "runs.csv")) == 2
    monkeypatch.setattr(mc, "run_one", real)
    fresh = CliRunner().invoke(app, args)
    assert fresh.exit_code == 2 and "--resume" in fresh.stderr
    resumed = CliRunner().invoke(app, [*args, "--resume"])
    assert resumed.exit_code == 0, resumed.output
    assert [int(r["run"]) for r in _rows(out / "runs.csv")] == [0, 1, 2, 3]
    assert json.loads((out / "summary.json").read_text())["complete"] is True
    other = CliRunner().invoke(app, [*args[:-2], "--seed", "4", "--out", str(out), "--resume"])
    assert other.exit_code == 2 and len(other.stderr.strip().splitlines()) == 1
