"""Compiler: eq. 4.22 as DPP, its Clarabel data b(x) = b₀ + B_x x, parity with cvxpy.

The helpers here (a small triple-integrator-like spec, hand-made designs) are
shared with test_cache.py and test_build.py.
"""

from __future__ import annotations

from types import SimpleNamespace

import cvxpy as cp
import numpy as np
import pytest
import scipy.sparse as sp
import yaml

from ccgmpc.data.certificate import Certificate, Claim
from ccgmpc.data.design import Design, Handover
from ccgmpc.design.model import Model, build_model, triple_integrator
from ccgmpc.design.spec import parse_spec
from ccgmpc.offline.compile import (
    ROLE_ROBUST,
    ROLE_THESIS,
    CompileError,
    _cones,
    compile_problem,
    family,
    mpc_problem,
    problem_family,
    solve_conic,
    verify_against_cvxpy,
)
from ccgmpc.sets import CCG
from ccgmpc.sets.norms import norm_blocks

PARITY = 1e-6


def small_spec_text(axes: int = 1, Q: float = 1000.0, N: int = 3, n_horizons: int = 2) -> str:
    """A ``linear`` spec of a triple integrator with ``axes`` axes (Ts = 0.1)."""
    A, B = triple_integrator(0.1, axes)
    doc = {
        "name": f"ti{axes}",
        "system": {
            "kind": "linear",
            "A": A.tolist(),
            "B": B.tolist(),
            "X": {"box": {"half_widths": [10.0] * axes + [7.0] * axes + [13.0] * axes}},
            "U": {"ball": {"radius": 10.0}},
            "D": {"box": {"half_widths": [0.0] * (2 * axes) + [0.05] * axes}},
        },
        "controller": {
            "Ts": 0.1,
            "N": N,
            "n_horizons": n_horizons,
            "Q": [Q] * axes + [100.0] * axes + [10.0] * axes,
            "R": [0.1] * axes,
        },
    }
    return yaml.safe_dump(doc)


def small_model(axes: int = 1, **kwargs: float) -> Model:
    """The model of :func:`small_spec_text`."""
    return build_model(parse_spec(small_spec_text(axes, **kwargs), f"ti{axes}"))


def hand_design(model: Model, mode: str = "thesis", half_width: float = 0.5) -> Design:
    """X_0 = box(half_width), X_j = (A⁻¹X_{j−1} ⊕ (−A⁻¹B)U) ∩ X (Alg. 2), j ≤ n_horizons·N.

    In robust mode the "tightened" sets are the sequence itself (a stand-in with
    the right structure, not a robust design).
    """
    A_inv = np.linalg.inv(model.A)
    seq = [CCG.box(np.full(model.n_x, half_width))]
    for _ in range(model.N * model.n_horizons):
        step = seq[-1].affine_map(A_inv) + model.U.affine_map(-A_inv @ model.B)
        seq.append(step.intersect(model.X))
    claim = Claim.from_margin("terminal_in_X", "X_0 ⊆ X", "exact support", 1.0)
    return Design(
        solver_margin=1e-6,
        mode=mode,  # type: ignore[arg-type]
        terminal_method="box",
        sequence=tuple(seq),
        tightened=tuple(seq[:-1]) if mode == "robust" else (),
        handover=Handover(
            lqr_allowed=False,
            reason="hand-made design",
            box_lo=np.full(model.n_x, -half_width),
            box_hi=np.full(model.n_x, half_width),
            inner_map=np.eye(model.n_x) / half_width,
        ),
        certificate=Certificate(mode, "none", (claim,), ("hand-made",)),
        timings={"sequence": 0.0},
    )


@pytest.fixture(scope="module")
def model2() -> Model:
    return small_model(axes=2)


@pytest.fixture(scope="module")
def design2(model2: Model) -> Design:
    return hand_design(model2)


def test_problem_is_dpp_with_one_parameter(model2: Model, design2: Design) -> None:
    mpc = mpc_problem(model2, [(model2.N, design2.sequence[0])])
    assert mpc.problem.is_dpp()
    assert mpc.problem.parameters() == [mpc.x_param]
    assert mpc.u_var.shape == (model2.n_u, model2.N)
    assert mpc.x_var.shape == (model2.n_x, model2.N + 1)


def test_stage_index_out_of_range(model2: Model) -> None:
    with pytest.raises(ValueError, match="stage index"):
        mpc_problem(model2, [(model2.N + 1, model2.X)])


def test_b_is_affine_in_x_and_P_q_A_do_not_move(model2: Model, design2: Design) -> None:
    """cvxpy's data at random x: same P, q, A as compiled, and b(x) = b₀ + B_x x."""
    mpc = mpc_problem(model2, [(model2.N, design2.sequence[1])])
    conic = compile_problem(mpc, 1, ROLE_THESIS)
    rng = np.random.default_rng(1)
    for x in rng.uniform(-5, 5, size=(3, model2.n_x)):
        mpc.x_param.value = x
        data, _, _ = mpc.problem.get_problem_data(cp.CLARABEL)
        assert abs(sp.triu(data[cp.settings.P]) - conic.P).max() == 0.0
        assert np.array_equal(data[cp.settings.C], conic.q)
        assert abs(sp.csc_matrix(data[cp.settings.A]) - conic.A).max() == 0.0
        assert np.allclose(conic.b(x), data[cp.settings.B], rtol=0, atol=1e-12)
    # the parameter only enters the rows of x(0) = x̂
    assert np.count_nonzero(np.abs(conic.Bx).sum(axis=1)) == model2.n_x


