"""The compiled dense interior-point solver against independent solutions.

References: Clarabel at 1e-10 tolerances on every problem of the phantom4pro robust build
(the session's ``cache_file``), problems built by hand around a chosen KKT point
(z*, s*, y*) — so their optimum is known exactly — also solved by cvxpy, and a KKT check
written here in numpy.  Everything but the missing-extension test is skipped, with the
reason, when the extension ``ccgmpc.runtime._ipm`` is not built.
"""

from __future__ import annotations

import threading
import warnings
from collections.abc import Iterator
from pathlib import Path

import clarabel
import cvxpy as cp
import numpy as np
import pytest
import scipy.sparse as sp

import ccgmpc.runtime.ipm as ipm
from ccgmpc.data.conic import ConicProblem, clarabel_cones, clarabel_settings
from ccgmpc.runtime import Controller
from ccgmpc.runtime.backends import backend_factory
from ccgmpc.runtime.ipm import IPM_NOTE, DenseIPM, compiled_library, dense_ipm_factory
from ccgmpc.runtime.ladder import LadderBackend
from ccgmpc.runtime.policy import choose_backend
from ccgmpc.runtime.polish import Polisher
from ccgmpc.runtime.status import SolveStatus
from ccgmpc.sim.linear import start_state

_LIB, _WHY = compiled_library()
needs_ipm = pytest.mark.skipif(_LIB is None, reason=f"no compiled dense IPM: {_WHY}")

TIGHT_CLARABEL = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10, "max_iter": 400}
"""The reference solves (Clarabel's default static regularisation: with 1e-10 it ends in
numerical errors on some boundary states of the build)."""
ACCURACY_TOL = 1e-7
"""The tolerance of the accuracy tests' solves (the controller's default, ``IPM_TOL``, is
looser: the polish, with ``refine`` behind it, makes its answer exact)."""
OBJECTIVE_RTOL = 1e-6
"""At ``ACCURACY_TOL`` the IPM stops when its scaled residuals and the gap sᵀy are below
1e-7 (absolute or relative to the objective); the objective error of such a point is
bounded by the gap plus residual·‖dual‖ terms, so 1e-6 relative leaves a factor 10.
Measured: ≤ 3e-8."""
POLISHED_U_TOL = 1e-8
"""Two pairs that pass the polish's KKT check (residuals ≤ 1e-9 scaled) differ in u(0) by at
most the residual over the curvature of the cost in the inputs (R = 0.1-ish weights), about
1e-8.  Measured on the build: ≤ 4e-9."""


def _dense_P(problem: ConicProblem) -> np.ndarray:
    """The symmetric P of a problem whose upper triangle is stored."""
    P = problem.P.toarray()
    return np.triu(P) + np.triu(P, 1).T


def _objective(problem: ConicProblem, z: np.ndarray) -> float:
    return float(0.5 * z @ _dense_P(problem) @ z + problem.q @ z)


def _blocks(problem: ConicProblem) -> Iterator[tuple[str, slice]]:
    start = 0
    for kind, dim in problem.cones:
        yield kind, slice(start, start + dim)
        start += dim


def _kkt(problem: ConicProblem, b: np.ndarray, z: np.ndarray, y: np.ndarray) -> dict[str, float]:
    """The KKT residuals of (z, y), with the equality duals y_E replaced by the least-squares
    fit of the stationarity condition (the IPM leaves zeros there): primal and dual cone
    violations, max |sᵀy| per cone, the gap sᵀy over the cone rows, ‖P z + q + Aᵀ y‖∞, and
    max |y_E| as returned."""
    P = _dense_P(problem)
    A = problem.A.toarray()
    s = b - A @ z
    y = np.array(y, dtype=float)
    eq = np.concatenate(
        [np.arange(r.start, r.stop) for k, r in _blocks(problem) if k == "zero"] + [[]]
    ).astype(int)
    returned_eq = float(np.abs(y[eq]).max(initial=0.0))
    if eq.size:
        rest = P @ z + problem.q + A.T @ np.where(np.isin(np.arange(y.size), eq), 0.0, y)
        y[eq] = np.linalg.lstsq(A[eq].T, -rest, rcond=None)[0]
    primal = dual = comp = gap = 0.0
    for kind, rows in _blocks(problem):
        sk, yk = s[rows], y[rows]
        if kind == "zero":
            primal = max(primal, float(np.abs(sk).max()))
            continue
        if kind == "nonneg":
            primal = max(primal, float(-sk.min()))
            dual = max(dual, float(-yk.min()))
        else:
            primal = max(primal, float(np.linalg.norm(sk[1:]) - sk[0]))
            dual = max(dual, float(np.linalg.norm(yk[1:]) - yk[0]))
        comp = max(comp, abs(float(sk @ yk)))
        gap += float(sk @ yk)
    stat = float(np.abs(P @ z + problem.q + A.T @ y).max())
    return {
        "primal": primal, "dual": dual, "comp": comp, "gap": gap, "stat": stat,
        "y_eq": returned_eq,
    }  # fmt: skip


