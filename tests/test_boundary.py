"""Every certified state flies: boundary states, the successor certificate, guarded outputs.

Real robust builds (the default config and the planar triple integrator at
Dmax 0.2).  Distances to sets are checked against an independent cvxpy
formulation (min ‖y − G ξ − c‖∞ subject to the set's equalities and blocks),
never against the runtime's own certificate.
"""

from __future__ import annotations

import threading
import time
from itertools import combinations, product
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest

from ccgmpc.data.artifacts import CacheError
from ccgmpc.runtime import Controller
from ccgmpc.runtime.backends import backend_factory
from ccgmpc.runtime.checks import SuccessorCertificate
from ccgmpc.runtime.status import SolveStatus
from ccgmpc.sets import CCG
from ccgmpc.sim.linear import simulate

COUNTEREXAMPLE = np.array(
    [
        4.628114e-16, 1.4533588784183387, -3.8235807748268712e-05,
        -6.018e-16, -0.51784300431153207, 6.3758812993075606e-05,
        3.836e-16, -4.5430978298747542, -4.3771599766007670e-05,
    ]
)  # fmt: skip
"""A state of S_12 (phantom4pro, robust) at which an earlier runtime fell back."""
# The controllers here run the shipped default backend without a time budget: the
# machine's load must not decide a test (the budget is tested in tests/test_tick.py and
# with a sleeping backend below).
pytestmark = pytest.mark.filterwarnings("ignore:Solution may be inaccurate")
TIGHT = {
    "verbose": False,
    "tol_gap_abs": 1e-10,
    "tol_gap_rel": 1e-10,
    "tol_feas": 1e-10,
    "max_iter": 500,
}


@pytest.fixture(scope="module")
def phantom(cache_file: Path) -> Controller:
    return Controller.load(cache_file, time_budget=np.inf)


@pytest.fixture(scope="module")
def planar(configs: Path, tmp_path_factory: pytest.TempPathFactory) -> Controller:
    """configs/thesis_planar.yaml with Dmax 0.2, where a robust design exists."""
    from ccgmpc.offline.pipeline import build

    tmp = tmp_path_factory.mktemp("planar")
    text = (configs / "thesis_planar.yaml").read_text().replace("Dmax: 1.0", "Dmax: 0.2")
    assert "Dmax: 0.2" in text
    spec = tmp / "planar_d02.yaml"
    spec.write_text(text)
    return Controller.load(build(spec, "robust", tmp).path, time_budget=np.inf)


def distance(Z: CCG, y: np.ndarray) -> float:
    """dist∞(y, Z) by a separate cvxpy formulation."""
    xi = cp.Variable(Z.n_generators)
    t = cp.Variable()
    cons = [cp.abs(y - Z.G @ xi - Z.c) <= t]
    if Z.n_constraints:
        cons.append(Z.A @ xi == Z.b)
    for kind, sl in Z.blocks():
        cons.append(cp.norm(xi[sl], "inf" if kind == "linf" else 2) <= 1)
    problem = cp.Problem(cp.Minimize(t), cons)
    problem.solve(solver=cp.CLARABEL, **TIGHT)
    if problem.status != cp.OPTIMAL:  # far from Z the tight tolerances may not be reached
        problem.solve(solver=cp.CLARABEL)
    return float(t.value)


def vertices(D: CCG) -> list[np.ndarray]:
    return [D.G @ np.array(s) + D.c for s in product((-1.0, 1.0), repeat=D.n_generators)]


def sweep_directions(c: Controller) -> list[np.ndarray]:
    """±e_i, and ±e_i ± e_j for the states i, j of one axis (position, velocity, ...)."""
    n = c.n_x
    E = np.eye(n)
    dirs = [s * E[i] for i in range(n) for s in (1.0, -1.0)]
    axes = zip(*(c.groups[g] for g in ("position", "velocity", "acceleration")), strict=True)
    for axis in axes:
        for i, j in combinations(axis, 2):
            dirs += [si * E[i] + sj * E[j] for si in (1.0, -1.0) for sj in (1.0, -1.0)]
    return dirs


