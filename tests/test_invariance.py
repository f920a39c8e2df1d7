"""Terminal sets against independent computations (closed forms, F_∞, support identities)."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from ccgmpc.design.designer import NoRobustDesign, make_design
from ccgmpc.design.invariance import (
    TerminalSet,
    check_terminal,
    distance_to_finf,
    rpi_support_excess,
    terminal_set,
)
from ccgmpc.design.model import Model
from ccgmpc.sets import CCG
from ccgmpc.sets.norms import containment_margin


@pytest.fixture(scope="module")
def thesis(model_of: Callable[[str], Model]) -> Model:
    return model_of("thesis_phantom")


@pytest.fixture(scope="module")
def default(model_of: Callable[[str], Model]) -> Model:
    return model_of("phantom4pro")


@pytest.fixture(scope="module")
def directions() -> np.ndarray:
    L = np.random.default_rng(7).standard_normal((300, 9))
    return L / np.linalg.norm(L, axis=1, keepdims=True)


def _fs_support_closed_form(m: Model, L: np.ndarray, steps: int) -> np.ndarray:
    """h_{F_s}(l) = Σ_{i≤s} Σ_k |lᵀ A_clⁱ g_k| + Σ_k |lᵀ T g_k|, T the tail of eq. 4.17."""
    G_D = m.D.G
    powers = [np.linalg.matrix_power(m.A_cl, i) for i in range(steps + 1)]
    tail = np.linalg.inv(np.eye(9) - m.A_cl) - sum(powers)
    total = sum(np.abs(L @ Pw @ G_D).sum(axis=1) for Pw in powers)
    return total + np.abs(L @ tail @ G_D).sum(axis=1)


def test_generator_counts_match_table_5_1(thesis: Model) -> None:
    args = (thesis.A_cl, thesis.P, thesis.D, thesis.N * thesis.n_horizons - 1)
    assert terminal_set("thesis", *args).set.n_generators == 39
    assert terminal_set("inner", *args).set.n_generators == 36
    assert terminal_set("finf", *args).set.n_generators == 30_003
    assert terminal_set("certified", *args).set.n_generators == 129


def test_fs_support_equals_closed_form(thesis: Model, directions: np.ndarray) -> None:
    Fs = terminal_set("thesis", thesis.A_cl, thesis.P, thesis.D, 11).set
    np.testing.assert_allclose(
        Fs.support(directions), _fs_support_closed_form(thesis, directions, 11), rtol=1e-12
    )


def test_fs_inside_finf_and_certified_contains_finf(thesis: Model, directions: np.ndarray) -> None:
    args = (thesis.A_cl, thesis.P, thesis.D, 11)
    h_fs = np.asarray(terminal_set("thesis", *args).set.support(directions))
    h_inf = np.asarray(terminal_set("finf", *args).set.support(directions))
    h_cert = np.asarray(terminal_set("certified", *args).set.support(directions))
    assert np.all(h_fs <= h_inf * (1 + 1e-12))
    assert np.all(h_cert >= h_inf * (1 - 1e-12))
    assert np.max(h_cert / h_inf) - 1 < 1e-3


def test_certified_is_rpi_in_every_sampled_direction(
    default: Model, directions: np.ndarray
) -> None:
    F = terminal_set("certified", default.A_cl, default.P, default.D, 11).set
    h_next = np.asarray(F.support(directions @ default.A_cl)) + np.asarray(
        default.D.support(directions)
    )
    assert np.all(h_next <= np.asarray(F.support(directions)))
    claims = {
        c.name: c
        for c in check_terminal(
            terminal_set("certified", default.A_cl, default.P, default.D, 11),
            default.A_cl,
            default.K,
            default.X,
            default.U,
            default.D,
        )
    }
    assert all(c.passed for c in claims.values())


def test_thesis_fs_is_refuted_as_rpi(thesis: Model) -> None:
    Fs = terminal_set("thesis", thesis.A_cl, thesis.P, thesis.D, 11).set
    excess, direction = rpi_support_excess(Fs, thesis.A_cl, thesis.D)
    assert excess > 1e-3
    assert Fs.support(direction @ thesis.A_cl) + thesis.D.support(direction) > Fs.support(direction)


def test_lqr_breaks_input_bound_at_thesis_parameters(thesis: Model) -> None:
    """max ‖K x‖ over F_s ≈ 25.6 > r_U ≈ 13.7 (a sampled lower bound refutes −K F_s ⊆ U)."""
    Fs = terminal_set("thesis", thesis.A_cl, thesis.P, thesis.D, 11).set
    L = np.random.default_rng(0).standard_normal((2000, 3))
    pts = np.array([Fs.support_point(thesis.K.T @ d) for d in L])
    assert np.linalg.norm(pts @ thesis.K.T, axis=1).max() > 1.8 * thesis.r_U


def test_containment_margin_is_sound_against_sampling(default: Model) -> None:
    F = terminal_set("certified", default.A_cl, default.P, default.D, 11).set
    margin, _ = containment_margin(F.affine_map(-default.K), default.U)
    worst = max(np.linalg.norm(default.K @ F.support_point(default.K.T @ e)) for e in np.eye(3))
    assert worst <= (1 - margin) * default.r_U + 1e-9


def test_distance_of_certified_set_to_finf(thesis: Model) -> None:
    args = (thesis.A_cl, thesis.P, thesis.D, 11)
    d = distance_to_finf(terminal_set("certified", *args).set, terminal_set("finf", *args).set)
    assert 0 <= d < 1e-3


def test_ball_terminal_rpi_check_is_exact_for_a_closed_form_case() -> None:
    """A_cl = ½ I, D = box with corner norm 0.4: A_cl F ⊕ D ⊆ F = ball(1), margin 1 − 0.5 − 0.4.

    The norm bound is an upper bound, so the margin may be below 0.1 but never above."""
    F = CCG.ball(1.0, 2)
    claims = check_terminal(
        TerminalSet(F, "given", 0),
        0.5 * np.eye(2),
        np.zeros((2, 2)),
        CCG.box([2, 2]),
        CCG.ball(1.0, 2),
        CCG.box([0.4 / np.sqrt(2)] * 2),
    )
    assert claims[0].passed
    assert 0.1 - 1e-4 < claims[0].margin <= 0.1 + 1e-12


def test_no_robust_design_at_thesis_disturbance(thesis: Model) -> None:
    with pytest.raises(NoRobustDesign, match=r"1\.732.*1\.371"):
        make_design(thesis, "robust")


def _box_support(G: np.ndarray, L: np.ndarray) -> np.ndarray:
    """h(l) = Σ_k |lᵀ g_k| of the zonotope {G θ : ‖θ‖∞ ≤ 1} (rows of L)."""
    return np.abs(L @ G).sum(axis=1)


def _omega_support(m: Model, term: TerminalSet, L: np.ndarray) -> np.ndarray:
    """h of Ω_k = ⊕_{i<k} A_clⁱ D ⊕ A_clᵏ Ω₀ from its construction, not from its CCG:
    Σ_{i<k} h_D(A_clⁱᵀ l) + ρ ‖P^{-½} A_clᵏᵀ l‖ (Ω₀ = {x : xᵀPx ≤ ρ²})."""
    ell = term.ellipsoid
    assert ell is not None
    powers = [np.linalg.matrix_power(m.A_cl, i) for i in range(term.terms + 1)]
    orbit = sum(_box_support(m.D.G, L @ Pw) for Pw in powers[:-1])
    P_inv = np.linalg.inv(ell.P)
    tail = L @ powers[-1]
    return orbit + ell.rho * np.sqrt(np.einsum("ij,jk,ik->i", tail, P_inv, tail))


Support = Callable[[np.ndarray], np.ndarray]


def _rpi_margin(h: Support, A_cl: np.ndarray, h_D: Support, L: np.ndarray) -> float:
    """min over l of (h_F(l) − h_F(A_clᵀl) − h_D(l)) / ‖l‖₁: the largest δ with
    A_cl F ⊕ D ⊕ δ·B∞ ⊆ F in the sampled directions (negative: not RPI)."""
    gap = h(L) - h(L @ A_cl) - h_D(L)
    return float(np.min(gap / np.abs(L).sum(axis=1)))


def test_default_config_certifies(default: Model) -> None:
    design = make_design(default, "robust")
    assert design.certificate.valid and design.certificate.robust
    assert design.handover.lqr_allowed
    assert len(design.sequence) == default.N * default.n_horizons + 1


def test_certified_rpi_margin_holds_by_independent_support_check(default: Model) -> None:
    """δ of the terminal.rpi claim is backed up by support values from the construction."""
    term = terminal_set("certified", default.A_cl, default.P, default.D, 11)
    claim = check_terminal(term, default.A_cl, default.K, default.X, default.U, default.D)[0]
    assert claim.name == "terminal.rpi" and claim.passed and claim.margin > 0
    L = np.random.default_rng(11).standard_normal((3000, 9))
    L = np.vstack([L, np.eye(9), -np.eye(9)])
    np.testing.assert_allclose(_omega_support(default, term, L), term.set.support(L), rtol=1e-9)
    margin = _rpi_margin(
        lambda M: _omega_support(default, term, M),
        default.A_cl,
        lambda M: _box_support(default.D.G, M),
        L,
    )
    assert margin >= claim.margin * (1 - 1e-9)


def test_independent_rpi_check_flags_the_thesis_fs(thesis: Model) -> None:
    """F_s of eq. 4.17 is not RPI: the independent margin goes negative and the claim fails."""
    L = np.random.default_rng(5).standard_normal((3000, 9))
    margin = _rpi_margin(
        lambda M: _fs_support_closed_form(thesis, M, 11),
        thesis.A_cl,
        lambda M: _box_support(thesis.D.G, M),
        L,
    )
    assert margin < 0
    term = terminal_set("thesis", thesis.A_cl, thesis.P, thesis.D, 11)
    claim = check_terminal(term, thesis.A_cl, thesis.K, thesis.X, thesis.U, thesis.D)[0]
    assert not claim.passed and claim.margin < 0


def test_rpi_margin_of_a_box_goes_negative_exactly() -> None:
    """F = box(1), A_cl = ½I: D = box(0.4) leaves margin 0.1, D = box(0.6) misses by 0.1."""
    F = CCG.box([1.0, 1.0])
    for half, expected in ((0.4, 0.1), (0.6, -0.1)):
        D = CCG.box([half, half])
        claim = check_terminal(
            TerminalSet(F, "given", 0), 0.5 * np.eye(2), np.zeros((2, 2)), F, F, D
        )[0]
        assert claim.margin == pytest.approx(expected, abs=1e-9)
        assert claim.passed is (expected > 0)
        L = np.vstack([np.eye(2), -np.eye(2), np.random.default_rng(0).standard_normal((50, 2))])
        margin = _rpi_margin(
            lambda M: np.abs(M).sum(axis=1),
            0.5 * np.eye(2),
            lambda M, h=half: h * np.abs(M).sum(1),
            L,
        )
        assert margin == pytest.approx(expected, abs=1e-12)


def test_thesis_mode_is_marked_disturbance_free(default: Model) -> None:
    design = make_design(default, "thesis")
    assert design.certificate.disturbance == "none"
    assert not design.certificate.robust
    assert [s.n_generators for s in design.sequence][-1] == 183


def test_design_sub_timings_add_up_to_the_stage(default: Model) -> None:
    start = time.perf_counter()
    design = make_design(default, "robust")
    total = time.perf_counter() - start
    assert set(design.timings) == {"checks", "terminal set", "sequence", "certificate", "handover"}
    assert sum(design.timings.values()) == pytest.approx(total, rel=0.02, abs=0.01)
    assert not any(n.startswith("terminal set (") for n in design.certificate.notes)


def _delayed(fn: Callable[..., object], seconds: float) -> Callable[..., object]:
    def wrapper(*args: object, **kwargs: object) -> object:
        time.sleep(seconds)
        return fn(*args, **kwargs)

    return wrapper


def test_stored_build_timings_hold_injected_delays(
    configs: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Known sleeps in two design steps are the reference clock: the file's sub-timings hold
    them, its design stage holds their sum and is the sum of its parts, and all stored
    stages together take no longer than the wall clock around the build."""
    from ccgmpc.data.reader import read_artifacts
    from ccgmpc.design import designer
    from ccgmpc.offline.pipeline import build

    delays = {"terminal set": 0.15, "sequence": 0.25}
    for name, step in (
        ("terminal set", "_terminal_with_claims"),
        ("sequence", "_nominal_sequence"),
    ):
        monkeypatch.setattr(designer, step, _delayed(getattr(designer, step), delays[name]))
    start = time.perf_counter()
    art = read_artifacts(build(configs / "thesis_toy2d.yaml", "thesis", tmp_path).path)
    wall = time.perf_counter() - start
    parts = art.design.timings
    assert all(parts[name] >= delay for name, delay in delays.items()), parts
    assert parts["terminal set"] < delays["sequence"], parts  # each sleep in its own stage
    assert art.timings["design"] >= sum(delays.values())
    assert sum(parts.values()) == pytest.approx(art.timings["design"], rel=0.02, abs=0.01)
    assert sum(art.timings.values()) <= wall


def test_finf_comparison_is_opt_in(thesis: Model) -> None:
    design = make_design(thesis, "thesis", compare_finf=True)
    assert "F∞ comparison" in design.timings
    (note,) = [n for n in design.certificate.notes if n.startswith("terminal set (")]
    gap = float(note.rsplit("=", 1)[1])
    assert gap < 0  # F_s ⊆ F_∞ (eq. 4.17 truncates the tail), so h_Fs/h_F∞ − 1 ≤ 0