def _clarabel(problem: ConicProblem, b: np.ndarray) -> tuple[str, np.ndarray, np.ndarray]:
    solver = clarabel.DefaultSolver(
        sp.triu(problem.P, format="csc"), np.asarray(problem.q, dtype=float),
        problem.A.tocsc(), b, clarabel_cones(problem.cones), clarabel_settings(TIGHT_CLARABEL),
    )  # fmt: skip
    sol = solver.solve()
    return str(sol.status), np.asarray(sol.x), np.asarray(sol.z)


def _hand_problem(
    P: np.ndarray, q: np.ndarray, A: np.ndarray, b: np.ndarray, cones: list[tuple[str, int]]
) -> ConicProblem:
    m = b.size
    return ConicProblem(
        index=1, role="state_index", P=sp.csc_matrix(np.triu(P)), q=q, A=sp.csc_matrix(A), b0=b,
        Bx=np.zeros((m, 1)), cones=tuple(cones), u_slice=(0, 1), x_slice=(0, 0), n_u=1, n_x=1,
    )  # fmt: skip


# (kind, dim, where s* and y* sit): "apex" s = 0, y ∈ int K; "face" s, y ≠ 0 on the
# boundary with sᵀy = 0; "inner" s ∈ int K, y = 0; "mixed" nonneg rows alternate.
MIXED = [
    ("soc", 3, "apex"), ("nonneg", 4, "mixed"), ("zero", 2, ""), ("soc", 6, "face"),
    ("nonneg", 3, "mixed"), ("zero", 1, ""), ("soc", 5, "inner"), ("soc", 5, "face"),
]  # fmt: skip
NO_ZERO = [c for c in MIXED if c[0] != "zero"]
LP = [("nonneg", 6, "active"), ("zero", 3, ""), ("nonneg", 5, "inner"), ("nonneg", 5, "active")]
HAND_CASES = {
    "mixed, P > 0": (MIXED, 14, "pd"),
    "no zero rows, P > 0": (NO_ZERO, 14, "pd"),
    "LP at a vertex, P = 0": (LP, 14, "zero"),
}


