"""scripts/bench_step.py: the closed loops of ``--index J --trajectory TICKS``."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from ccgmpc.runtime import Controller

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_step", ROOT / "scripts" / "bench_step.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_trajectories_start_on_the_edge_and_stay_in_the_region(
    bench: ModuleType, cache_file: Path
) -> None:
    """Each loop starts at an edge state of S_J (membership depth within 1e-6 of 1, by the
    set's own conic membership test) and every later state is the linear plant's successor
    under the worst vertex of D, which the guarantee keeps in S_{J−1}; four loops of up to
    four ticks, all at the cruise tick k = 0."""
    c = Controller.load(cache_file)
    J = c.sequence_length
    states = bench.trajectory_states(c, J, 16, 4, np.random.default_rng(0))
    kinds = [kind for kind, _, _ in states]
    assert kinds.count("trajectory, start") == 4 and len(states) > 4
    assert {k for _, k, _ in states} == {0}
    for kind, _, x in states:
        if kind == "trajectory, start":
            assert abs(c.sequence[J].membership_depth(x) - 1.0) <= 1e-6
        else:
            assert c.sequence[J - 1].membership_depth(x) <= 1.0 + 1e-6


def test_trajectory_needs_an_index_and_a_tick(bench: ModuleType, cache_file: Path) -> None:
    with pytest.raises(ValueError, match="--trajectory needs --index"):
        bench.run(cache_file, 4, 0, "auto", False, None, 3)
    c = Controller.load(cache_file)
    with pytest.raises(ValueError, match="at least one tick"):
        bench.trajectory_states(c, c.sequence_length, 4, 0, np.random.default_rng(0))


def test_edge_states_at_the_governors_margin(bench: ModuleType, cache_file: Path) -> None:
    """``--pull 1e-3``: states strictly inside S_J, deeper than the default edge states (whose
    depth is within 1e-6 of 1), labelled by their pull; a pull outside (0, 1) is refused."""
    c = Controller.load(cache_file)
    J = c.sequence_length
    margin = bench.edge_states(c, J, 6, np.random.default_rng(1), (1e-3,))
    assert {kind for kind, _, _ in margin} == {"edge, pulled in by 0.001"} and len(margin) == 6
    for _, k, x in margin:
        assert k == 0 and 0.99 < c.sequence[J].membership_depth(x) < 1.0 - 1e-5
    with pytest.raises(ValueError, match="--pull takes numbers in"):
        bench.edge_states(c, J, 6, np.random.default_rng(1), (0.0,))


def test_components_split_the_edge_tick(bench: ModuleType, cache_file: Path) -> None:
    """``--index J --components``: the parts are timed on the edge states that the step
    polishes without a refine, which the test counts itself by polishing each state's first
    solve; each part is a positive time and the step, which runs the solve and more, takes
    longer than the solver call alone.  Without ``--index`` it is refused."""
    c = Controller.load(cache_file)
    J = c.sequence_length
    report = bench.run(cache_file, 8, 0, "auto", False, J, None, components=True)
    parts = report["components_ms"]
    ws = c._workspace()
    rng = np.random.default_rng(0)
    bench.sample_states(c, 8, rng)  # the draws run() makes before the edge states
    first_polished = 0
    for _, k, x in bench.edge_states(c, J, 8, rng):
        res = c.step(x, k)
        b = np.array(ws.rhs(J, x))
        _, _, z, _ = ws.backends[J].solve(b)
        found = bench.polished(c.polisher(J), ws.backends[J], b, z)
        first_polished += res.polished and found is not None
    assert parts["states"] == first_polished > 0
    p50 = parts["p50_ms"]
    names = ("step", "solver call", "polish", "input projector", "successor certificate")
    assert set(p50) == {*names, "the rest"}
    assert all(p50[name] > 0 for name in names)
    assert p50["step"] > p50["solver call"]
    with pytest.raises(ValueError, match="--components needs --index"):
        bench.run(cache_file, 4, 0, "auto", False, None, None, components=True)
