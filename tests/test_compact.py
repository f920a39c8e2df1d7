"""The compact form against the compiled problems: same polished u(0), sound row removals."""

from __future__ import annotations

from functools import cache
from typing import Any

import clarabel
import cvxpy as cp
import numpy as np
import pytest

from ccgmpc.data.conic import ConicProblem, clarabel_cones, clarabel_settings
from ccgmpc.design.designer import make_design
from ccgmpc.design.model import Model
from ccgmpc.offline import compile as cc
from ccgmpc.offline.compact import CompactResult, compact, conditioning
from ccgmpc.runtime.checks import SolutionCheck
from ccgmpc.runtime.polish import Polisher

TIGHT = {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9}


@cache
def _family() -> tuple[Model, Any, list[Any], list[ConicProblem], list[CompactResult]]:
    from tests.conftest import _model

    model = _model("phantom4pro")
    design = make_design(model, mode="robust")
    members = cc.family(model, design)
    problems = [
        cc.compile_problem(cc.mpc_problem(model, m.stage_sets), m.index, m.role) for m in members
    ]
    compacts = [
        compact(p, model.A, model.B, model.U, m.stage_sets)
        for p, m in zip(problems, members, strict=True)
    ]
    return model, design, members, problems, compacts


@pytest.fixture(scope="module")
def family() -> tuple[Model, Any, list[Any], list[ConicProblem], list[CompactResult]]:
    return _family()


def _polished(problem: ConicProblem, x: np.ndarray, polisher: Polisher) -> np.ndarray | None:
    b = problem.b(x)
    solver = clarabel.DefaultSolver(
        problem.P, problem.q, problem.A, b, clarabel_cones(problem.cones), clarabel_settings(TIGHT)
    )
    sol = solver.solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        return None
    result = polisher.polish(np.asarray(sol.x), b, np.asarray(sol.z))
    return problem.first_input(result.z) if result.certified else None


def _states(S: Any, rng: np.random.Generator) -> list[np.ndarray]:
    """Two interior samples and two boundary points (support points pulled in by 1e-6)."""
    centre = S.center_point()
    boundary = [S.support_point(d) for d in rng.normal(size=(2, S.dim))]
    return [*S.sample(2, rng), *(p + 1e-6 * (centre - p) for p in boundary)]


def test_sizes_match_the_measured_compact_form(family: Any) -> None:
    _, _, _, problems, compacts = family
    first = compacts[0].problem
    assert (problems[0].n_variables, problems[0].n_rows) == (126, 191)
    assert (first.n_variables, first.n_rows) == (24, 49)
    for p, r in zip(problems, compacts, strict=True):
        assert r.problem.n_variables < p.n_variables and r.problem.n_rows < p.n_rows
        assert conditioning(r.problem) < 1e3


def test_compact_polished_first_input_equals_the_original(family: Any) -> None:
    _, design, members, problems, compacts = family
    rng = np.random.default_rng(0)
    compared = 0
    for p, r, m in zip(problems, compacts, members, strict=True):
        pol_orig, pol_comp = Polisher(p), Polisher(r.problem)
        for x in _states(design.sequence[m.index], rng):
            u_orig, u_comp = _polished(p, x, pol_orig), _polished(r.problem, x, pol_comp)
            if u_orig is None or u_comp is None:
                continue
            compared += 1
            # both pass the KKT check with residuals near 1e-13; the active-set systems
            # amplify that by up to ~1e4, so two exact answers agree to 1e-8, not 1e-9
            assert np.abs(u_orig - u_comp).max() <= 1e-8, (m.index, x)
    assert compared >= 2 * len(problems)


def test_lifted_solution_satisfies_the_original_rows(family: Any) -> None:
    _, design, members, problems, compacts = family
    rng = np.random.default_rng(1)
    for p, r, m in list(zip(problems, compacts, members, strict=True))[:: len(problems) - 1]:
        c = r.problem
        x = design.sequence[m.index].sample(1, rng)[0]
        sol = clarabel.DefaultSolver(
            c.P, c.q, c.A, c.b(x), clarabel_cones(c.cones), clarabel_settings(TIGHT)
        ).solve()
        z_full = c.full(np.asarray(sol.x), x)
        assert SolutionCheck(p).violation(z_full, p.b(x)) <= 1e-7
        assert np.allclose(c.states(np.asarray(sol.x), x)[0], x)


def _reachable_support(model: Model, S: Any, s: int, i: int, a: np.ndarray) -> float:
    """max aᵀx(i) over x(s) ∈ S, x(j+1) = A x(j) + B u(j), u(j) ∈ U, solved by cvxpy."""
    n_x, n_u = model.B.shape
    xs = cp.Variable((n_x, i - s + 1))
    us = cp.Variable((n_u, max(i - s, 1)))
    cons = cc.in_ccg(xs[:, 0], S)
    for j in range(i - s):
        cons += [xs[:, j + 1] == model.A @ xs[:, j] + model.B @ us[:, j]]
        cons += cc.in_ccg(us[:, j], model.U)
    prob = cp.Problem(cp.Maximize(a @ xs[:, -1]), cons)
    prob.solve(solver=cp.CLARABEL)
    assert prob.status == cp.OPTIMAL
    return float(prob.value)


def test_every_removed_row_is_implied_by_an_independent_support_problem(family: Any) -> None:
    model, _, members, problems, compacts = family
    checked = 0
    for p, r, m in list(zip(problems, compacts, members, strict=True))[:: len(problems) - 1]:
        s, S = min(m.stage_sets, key=lambda st: st[0])
        assert r.claim is not None and r.claim.passed
        A = p.A.toarray()
        for removal in r.removals:
            i = removal.stage
            cols = slice(p.x_slice[0] + i * p.n_x, p.x_slice[0] + (i + 1) * p.n_x)
            if removal.kind == "box":
                (row,) = removal.rows
                h = _reachable_support(model, S, s, i, A[row, cols])
                assert h <= p.b0[row] + 1e-7
                assert p.b0[row] - h >= removal.margin - 1e-6  # the claim's margin is sound
            else:
                tail = list(removal.rows[1:])
                M, m0 = A[tail, cols], p.b0[tail]
                for d in np.random.default_rng(2).normal(size=(8, len(tail))):
                    d /= np.linalg.norm(d)
                    h = _reachable_support(model, S, s, i, M.T @ d) - d @ m0
                    assert h <= 1.0 + 1e-7
            checked += 1
    assert checked > 0