def _complementary_pair(
    kind: str, dim: int, where: str, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """(s*, y*) of one cone with s* ∈ K, y* ∈ K*, s*ᵀy* = 0, placed as ``where`` says."""
    if kind == "zero":
        return np.zeros(dim), rng.standard_normal(dim)
    if kind == "nonneg":
        on = {"active": np.ones(dim, bool), "inner": np.zeros(dim, bool)}.get(
            where, np.arange(dim) % 2 == 0
        )
        s, y = rng.uniform(0.5, 2.0, dim), rng.uniform(0.5, 2.0, dim)
        return np.where(on, 0.0, s), np.where(on, y, 0.0)
    v = rng.standard_normal(dim - 1)
    r = np.linalg.norm(v)
    if where == "apex":
        return np.zeros(dim), np.r_[r + 1.0, v]
    if where == "inner":
        return np.r_[r + 1.0, v], np.zeros(dim)
    return rng.uniform(0.5, 2.0) * np.r_[r, v], rng.uniform(0.5, 2.0) * np.r_[r, -v]


def _built_around_optimum(
    case: str, seed: int = 7
) -> tuple[ConicProblem, np.ndarray, np.ndarray, np.ndarray]:
    """(problem, b, z*, y*): random A and P, b = A z* + s* and q = −P z* − Aᵀ y*, so the
    chosen (z*, s*, y*) satisfies the KKT conditions; z* is the unique optimum (P > 0, or a
    non-degenerate vertex of the LP with as many active rows as unknowns)."""
    cones, n, kind = HAND_CASES[case]
    rng = np.random.default_rng(seed)
    pairs = [_complementary_pair(k, d, w, rng) for k, d, w in cones]
    s = np.concatenate([p[0] for p in pairs])
    y = np.concatenate([p[1] for p in pairs])
    A = rng.standard_normal((s.size, n))
    M = rng.standard_normal((n, n))
    P = M.T @ M / n + 0.1 * np.eye(n) if kind == "pd" else np.zeros((n, n))
    z = rng.standard_normal(n)
    b, q = A @ z + s, -P @ z - A.T @ y
    return _hand_problem(P, q, A, b, [(k, d) for k, d, _ in cones]), b, z, y


def _cvxpy(problem: ConicProblem, b: np.ndarray) -> tuple[float, np.ndarray]:
    """The same problem written as cvxpy constraints on s = b − A z, canonicalised by cvxpy
    and solved by Clarabel at 1e-10 (a declared dependency, unlike ECOS; it often ends
    "inaccurate" there, so the values, not the status, are checked)."""
    P = _dense_P(problem)
    A = problem.A.toarray()
    z = cp.Variable(problem.n_variables)
    cons = []
    for kind, rows in _blocks(problem):
        s = b[rows] - A[rows] @ z
        if kind == "zero":
            cons.append(s == 0)
        elif kind == "nonneg":
            cons.append(s >= 0)
        else:
            cons.append(cp.SOC(s[0], s[1:]))
    objective = 0.5 * cp.quad_form(z, cp.psd_wrap(P)) + problem.q @ z
    prob = cp.Problem(cp.Minimize(objective), cons)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Solution may be inaccurate", UserWarning)
        prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    assert prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE), prob.status
    return float(prob.value), np.asarray(z.value)


@pytest.fixture(scope="module")
def controller(cache_file: Path) -> Controller:
    return Controller.load(cache_file, solver="clarabel", time_budget=np.inf)


@needs_ipm
def test_every_problem_of_the_build_agrees_with_tight_clarabel(controller: Controller) -> None:
    """Per problem, on boundary and interior states: the IPM's objective matches Clarabel's
    (1e-10 tolerances); its raw (z, y) passes the KKT check above at the solve's tolerance
    (measured: primal and stationarity ≤ 3e-11 scaled, |sᵀy| per cone ≤ 4e-8); the polish
    certifies it, and the polished u(0) equals the polished Clarabel u(0)."""
    rng = np.random.default_rng(0)
    worst = {"objective": 0.0, "u": 0.0}
    for m, problem in controller.problems.items():
        solver = DenseIPM(problem, tol=ACCURACY_TOL)
        polisher = Polisher(problem)
        for kind in ("boundary", "boundary", "interior", "interior"):
            b = problem.b(start_state(controller, kind, rng, index=m))
            ok, words, z, iterations = solver.solve(b)
            assert ok and words == "solved" and 0 < iterations <= ipm.MAX_ITER, (m, kind, words)
            assert max(solver.residuals) <= ACCURACY_TOL
            status, zc, yc = _clarabel(problem, b)
            assert status in ("Solved", "AlmostSolved"), (m, kind, status)
            f, fc = _objective(problem, z), _objective(problem, zc)
            worst["objective"] = max(worst["objective"], abs(f - fc) / max(1.0, abs(fc)))
            kkt = _kkt(problem, b, z, solver.dual)
            scale = max(1.0, float(np.abs(b).max()), float(np.abs(problem.q).max()))
            assert kkt["y_eq"] == 0.0 and kkt["dual"] <= 1e-12, (m, kind, kkt)
            assert max(kkt["primal"], kkt["stat"]) <= ACCURACY_TOL * scale, (m, kind, kkt)
            assert kkt["comp"] <= 10 * ACCURACY_TOL * max(1.0, abs(f)), (m, kind, kkt)
            mine, theirs = polisher.polish(z, b, solver.dual), polisher.polish(zc, b, yc)
            assert mine.certified and theirs.certified, (m, kind, mine.reason, theirs.reason)
            du = np.abs(problem.first_input(mine.z) - problem.first_input(theirs.z)).max()
            worst["u"] = max(worst["u"], float(du))
    assert worst["objective"] <= OBJECTIVE_RTOL, worst
    assert worst["u"] <= POLISHED_U_TOL, worst