def test_cones_follow_the_sets(model2: Model, design2: Design) -> None:
    N = model2.N
    mpc = mpc_problem(model2, [(N, design2.sequence[0])])
    conic = compile_problem(mpc, 0, ROLE_THESIS)
    kinds = [k for k, _ in conic.cones]
    assert kinds[0] == "zero" and kinds[1] == "nonneg"
    # one SOC (1, ξ) of dimension n_u + 1 per input u(0..N−1), and 2·n_x box rows per
    # x(1..N−1) ∈ X plus 2·n_x for the box terminal set
    assert [d for k, d in conic.cones if k == "soc"] == [model2.n_u + 1] * N
    assert dict(conic.cones)["nonneg"] == 2 * model2.n_x * N
    assert sum(d for _, d in conic.cones) == conic.n_rows


def test_parity_with_cvxpy_at_random_feasible_states(model2: Model, design2: Design) -> None:
    """Clarabel on the conic data matches cvxpy's solve: u(0) within 1e-6·r_U."""
    r_U = model2.r_U
    members = family(model2, design2)
    for member in (members[0], members[-1]):
        mpc = mpc_problem(model2, member.stage_sets)
        conic = compile_problem(mpc, member.index, member.role)
        states = member.region.sample(6, rng=member.index)
        parity = verify_against_cvxpy(conic, mpc, states)
        assert parity.disagreements == 0
        assert parity.compared == len(states)
        assert parity.du0 <= PARITY * r_U
        assert parity.dx <= 1e-6


def test_slices_hold_the_trajectory(model2: Model, design2: Design) -> None:
    """x(0) = x̂ and x(i+1) = A x(i) + B u(i) read through the stored slices."""
    mpc = mpc_problem(model2, [(model2.N, design2.sequence[0])])
    conic = compile_problem(mpc, 0, ROLE_THESIS)
    x0 = design2.sequence[model2.N].center_point()
    z = solve_conic(conic, x0)
    assert z is not None
    xs, us = conic.states(z), conic.inputs(z)
    assert xs.shape == (model2.N + 1, model2.n_x) and us.shape == (model2.N, model2.n_u)
    assert np.allclose(xs[0], x0, atol=1e-8)
    assert np.allclose(xs[1:], xs[:-1] @ model2.A.T + us @ model2.B.T, atol=1e-8)
    assert np.array_equal(conic.first_input(z), us[0])
    assert design2.sequence[0].contains(xs[-1], tol=1e-6)
    assert np.linalg.norm(us, axis=1).max() <= model2.r_U + 1e-6


def test_infeasible_state_is_infeasible_for_both(model2: Model, design2: Design) -> None:
    mpc = mpc_problem(model2, [(model2.N, design2.sequence[0])])
    conic = compile_problem(mpc, 0, ROLE_THESIS)
    far = np.full(model2.n_x, 9.0)
    assert solve_conic(conic, far) is None
    parity = verify_against_cvxpy(conic, mpc, far[None, :])
    assert (parity.compared, parity.disagreements) == (0, 0)


def test_thesis_family_indices_and_terminal_sets() -> None:
    model = small_model(axes=1)
    design = hand_design(model, "thesis")
    members = family(model, design)
    N, n_horizons = model.N, model.n_horizons
    assert [m.index for m in members] == list(range((n_horizons - 1) * N + 1))
    for m in members:
        assert m.role == ROLE_THESIS
        assert m.stage_sets == ((N, design.sequence[m.index]),)
        assert m.region is design.sequence[m.index + N]


def test_robust_family_indices_and_stage_sets() -> None:
    model = small_model(axes=1)
    design = hand_design(model, "robust")
    members = family(model, design)
    J = design.last_index
    assert [m.index for m in members] == list(range(1, J + 1))
    for m in members:
        assert m.role == ROLE_ROBUST
        ((i1, S1),) = m.stage_sets
        assert i1 == 1
        assert S1 is design.tightened[m.index - 1]
        assert m.region is design.sequence[m.index]
    problems = problem_family(model, design)
    assert [p.index for p in problems] == [m.index for m in members]
    # every stage set adds exactly its rows to the problem with X and U alone
    base = compile_problem(mpc_problem(model, []), 0, ROLE_ROBUST).n_rows
    for p, m in zip(problems, members, strict=True):
        assert p.n_rows == base + sum(_rows(S) for _, S in m.stage_sets)


def _rows(S: CCG) -> int:
    """Rows of x ∈ S: 2 per ℓ∞ generator and d + 1 per ℓ2 block, plus, unless S is a
    product of boxes and balls (written directly), n for x = Gξ + c and n_c for Aξ = b."""
    blocks = sum(2 * d if k == "linf" else d + 1 for k, d in S.cones)
    try:
        norm_blocks(S)
    except ValueError:
        return S.dim + S.n_constraints + blocks
    return blocks


def test_robust_family_needs_tightened_sets() -> None:
    model = small_model(axes=1)
    design = hand_design(model, "thesis")
    robust = Design(
        "robust", "box", design.sequence, (), design.handover, design.certificate, {}, 1e-6
    )
    with pytest.raises(ValueError, match="tightened"):
        family(model, robust)


def test_other_cones_are_refused() -> None:
    dims = SimpleNamespace(zero=1, nonneg=2, soc=[3], exp=1, psd=[], p3d=[], pnd=[])
    with pytest.raises(CompileError, match="exp cone"):
        _cones(dims)
    ok = SimpleNamespace(zero=1, nonneg=0, soc=[3, 2], exp=0, psd=[], p3d=[], pnd=[])
    assert _cones(ok) == (("zero", 1), ("soc", 3), ("soc", 2))