def test_counterexample_flies_and_reaches_F_by_tick_J(phantom: Controller) -> None:
    c = phantom
    J = c.sequence_length
    assert distance(c.sequence[J], COUNTEREXAMPLE) <= 1e-9
    res = c.step(COUNTEREXAMPLE, 0)
    assert res.mode == "mpc" and res.index == J
    assert res.successor_miss is not None and res.successor_miss <= c.successor_tol
    traj = simulate(c, COUNTEREXAMPLE, J + 1, "worst")
    assert traj.fallback_ticks == 0 and traj.violations == 0
    assert traj.reached_terminal_at is not None and traj.reached_terminal_at <= J


@pytest.mark.parametrize("name", ["phantom", "planar"])
def test_boundary_sweep_no_fallback(name: str, request: pytest.FixtureRequest) -> None:
    c: Controller = request.getfixturevalue(name)
    J = c.sequence_length
    S = c.sequence[J]
    centre = S.center_point()
    Dv = vertices(c.D)
    bad = []
    for direction in sweep_directions(c):
        x = centre + (1 - 1e-7) * (S.support_point(direction) - centre)
        res = c.step(x, 0)
        if res.mode != "mpc" or res.index is None or res.index > J:
            bad.append((direction, res.mode, res.status))
            continue
        nominal = c.A @ x + c.B @ res.u
        if not all(c.in_region(nominal + d, res.index - 1) for d in Dv):
            bad.append((direction, "successor outside S_{m-1}", res.status))
    assert not bad, bad


def test_numerical_error_at_the_boundary_is_retried(phantom: Controller) -> None:
    """A boundary state (10⁻⁶ inside) where Clarabel's default and precise settings both
    end without an answer; the retry without equilibration solves it."""
    c = phantom
    J = c.sequence_length
    S = c.sequence[J]
    centre = S.center_point()
    direction = np.zeros(c.n_x)
    direction[1], direction[7] = -1.0, 1.0
    x = centre + (1 - 1e-6) * (S.support_point(direction) - centre)
    res = c.step(x, 0)
    assert res.mode == "mpc" and res.index == J, res.status
    nominal = c.A @ x + c.B @ res.u
    assert all(c.in_region(nominal + d, J - 1) for d in vertices(c.D))


def _outward_point(Z: CCG, direction: np.ndarray, t: float) -> np.ndarray:
    """p + t·sign(l) for the support point p of Z in direction l: dist∞ = t exactly,
    since lᵀ(y − s) ≥ t‖l‖₁ for every s ∈ Z (Hölder) and p ∈ Z."""
    return Z.support_point(direction) + t * np.sign(direction)


def test_successor_certificate_is_sound_and_tight(phantom: Controller) -> None:
    c = phantom
    tol = c.successor_tol
    rng = np.random.default_rng(4)
    for m in (1, 3, c.sequence_length):
        Z = c.design.tightened[m - 1]
        cert = SuccessorCertificate(Z)
        for _ in range(3):
            direction = rng.standard_normal(c.n_x)
            for factor in (0.5, 0.9, 1.1, 2.0):
                y = _outward_point(Z, direction, factor * tol)
                truth = distance(Z, y)
                assert truth == pytest.approx(factor * tol, rel=0.02, abs=2e-9)
                miss = cert.miss(y)
                assert miss >= truth - 1e-8  # sound: never below the true distance (to 1 %)
                assert (miss <= tol) == (factor < 1)  # tight enough to decide both sides


def test_successor_certificate_with_dependent_equality_rows() -> None:
    """A doubled equality row describes the same set; an inconsistent pair an empty one."""
    G = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, -0.5]])
    a = np.array([[1.0, 1.0, 1.0]])
    single = CCG(G, np.zeros(2), a, [0.5], [("linf", 3)])
    doubled = CCG(G, np.zeros(2), np.vstack([a, 2 * a]), [0.5, 1.0], [("linf", 3)])
    empty = CCG(G, np.zeros(2), np.vstack([a, a]), [0.5, -0.5], [("linf", 3)])
    one, two = SuccessorCertificate(single), SuccessorCertificate(doubled)
    for y in ([0.2, 0.1], [3.0, -1.0], [0.0, 0.0]):
        y = np.array(y)
        truth = distance(single, y)
        assert truth - 1e-8 <= one.miss(y) <= truth + 1e-6
        assert truth - 1e-8 <= two.miss(y) <= truth + 1e-6
    assert SuccessorCertificate(empty).miss(np.zeros(2)) == np.inf