@needs_ipm
def test_auto_controller_runs_the_ipm(controller: Controller, cache_file: Path) -> None:
    """``Controller.load`` (auto) picks this solver and applies its polished answer, which is
    the clarabel controller's u to the polish's accuracy."""
    auto = Controller.load(cache_file, time_budget=np.inf)
    assert auto.backend_note == IPM_NOTE
    rng = np.random.default_rng(5)
    m = controller.indices[-1]
    k = controller.sequence_length - m
    for kind in ("boundary", "interior"):
        x = start_state(controller, kind, rng, index=m)
        mine, theirs = auto.step(x, k), controller.step(x, k)
        assert mine.mode == theirs.mode == "mpc" and mine.polished and theirs.polished
        assert np.abs(mine.u - theirs.u).max() <= POLISHED_U_TOL
        assert auto._workspace().backends[m].last_used == "ipm"


@needs_ipm
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("case", list(HAND_CASES))
def test_hand_built_problem_reaches_its_known_optimum(case: str, seed: int) -> None:
    """On a problem built around a KKT point (z*, y*), with f* = f(z*):

    * the IPM's duals lie in K* with zeros on the equality rows, and with y_E fitted its
      (z, y) is primal feasible and stationary, so weak duality gives
      0 ≤ f(z) − f* ≤ sᵀy (the gap, ≤ ~1e-7 relative); cvxpy finds f* to 1e-8;
    * with P ⪰ λ I, strong convexity and the optimality of z* give
      ½ λ ‖z − z*‖² ≤ f(z) − f* ≤ sᵀy: the raw z is only √gap-close (measured up to 1e-4,
      Clarabel's at the same gap no closer), cvxpy's z within √(2·1e-8/λ); at the LP's
      non-degenerate vertex the error is of the order of the gap (≤ 1e-5);
    * polished, z = z* to 1e-9 (what the controller applies)."""
    problem, b, z_star, _ = _built_around_optimum(case, seed)
    solver = DenseIPM(problem, tol=ACCURACY_TOL)
    ok, words, z, _ = solver.solve(b)
    assert ok, words
    f, f_star = _objective(problem, z), _objective(problem, z_star)
    scale = max(1.0, abs(f_star))
    kkt = _kkt(problem, b, z, solver.dual)
    assert kkt["y_eq"] == 0.0 and kkt["dual"] <= 1e-12, kkt
    assert max(kkt["primal"], kkt["stat"]) <= 1e-8 * max(1.0, float(np.abs(problem.q).max()))
    assert -1e-8 * scale <= f - f_star <= 1.01 * kkt["gap"] + 1e-8 * scale
    assert kkt["gap"] <= 10 * ACCURACY_TOL * scale and f - f_star <= OBJECTIVE_RTOL * scale
    f_cvx, z_cvx = _cvxpy(problem, b)
    assert abs(f_cvx - f_star) <= 1e-8 * scale
    if HAND_CASES[case][2] == "pd":
        curvature = float(np.linalg.eigvalsh(_dense_P(problem))[0])
        assert np.linalg.norm(z - z_star) <= np.sqrt(2.02 * kkt["gap"] / curvature)
        assert np.linalg.norm(z_cvx - z_star) <= np.sqrt(2.02 * 1e-8 * scale / curvature)
    else:
        assert np.abs(z - z_star).max() <= 1e-5 and np.abs(z_cvx - z_star).max() <= 1e-6
    polished = Polisher(problem).polish(z, b, solver.dual)
    assert polished.certified, polished.reason
    assert np.abs(polished.z - z_star).max() <= 1e-9


def _contradiction(case: str) -> tuple[ConicProblem, np.ndarray]:
    """min ½‖z‖² over an empty set, with ‖z‖ ≤ 5 as a second-order cone and: z₀ ≤ 1 and
    z₀ ≥ 2 (non-negative rows), z₀ = 3 and z₀ ≤ 1 (a zero row against a cone), or z₀ = 1
    and z₀ = 2 (two zero rows)."""
    e0 = np.eye(3)[:1]
    soc = np.vstack([np.zeros((1, 3)), -np.eye(3)])
    rows, b, cones = {
        "nonneg rows": ([e0, -e0], [1.0, -2.0], [("nonneg", 2)]),
        "zero row against a cone": ([e0, e0], [3.0, 1.0], [("zero", 1), ("nonneg", 1)]),
        "inconsistent zero rows": ([e0, e0], [1.0, 2.0], [("zero", 2)]),
    }[case]
    A, b = np.vstack([*rows, soc]), np.r_[b, 5.0, 0.0, 0.0, 0.0]
    return _hand_problem(np.eye(3), np.zeros(3), A, b, [*cones, ("soc", 4)]), b


