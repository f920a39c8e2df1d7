"""MPC problem family → cvxpy DPP problems → :class:`~ccgmpc.data.conic.ConicProblem`.

One problem of the family is thesis eq. 4.22 with the nominal model and extra
stage constraints x(i) ∈ S:

    min  Σ_{i<N} x(i)ᵀ Q x(i) + u(i)ᵀ R u(i)  +  x(N)ᵀ P x(N)
    s.t. x(0) = x̂                               (x̂ the measured state, the only parameter)
         x(i+1) = A x(i) + B u(i),   u(i) ∈ U    i = 0..N−1
         x(i) ∈ X                                i = 1..N−1
         x(i) ∈ S                                for every stage set (i, S)

A CCG constraint x ∈ S = {G ξ + c : A_S ξ = b_S, ξ ∈ C_1 × … × C_p} is written
with an auxiliary ξ: x = G ξ + c, A_S ξ = b_S, −1 ≤ ξ_b ≤ 1 for ℓ∞ blocks and
(1, ξ_b) ∈ SOC for ℓ2 blocks.  Since x(0) is a variable tied to x̂ by an
equality, x̂ enters only the right-hand side b of the canonical form; the
compiler reads b(x̂) = b₀ + B_x x̂ from cvxpy's canonicalisation at x̂ = 0 and at
the unit vectors (docs/design.md, "Compiled problems") and checks that P, q and A do not move.

The variables are laid out so that the stacked solution vector holds u(0),
u(1), … and x(0), x(1), … contiguously (cvxpy flattens column-major, so the
cvxpy variables are ``u`` of shape (n_u, N) and ``x`` of shape (n_x, N+1):
column i is u(i) or x(i)).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import clarabel
import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ccgmpc.data.conic import (
    ConeName,
    ConicProblem,
    ProblemRole,
    clarabel_cones,
    clarabel_settings,
)
from ccgmpc.data.design import Design
from ccgmpc.design.model import Model
from ccgmpc.sets import CCG
from ccgmpc.sets.norms import norm_blocks

StageSet = tuple[int, CCG]
Cones = tuple[tuple[ConeName, int], ...]

ROLE_ROBUST: ProblemRole = "state_index"
"""Robust mode: ``ConicProblem.index`` is the state index m (x̂ ∈ S_m)."""
ROLE_THESIS: ProblemRole = "terminal_index"
"""Thesis mode: ``ConicProblem.index`` is the terminal-set index j (x(N) ∈ X_j)."""


class MPCProblem(NamedTuple):
    """A DPP problem of eq. 4.22 and its handles: u[:, i] is u(i), x[:, i] is x(i)."""

    problem: cp.Problem
    x_param: cp.Parameter
    u_var: cp.Variable
    x_var: cp.Variable


@dataclass(frozen=True)
class FamilyMember:
    """One problem of a family: its index, what the index means, its stage sets, and
    ``region``, a set of states at which the design makes the problem feasible."""

    index: int
    role: ProblemRole
    stage_sets: tuple[StageSet, ...]
    region: CCG


@dataclass(frozen=True)
class Parity:
    """Agreement of the conic data (solved by Clarabel directly) with cvxpy's solve.

    ``du0`` is max ‖Δu(0)‖∞ and ``dx`` max ‖Δx(·)‖∞ over states both found
    feasible; ``disagreements`` counts states only one of them found feasible.
    """

    du0: float
    dx: float
    compared: int
    disagreements: int


class CompileError(RuntimeError):
    """cvxpy's canonical form does not have the structure the runtime relies on."""


def in_ccg(expr: cp.Expression, S: CCG) -> list[cp.Constraint]:
    """Constraints encoding expr ∈ S.

    A product of boxes and balls (X and U of a spec) is written directly as
    ‖M_b(expr − c)‖ ≤ 1 per block (``sets.norms.norm_blocks``), which
    saves the generator vector and its equality rows; any other CCG goes
    through an auxiliary ξ: expr = G ξ + c, A ξ = b, ξ in the blocks.
    """
    if S.n_generators == 0:
        return [expr == S.c]
    try:
        blocks = norm_blocks(S)
    except ValueError:
        return _in_ccg_generators(expr, S)
    constraints: list[cp.Constraint] = []
    for kind, M, c in blocks:
        if kind == "linf":
            constraints += [M @ expr <= 1 + M @ c, M @ expr >= -1 + M @ c]
        else:
            constraints.append(cp.SOC(cp.Constant(1.0), M @ expr - M @ c))
    return constraints