class _Perturbed:
    """Clarabel for one problem, with u(0) of its answer moved by ``offset`` (through the
    least-norm change of the solution vector when the problem is in compact form)."""

    def __init__(self, problem, offset: dict[str, np.ndarray]) -> None:  # type: ignore[no-untyped-def]
        self._inner = backend_factory("clarabel")(problem)
        rows = slice(problem.u_slice[0], problem.u_slice[0] + problem.n_u)
        L = (
            problem.lift.toarray()[rows]
            if problem.is_compact
            else np.eye(problem.n_variables)[rows]
        )
        self._pinv = np.linalg.pinv(L)
        self._offset = offset

    def solve(self, b: np.ndarray) -> tuple[SolveStatus, str, np.ndarray, int]:
        status, words, z, its = self._inner.solve(b)
        return status, words, np.array(z) + self._pinv @ self._offset["u"], its


def test_perturbed_solutions_on_both_sides_of_the_tolerance(cache_file: Path) -> None:
    offset = {"u": np.zeros(3)}
    # unpolished: the polish would move a perturbed answer back to the KKT point, and this
    # test is about the acceptance rule for whatever answer reaches it
    c = Controller.load(
        cache_file, backend=lambda p: _Perturbed(p, offset), time_budget=np.inf, polish=False
    )
    J = c.sequence_length
    S = c.sequence[J]
    centre = S.center_point()
    x = centre + 0.6 * (S.support_point(np.eye(c.n_x)[1]) - centre)
    exact = c.step(x, 0)
    assert exact.mode == "mpc" and exact.index == J
    u_star = exact.u
    radius = float(np.abs(c.U.G).max())
    Z = c.design.tightened[J - 1]
    v = -u_star / np.linalg.norm(u_star)  # towards the centre of the ball U: u stays in U

    def miss_of(s: float) -> float:
        return distance(Z, c.A @ x + c.B @ (u_star + s * v))

    hi = 1.0
    while miss_of(hi) < 2 * c.successor_tol:
        hi *= 2
    for target, accepted in ((0.8, True), (1.2, False)):
        lo_, hi_ = 0.0, hi
        for _ in range(14):
            mid = 0.5 * (lo_ + hi_)
            lo_, hi_ = (mid, hi_) if miss_of(mid) < target * c.successor_tol else (lo_, mid)
        s = lo_ if accepted else hi_
        assert (miss_of(s) <= c.successor_tol) == accepted  # the side, by the independent test
        offset["u"] = s * v
        assert np.linalg.norm(u_star + s * v) <= radius
        res = c.step(x, 0)
        assert res.mode == "mpc" and res.index == J
        if accepted:
            np.testing.assert_allclose(res.u, u_star + s * v, rtol=0, atol=1e-12)
            assert "retry" not in res.status
        else:  # the perturbed answer is refused; the first Clarabel retry is used
            assert "successor misses" in res.status and "at index" in res.status
            assert distance(Z, c.A @ x + c.B @ res.u) <= c.successor_tol


@pytest.mark.parametrize("big", [1e307, -1e307, 1e154, -1e154])
def test_huge_states_give_a_finite_input_in_U(phantom: Controller, big: float) -> None:
    c = phantom
    radius = float(np.abs(c.U.G).max())
    for i in range(c.n_x):
        x = np.zeros(c.n_x)
        x[i] = big
        res = c.step(x, 0)
        assert res.mode == "fallback" and np.isfinite(res.u).all()
        assert np.linalg.norm(res.u - c.U.c) <= radius
    res = c.step(np.full(c.n_x, big), 0)
    assert np.isfinite(res.u).all() and np.linalg.norm(res.u) <= radius


class _Sleeper:
    calls = 0

    def __init__(self, problem: object) -> None:
        pass

    def solve(self, b: np.ndarray) -> tuple[SolveStatus, str, None, int]:
        type(self).calls += 1
        time.sleep(0.2)
        return SolveStatus.INFEASIBLE_CERTIFIED, "infeasible", None, 0