@needs_ipm
@pytest.mark.parametrize(
    "case",
    [
        "nonneg rows",
        "zero row against a cone",
        # z₀ = 1 and z₀ = 2: the elimination alone would return the least-squares point
        # z₀ = 1.5 as "solved"; the rank-deficient rows' consistency check refuses it
        "inconsistent zero rows",
    ],
)
def test_infeasible_problem_is_left_to_clarabel(case: str) -> None:
    """The IPM has no certificate: it does not report "solved"; behind the ladder Clarabel
    answers "infeasible" and is named as the solver used."""
    problem, b = _contradiction(case)
    ok, words, _, _ = DenseIPM(problem).solve(b)
    assert not ok and words != "solved"
    ladder = dense_ipm_factory(backend_factory("clarabel"))(problem)
    ok, words, _, _ = ladder.solve(b)
    assert not ok and words.startswith("infeasible"), words
    assert "(Clarabel; the ipm solver: " in words, words
    assert ladder.last_used == "clarabel"


@needs_ipm
def test_repeated_equality_rows_are_solved() -> None:
    """Rank-deficient but consistent zero rows (z₀ = 1 twice) with ‖z‖ ≤ 2 and the cost
    ½‖z − (0, 3, 3)‖²: the optimum is z₀ = 1 and (z₁, z₂) the projection of (3, 3) onto the
    disc of radius √3, i.e. √1.5·(1, 1); polished, the IPM's answer reaches it."""
    e0 = np.eye(3)[:1]
    A = np.vstack([e0, e0, np.zeros((1, 3)), -np.eye(3)])
    b = np.r_[1.0, 1.0, 2.0, 0.0, 0.0, 0.0]
    problem = _hand_problem(np.eye(3), -np.r_[0.0, 3.0, 3.0], A, b, [("zero", 2), ("soc", 4)])
    solver = DenseIPM(problem)
    ok, words, z, _ = solver.solve(b)
    exact = np.r_[1.0, np.sqrt(1.5), np.sqrt(1.5)]
    assert ok, words
    assert abs(z[0] - 1.0) <= 1e-12 and np.abs(z - exact).max() <= 1e-6
    polished = Polisher(problem).polish(z, b, solver.dual)
    assert polished.certified and np.abs(polished.z - exact).max() <= 1e-12


@needs_ipm
def test_iteration_limit_hands_over_to_clarabel(controller: Controller) -> None:
    """With two iterations allowed the IPM stops unsolved; the ladder then returns
    Clarabel's solution and duals, while with the default limit it answers itself."""
    m = controller.indices[-1]
    problem = controller.problems[m]
    b = problem.b(start_state(controller, "boundary", np.random.default_rng(2), index=m))
    ladder = LadderBackend(
        DenseIPM(problem, max_iter=2), backend_factory("clarabel")(problem), name="ipm"
    )
    ok, words, z, _ = ladder.solve(b)
    assert ok and ladder.last_used == "clarabel" and "iteration limit reached" in words
    status, zc, _ = _clarabel(problem, b)
    assert status in ("Solved", "AlmostSolved")
    assert abs(_objective(problem, np.asarray(z)) - _objective(problem, zc)) <= 1e-6
    fast = dense_ipm_factory(backend_factory("clarabel"))(problem)
    assert fast.solve(b)[0] and fast.last_used == "ipm"


@needs_ipm
def test_bad_b_is_refused_or_unsolved() -> None:
    """A b of the wrong shape raises ValueError; a NaN or an infinity in any single row (or
    everywhere) is never reported "solved"; the next finite b solves as before."""
    problem, b, _, _ = _built_around_optimum("mixed, P > 0")
    solver = DenseIPM(problem)
    for bad in (b[:-1], b[None], np.r_[b, 0.0]):
        with pytest.raises(ValueError, match="b must have shape"):
            solver.solve(bad)
    _, _, reference, _ = solver.solve(b)
    for value in (np.nan, np.inf, -np.inf):
        for row in [*range(b.size), slice(None)]:
            bad = b.copy()
            bad[row] = value
            ok, words, _, _ = solver.solve(bad)
            assert not ok and words != "solved", (value, row)
    ok, _, z, _ = solver.solve(b)
    assert ok and np.array_equal(z, reference)