def _in_ccg_generators(expr: cp.Expression, S: CCG) -> list[cp.Constraint]:
    xi = cp.Variable(S.n_generators)
    constraints: list[cp.Constraint] = [expr == S.G @ xi + S.c]
    if S.n_constraints:
        constraints.append(S.A @ xi == S.b)
    for kind, sl in S.blocks():
        if kind == "linf":
            constraints += [xi[sl] <= 1, xi[sl] >= -1]
        else:
            constraints.append(cp.SOC(cp.Constant(1.0), xi[sl]))
    return constraints


def cost_scale(model: Model) -> float:
    """Positive factor on the cost of eq. 4.22 so its largest weight is 5.

    The minimiser is unchanged; with the thesis' Q = 1000 I the unscaled
    objective reaches 10⁴ and Clarabel needs more iterations on states near
    the boundary of the region (``scripts/bench_step.py`` measures it).
    """
    return 5.0 / max(float(np.abs(M).max()) for M in (model.Q, model.R, model.P))


def mpc_problem(model: Model, stage_sets: Sequence[StageSet]) -> MPCProblem:
    """The DPP problem of eq. 4.22 (module docstring) with the given stage sets."""
    n_x, n_u = model.B.shape
    N = model.N
    x_param = cp.Parameter(n_x, name="x0")
    u = cp.Variable((n_u, N), name="u")
    x = cp.Variable((n_x, N + 1), name="x")
    Q, R, P = (_symmetric(M) for M in (model.Q, model.R, model.P))
    constraints: list[cp.Constraint] = [x[:, 0] == x_param]
    cost: cp.Expression = cp.quad_form(x[:, N], P)
    for i in range(N):
        constraints.append(x[:, i + 1] == model.A @ x[:, i] + model.B @ u[:, i])
        constraints += in_ccg(u[:, i], model.U)
        if i >= 1:
            constraints += in_ccg(x[:, i], model.X)
        cost = cost + cp.quad_form(x[:, i], Q) + cp.quad_form(u[:, i], R)
    for i, S in stage_sets:
        if not 0 <= i <= N:
            raise ValueError(f"stage index {i} outside 0..{N}")
        constraints += in_ccg(x[:, i], S)
    problem = cp.Problem(cp.Minimize(cost_scale(model) * cost), constraints)
    if not problem.is_dpp():
        raise CompileError("the MPC problem is not DPP")
    return MPCProblem(problem, x_param, u, x)


def compile_problem(mpc: MPCProblem, index: int, role: ProblemRole) -> ConicProblem:
    """Clarabel-form data of ``mpc`` with b(x̂) = b₀ + B_x x̂ (module docstring).

    b₀ = b(0) and B_x[:, i] = b(e_i) − b(0), each from ``get_problem_data``;
    raises :class:`CompileError` if P, q or A differ between evaluations or if
    the canonical form uses a cone other than zero, non-negative and SOC.
    """
    n_x = mpc.x_param.size
    evaluations = [_canonical(mpc, v) for v in np.vstack([np.zeros(n_x), np.eye(n_x)])]
    P, q, A, b0, cones, data = evaluations[0]
    for i, (P_i, q_i, A_i, *_rest) in enumerate(evaluations[1:]):
        if not (_same(P_i, P) and np.array_equal(q_i, q) and _same(A_i, A)):
            raise CompileError(f"P, q or A of the canonical form depends on x̂[{i}]")
    Bx = np.column_stack([ev[3] - b0 for ev in evaluations[1:]])
    col = data[cp.settings.PARAM_PROB].var_id_to_col
    u_start, x_start = col[mpc.u_var.id], col[mpc.x_var.id]
    return ConicProblem(
        index=index,
        role=role,
        P=P,
        q=q,
        A=A,
        b0=b0,
        Bx=Bx,
        cones=cones,
        u_slice=(u_start, u_start + mpc.u_var.size),
        x_slice=(x_start, x_start + mpc.x_var.size),
        n_u=mpc.u_var.shape[0],
        n_x=n_x,
    )