def test_time_budget_stops_the_ladder_with_a_sleeping_backend(cache_file: Path) -> None:
    c = Controller.load(cache_file, backend=_Sleeper, time_budget=0.05)
    _Sleeper.calls = 0
    res = c.step(COUNTEREXAMPLE, 0)  # two problems' regions contain it: 12 and 11
    assert res.mode == "fallback" and res.budget_exceeded
    assert "time budget of 50 ms spent" in res.status and "after 1 attempt" in res.status
    assert _Sleeper.calls == 1
    assert np.linalg.norm(res.u) <= float(np.abs(c.U.G).max())


@pytest.mark.parametrize(("budget", "limit"), [(None, 0.5 * 0.1), (0.02, 0.02), (np.inf, None)])
def test_the_clarabel_behind_the_fast_solvers_gets_the_budget(
    cache_file: Path, monkeypatch: pytest.MonkeyPatch, budget: float | None, limit: float | None
) -> None:
    """The first Clarabel built is the one behind the dense (or generated) solver."""
    import ccgmpc.runtime.backends as backends
    import ccgmpc.runtime.policy as policy

    seen: list[dict] = []
    real = backends.backend_factory

    def recording(solver: str, settings: dict | None = None):  # type: ignore[no-untyped-def]
        seen.append({"solver": solver, **(settings or {})})
        return real(solver, settings)  # type: ignore[arg-type]

    monkeypatch.setattr(policy, "backend_factory", recording)
    monkeypatch.setattr(backends, "backend_factory", recording)
    c = Controller.load(cache_file, solver="auto", time_budget=budget)
    assert c.Ts == 0.1
    fallback = next(entry for entry in seen if entry["solver"] == "clarabel")
    assert fallback.get("time_limit") == (None if limit is None else pytest.approx(limit))


class PanicException(BaseException):
    """Stands in for pyo3's PanicException (a BaseException, matched by name)."""


class _Panics:
    def __init__(self, problem: object, at: str) -> None:
        if at == "setup":
            raise PanicException("index out of bounds")

    def solve(self, b: np.ndarray) -> tuple[SolveStatus, str, None, int]:
        raise PanicException("attempt to subtract with overflow")


def test_solver_panics(cache_file: Path) -> None:
    with pytest.raises(CacheError, match="panicked"):
        Controller.load(cache_file, backend=lambda p: _Panics(p, "setup"))
    c = Controller.load(cache_file, backend=lambda p: _Panics(p, "solve"), time_budget=np.inf)
    res = c.step(COUNTEREXAMPLE, 0)  # the panic fails the attempt; Clarabel's retries answer
    assert res.status.count("solver panicked") == 1 and "index 12 solver panicked" in res.status
    assert "retry 1) solver" not in res.status and "retry 2) solver" not in res.status
    assert res.mode == "mpc" and res.index == 12 and np.isfinite(res.u).all()


def test_tick_counter_and_override(phantom: Controller) -> None:
    c = phantom
    x = COUNTEREXAMPLE
    c.reset()
    assert [c.step(x).tick for _ in range(3)] == [0, 1, 2]
    assert c.step(x, 7).tick == 7 and c.step(x).tick == 8 and c.tick == 9
    c.reset()
    assert c.step(x).index == c.sequence_length
    with pytest.raises(ValueError, match="tick"):
        c.reset(-1)


def test_threads_match_a_sequential_run_bitwise(cache_file: Path) -> None:
    c = Controller.load(cache_file, time_budget=np.inf)  # no budget races
    S = c.sequence[c.sequence_length]
    centre = S.center_point()
    rng = np.random.default_rng(0)
    states = [centre + f * (S.support_point(rng.standard_normal(c.n_x)) - centre) for f in
              (0.3, 0.9, 0.999)] + [COUNTEREXAMPLE]  # fmt: skip
    jobs = [(x, k) for x in states for k in (0, 3)]
    sequential = [c.step(x, k) for x, k in jobs]
    results: dict[int, list] = {}

    def run(t: int) -> None:
        results[t] = [c.step(x, k) for x, k in jobs]

    threads = [threading.Thread(target=run, args=(t,)) for t in range(3)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for t in range(3):
        for a, b in zip(results[t], sequential, strict=True):
            assert (a.mode, a.index) == (b.mode, b.index)
            np.testing.assert_array_equal(a.u, b.u)