def test_missing_extension_is_refused_with_its_reason(
    cache_file: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Without the extension: DenseIPM and ``backend_factory("ipm")`` raise ValueError with
    the reason; ``Controller.load`` (auto) falls back to Clarabel and says why."""
    why = "the extension ccgmpc.runtime._ipm was not built (test)"
    monkeypatch.setattr(ipm, "load_extension", lambda *args: (None, why))
    assert ipm.compiled_library() == (None, why)
    problem = _contradiction("nonneg rows")[0]
    with pytest.raises(ValueError, match=r"not available: .*\(test\)"):
        DenseIPM(problem)
    with pytest.raises(ValueError, match=r"not available: .*\(test\)"):
        backend_factory("ipm")
    c = Controller.load(cache_file, time_budget=np.inf)
    assert f"no dense interior-point solver: {why}" in c.backend_note
    note = choose_backend("auto", [problem], cache_file=cache_file).note
    assert f"no dense interior-point solver: {why}" in note
    assert "ipm" not in c.backend_note.split(";")[0]
    m = c.indices[-1]
    x = start_state(c, "interior", np.random.default_rng(1), index=m)
    assert c.step(x, c.sequence_length - m).mode == "mpc"
    assert getattr(c._workspace().backends[m], "name", "clarabel") != "ipm"


@needs_ipm
def test_two_threads_give_the_sequential_answers(controller: Controller) -> None:
    """Two solvers of the same problem, each in its own thread, solving interleaved lists of
    states at the same time, return bit for bit what one solver returns sequentially."""
    m = controller.indices[-1]
    problem = controller.problems[m]
    rng = np.random.default_rng(4)
    kinds = ("boundary", "interior") * 8
    bs = [problem.b(start_state(controller, k, rng, index=m)) for k in kinds]
    sequential = DenseIPM(problem)
    expected = []
    for b in bs:
        _, _, z, _ = sequential.solve(b)
        expected.append((z, sequential.dual.copy()))
    results: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {0: [], 1: []}
    barrier = threading.Barrier(2)

    def run(worker: int) -> None:
        solver = DenseIPM(problem)
        barrier.wait()
        for _ in range(5):
            for b in bs[worker::2] + bs[1 - worker :: 2]:
                _, _, z, _ = solver.solve(b)
                results[worker].append((z, solver.dual.copy()))

    threads = [threading.Thread(target=run, args=(w,)) for w in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for worker in (0, 1):
        order = list(range(len(bs)))[worker::2] + list(range(len(bs)))[1 - worker :: 2]
        assert len(results[worker]) == 5 * len(bs)
        for j, (z, y) in enumerate(results[worker]):
            z0, y0 = expected[order[j % len(bs)]]
            assert np.array_equal(z, z0) and np.array_equal(y, y0)


def _pulled_to(c: Controller, axis: int, sign: float, factor: float) -> np.ndarray:
    """centre + factor·(p − centre) for the support point p of S_J in direction sign·e_axis."""
    S = c.sequence[c.sequence_length]
    centre = S.center_point()
    return centre + factor * (S.support_point(sign * np.eye(S.dim)[axis]) - centre)


@needs_ipm
@pytest.mark.parametrize(("axis", "sign"), [(0, 1.0), (1, -1.0)])
def test_refine_makes_a_barely_feasible_state_exact(
    cache_file: Path, axis: int, sign: float
) -> None:
    """Regression (bench_tick_cases' boundary states, 1e-7 inside S_J): the polish of the
    loose answer fails there (the active set is ambiguous), and before ``refine`` every such
    tick went on to two Clarabel retries (4.7 ms median).  Continuing the same iteration to
    REFINE_TOL gives an answer whose polish certifies; the tick applies it without a retry,
    equal to the polished tight Clarabel solution."""
    c = Controller.load(cache_file)
    J = c.sequence_length
    x = _pulled_to(c, axis, sign, 1 - 1e-7)
    problem = c.problems[J]
    b = problem.b(x)
    solver = DenseIPM(problem)  # the IPM_TOL answer itself (no early stop by default)
    ok, words, z, _ = solver.solve(b)
    assert ok, words
    polisher = Polisher(problem)
    assert not polisher.polish(z, b, solver.dual).certified
    stages = []
    while (step := solver.refine()) is not None:  # to IPM_TOL if it stopped early, then REFINE_TOL
        stages.append(step)
    refined, more = stages[-1][0], sum(its for _, its in stages)
    assert len(stages) == 2 and 0 < more <= ipm.MAX_ITER
    assert polisher.polish(refined, b, solver.dual).certified

    res = c.step(x, 0)
    assert res.mode == "mpc" and res.index == J and res.polished, res.status
    assert "retry" not in res.status
    reference = clarabel.DefaultSolver(
        sp.triu(problem.P, format="csc"), problem.q, problem.A, b,
        clarabel_cones(problem.cones), clarabel_settings(TIGHT_CLARABEL),
    ).solve()  # fmt: skip
    exact = polisher.polish(np.array(reference.x), b, np.array(reference.z))
    assert exact.certified
    assert np.abs(res.u - problem.first_input(exact.z)).max() <= POLISHED_U_TOL


@needs_ipm
def test_an_infeasible_solve_stops_at_a_farkas_direction(cache_file: Path) -> None:
    """Regression (bench_tick_cases' states 5 % outside S_J): the IPM ran to its iteration
    limit on every infeasible index of the ladder.  It now stops within a few iterations
    with a dual that is a Farkas direction, checked here in the original variables with
    numpy: y_K ∈ K*, bᵀy < 0 and ‖Aᵀy‖∞ ≤ FARKAS·|bᵀy| once the equality duals are fitted
    by least squares; Clarabel, asked independently, says infeasible."""
    c = Controller.load(cache_file)
    J = c.sequence_length
    x = _pulled_to(c, 0, 1.0, 1.05)
    problem = c.problems[J]
    b = problem.b(x)
    solver = DenseIPM(problem)
    ok, words, _, its = solver.solve(b)
    assert ok is SolveStatus.FARKAS_HINT and words.startswith("stopped at a Farkas"), words
    assert its <= ipm.MAX_ITER // 2
    A = problem.A.toarray()
    y = np.array(solver.dual)
    eq = np.concatenate(
        [np.arange(r.start, r.stop) for k, r in _blocks(problem) if k == "zero"] + [[]]
    ).astype(int)
    y[eq] = np.linalg.lstsq(A[eq].T, -(A.T @ y), rcond=None)[0]
    for kind, rows in _blocks(problem):
        if kind == "nonneg":
            assert (y[rows] >= 0).all()
        elif kind == "soc":
            assert y[rows][0] >= np.linalg.norm(y[rows][1:])
    assert b @ y < 0 and np.abs(A.T @ y).max() <= ipm.FARKAS * abs(b @ y)
    verdict = clarabel.DefaultSolver(
        sp.triu(problem.P, format="csc"), problem.q, problem.A, b,
        clarabel_cones(problem.cones), clarabel_settings(None),
    ).solve()  # fmt: skip
    assert str(verdict.status) == "PrimalInfeasible"


@needs_ipm
def test_without_the_polish_the_dense_solver_stops_at_the_tight_tolerance(
    cache_file: Path,
) -> None:
    """Regression: with ``polish=False`` the dense solver kept the polish's loose stop
    (1e-5) and applied u(0) up to 2.5e-2 from the KKT point (bench_step's "unpolished"
    figure); it now stops at UNPOLISHED_IPM_TOL, as close as Clarabel's own unpolished
    answer (within 1.5e-3 there, so the bound is 5e-3)."""
    plain = Controller.load(cache_file, polish=False)
    exact = Controller.load(cache_file)
    rng = np.random.default_rng(7)
    worst = 0.0
    for m in (1, 6, plain.sequence_length):
        k = plain.sequence_length - m
        for kind in ("boundary", "interior") * 3:
            x = start_state(plain, kind, rng, index=m)
            one, two = plain.step(x, k), exact.step(x, k)
            assert one.mode == two.mode == "mpc" and two.polished and not one.polished
            worst = max(worst, float(np.abs(one.u - two.u).max()))
    assert plain._workspace().backend(plain.indices[-1], 0)._fast._tol == ipm.UNPOLISHED_IPM_TOL
    assert worst <= 5e-3, worst


@pytest.mark.slow
@needs_ipm
def test_edge_of_a_long_sequence_is_solved_within_the_iteration_limit(tmp_path: Path) -> None:
    """Regression (issue 21, J = 24: configs/phantom4pro.yaml with ``n_horizons: 6``):
    support points of S_24 pulled in by 1e-9 take the dense solver 30 to 45 iterations.
    At MAX_ITER = 30 most of them stopped at the limit, Clarabel solved the index again
    and 77 of 200 such ticks fell back on the time budget.  Now the dense solver solves
    each, and the tick applies a polished u(0) equal to that of the polished tight
    Clarabel solution."""
    from ccgmpc.offline.pipeline import build

    text = (Path(__file__).resolve().parents[1] / "configs" / "phantom4pro.yaml").read_text()
    assert text.count("n_horizons: 3") == 1
    spec = tmp_path / "phantom4pro_j24.yaml"
    spec.write_text(text.replace("n_horizons: 3", "n_horizons: 6"))
    c = Controller.load(build(spec, "robust", tmp_path / "cache").path, time_budget=np.inf)
    J = c.sequence_length
    assert J == 24
    problem, S = c.problems[J], c.sequence[J]
    centre = S.center_point()
    solver, polisher = DenseIPM(problem), Polisher(problem)
    iterations, compared = [], 0
    for d in np.random.default_rng(3).standard_normal((4, S.dim)):
        x = centre + (1 - 1e-9) * (S.support_point(d / np.linalg.norm(d)) - centre)
        b = problem.b(x)
        status, words, _, its = solver.solve(b)
        assert status is SolveStatus.SOLVED, words
        iterations.append(its)
        res = c.step(x, 0)
        assert res.mode == "mpc" and res.index == J and "Clarabel" not in res.status, res.status
        reference = clarabel.DefaultSolver(
            sp.triu(problem.P, format="csc"), problem.q, problem.A, b,
            clarabel_cones(problem.cones), clarabel_settings(TIGHT_CLARABEL),
        ).solve()  # fmt: skip
        exact = polisher.polish(np.array(reference.x), b, np.array(reference.z))
        if res.polished and exact.certified:
            assert np.abs(res.u - problem.first_input(exact.z)).max() <= POLISHED_U_TOL
            compared += 1
    assert max(iterations) > 30 and compared >= 2, (iterations, compared)


@needs_ipm
def test_the_early_stop_saves_iterations_at_the_edge_and_its_refine_goes_in_stages(
    cache_file: Path,
) -> None:
    """At the edge of S_J the early stop (``EARLY_TOL``, ``SPLIT``) ends the solve before
    ``IPM_TOL`` on some states and never after it; every polish that certifies gives the
    u(0) of the polished ``IPM_TOL`` answer; ``refine`` after an early stop first continues
    to ``IPM_TOL`` (the scaled residuals then meet it, and the iterate is the one the solve
    without the early stop ends at), then to ``REFINE_TOL``, then has nothing left."""
    c = Controller.load(cache_file)
    J = c.sequence_length
    problem, S = c.problems[J], c.sequence[J]
    centre = S.center_point()
    early, plain = DenseIPM(problem, early_tol=ipm.EARLY_TOL), DenseIPM(problem)
    polisher = Polisher(problem)
    saved = compared = 0
    for d in np.random.default_rng(3).standard_normal((16, S.dim)):
        b = problem.b(centre + (1 - 1e-7) * (S.support_point(d / np.linalg.norm(d)) - centre))
        ok0, _, z0, n0 = plain.solve(b)
        ok, words, z, n = early.solve(b)
        assert ok0 and ok, words
        assert n <= n0
        first, reference = polisher.polish(z, b, early.dual), polisher.polish(z0, b, plain.dual)
        if first.certified and reference.certified:
            compared += 1
            gap = np.abs(problem.first_input(first.z) - problem.first_input(reference.z)).max()
            assert gap <= POLISHED_U_TOL
        saved += n < n0
        step = early.refine()  # to IPM_TOL: further iterations only after an early stop
        assert step is not None and (step[1] > 0) == (n < n0)
        assert max(early.residuals[:2]) <= ipm.IPM_TOL
        if n < n0:  # the iterate of the solve without the early stop
            assert np.array_equal(step[0], z0)
        assert early.refine() is not None  # to REFINE_TOL
        assert early.refine() is None
    assert saved >= 4 and compared >= 12