def family(model: Model, design: Design) -> list[FamilyMember]:
    """The problem family of docs/architecture.md for ``design.mode``.

    Robust: for m = 1..J, x(1) ∈ Ŝ_{m−1} (``tightened[m−1]``); feasible on S_m.
    That one robust constraint carries the guarantee (x⁺ ∈ S_{m−1} for every
    d ∈ D); a terminal constraint x(N) ∈ S_{m−N} would add ~30 % to the solve
    time and nothing to the guarantee, so the horizon is shaped by the cost.

    Thesis: for j = 0..(n_horizons−1)·N, x(N) ∈ X_j (eq. 4.22); feasible on X_{min(j+N, J)}.
    """
    N, J = model.N, design.last_index
    seq = design.sequence
    if design.mode == "robust":
        if len(design.tightened) < J:
            raise ValueError(f"robust design needs {J} tightened sets, has {len(design.tightened)}")
        return [
            FamilyMember(m, ROLE_ROBUST, ((1, design.tightened[m - 1]),), seq[m])
            for m in range(1, J + 1)
        ]
    return [
        FamilyMember(j, ROLE_THESIS, ((N, seq[j]),), seq[min(j + N, J)])
        for j in range(max(J - N, 0) + 1)
    ]


def problem_family(model: Model, design: Design) -> list[ConicProblem]:
    """The compiled problems of :func:`family`, in index order."""
    return [
        compile_problem(mpc_problem(model, m.stage_sets), m.index, m.role)
        for m in family(model, design)
    ]


def solve_conic(conic: ConicProblem, x: np.ndarray) -> np.ndarray | None:
    """Solve the conic data at x̂ = x with Clarabel directly, with the runtime's settings
    (presolve off, default tolerances); None unless the status is ``Solved``."""
    solver = clarabel.DefaultSolver(
        conic.P, conic.q, conic.A, conic.b(x), clarabel_cones(conic.cones), clarabel_settings()
    )
    solution = solver.solve()
    return np.asarray(solution.x) if str(solution.status) == "Solved" else None


def verify_against_cvxpy(conic: ConicProblem, mpc: MPCProblem, states: np.ndarray) -> Parity:
    """Solve ``conic`` directly and ``mpc`` through cvxpy (Clarabel) at each state.

    Both are fresh solver set-ups with Clarabel's default tolerances, so equal
    data gives equal iterates: the comparison tests the data, not the solver.
    (cvxpy's ``warm_start`` would reuse the solver with the first state's
    equilibration, and u(0) at Clarabel's default tolerances is itself only
    accurate to ~1e-4 on the Phantom problems.)
    """
    du0 = dx = 0.0
    compared = disagreements = 0
    for x in np.atleast_2d(states):
        z = solve_conic(conic, x)
        mpc.x_param.value = x
        mpc.problem.solve(solver=cp.CLARABEL, warm_start=False)
        reference_ok = mpc.problem.status == cp.OPTIMAL
        if (z is not None) != reference_ok:
            disagreements += 1
        elif z is not None:
            compared += 1
            du0 = max(du0, _max_abs(conic.first_input(z) - mpc.u_var.value[:, 0]))
            dx = max(dx, _max_abs(conic.states(z) - mpc.x_var.value.T))
    return Parity(du0, dx, compared, disagreements)


def _canonical(
    mpc: MPCProblem, x: np.ndarray
) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray, Cones, dict[str, Any]]:
    """(triu P, q, A, b, cones, data) of cvxpy's Clarabel canonicalisation at x̂ = x.

    P is stored as its upper triangle, as cvxpy's Clarabel interface passes it.
    """
    mpc.x_param.value = x
    data, _, _ = mpc.problem.get_problem_data(cp.CLARABEL)
    q = np.asarray(data[cp.settings.C], dtype=float)
    P_full = data.get(cp.settings.P, sp.csc_matrix((q.size, q.size)))
    P = sp.csc_matrix(sp.triu(P_full))
    A = sp.csc_matrix(data[cp.settings.A])
    b = np.asarray(data[cp.settings.B], dtype=float)
    return P, q, A, b, _cones(data["dims"]), data


def _cones(dims: Any) -> Cones:
    """The (kind, dim) list of a cvxpy ConeDims in Clarabel's order: zero, nonneg, soc."""
    for other in ("exp", "psd", "p3d", "pnd"):
        if getattr(dims, other, None):
            raise CompileError(f"canonical form uses a {other} cone; only zero/nonneg/soc allowed")
    cones: list[tuple[ConeName, int]] = []
    if dims.zero:
        cones.append(("zero", int(dims.zero)))
    if dims.nonneg:
        cones.append(("nonneg", int(dims.nonneg)))
    cones += [("soc", int(d)) for d in dims.soc]
    return tuple(cones)


def _same(X: sp.csc_matrix, Y: sp.csc_matrix) -> bool:
    return X.shape == Y.shape and (X != Y).nnz == 0


def _symmetric(M: np.ndarray) -> np.ndarray:
    M = np.asarray(M, dtype=float)
    return (M + M.T) / 2


def _max_abs(v: np.ndarray) -> float:
    return float(np.max(np.abs(v), initial=0.0))
