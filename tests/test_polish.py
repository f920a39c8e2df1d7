"""The active-set polish and KKT check against closed forms and the controller's fallback."""

from __future__ import annotations

from pathlib import Path

import clarabel
import numpy as np
import scipy.sparse as sp

from ccgmpc.data.conic import ConicProblem, clarabel_cones, clarabel_settings
from ccgmpc.runtime import Controller
from ccgmpc.runtime.polish import KKTTolerances, Polisher
from ccgmpc.sim.linear import start_state


def _ball_problem(c: np.ndarray) -> ConicProblem:
    """min ½‖z − c‖² s.t. z₀ ≤ 0.5 and ‖z‖₂ ≤ 1, in Clarabel form (x enters nowhere)."""
    n = c.size
    A = sp.csc_matrix(np.vstack([np.eye(n)[:1], np.zeros((1, n)), -np.eye(n)]))
    b0 = np.concatenate([[0.5, 1.0], np.zeros(n)])
    return ConicProblem(
        index=1, role="state_index", P=sp.csc_matrix(np.eye(n)), q=-c, A=A, b0=b0,
        Bx=np.zeros((n + 2, 1)), cones=(("nonneg", 1), ("soc", n + 1)),
        u_slice=(0, n), x_slice=(0, 0), n_u=n, n_x=1,
    )  # fmt: skip


def _clarabel(problem: ConicProblem, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    settings = clarabel_settings({"tol_gap_abs": 1e-6, "tol_gap_rel": 1e-6, "tol_feas": 1e-6})
    solver = clarabel.DefaultSolver(
        problem.P, problem.q, problem.A, b, clarabel_cones(problem.cones), settings
    )
    sol = solver.solve()
    return np.asarray(sol.x), np.asarray(sol.z)


def test_polish_reaches_the_closed_form_projection() -> None:
    # the ball alone is active: z* = c/‖c‖ (the first coordinate stays below 0.5)
    c = np.array([0.3, 2.0, -1.0])
    p = _ball_problem(c)
    z, y = _clarabel(p, p.b0)
    result = Polisher(p).polish(z, p.b0, y)
    assert result.certified
    assert np.abs(result.z - c / np.linalg.norm(c)).max() <= 1e-12


def test_polish_with_both_constraints_active() -> None:
    # z₀ = 0.5 and ‖z‖ = 1: the rest is the projection of c₁: onto the sphere of radius √0.75
    c = np.array([3.0, 1.0, 1.0])
    p = _ball_problem(c)
    z, y = _clarabel(p, p.b0)
    result = Polisher(p).polish(z, p.b0, y)
    rest = c[1:] / np.linalg.norm(c[1:]) * np.sqrt(0.75)
    assert result.certified
    assert np.abs(result.z - np.r_[0.5, rest]).max() <= 1e-12
    assert result.kkt is not None and result.kkt.stationarity <= 1e-12


def test_kkt_check_rejects_a_perturbed_point() -> None:
    c = np.array([3.0, 1.0, 1.0])
    p = _ball_problem(c)
    z, y = _clarabel(p, p.b0)
    polisher = Polisher(p)
    good = polisher.polish(z, p.b0, y)
    bad = polisher.kkt(good.z + np.array([0.0, -1e-4, 0.0]), good.y, p.b0)
    assert not bad.certified and bad.stationarity > 1e-6


def test_failed_polish_falls_back_to_the_interior_point_answer(cache_file: Path) -> None:
    c = Controller.load(cache_file)
    rng = np.random.default_rng(3)
    m = c.indices[-1]
    x = start_state(c, "interior", rng, index=m)
    k = c.sequence_length - m
    c.polish = False
    plain = c.step(x, k)
    c.polish = True
    polished = c.step(x, k)
    # tolerances nobody meets: the polish must report failure and the IPM answer is applied
    impossible = KKTTolerances(primal=-1.0, dual=-1.0, complementarity=-1.0, stationarity=-1.0)
    c._polishers = {i: Polisher(p, impossible) for i, p in c.problems.items()}
    failed = c.step(x, k)
    assert plain.mode == polished.mode == failed.mode == "mpc"
    assert not plain.polished and not failed.polished
    assert np.array_equal(failed.u, plain.u)
    if polished.polished:
        assert np.abs(polished.u - plain.u).max() <= 1e-3
