"""The offline design: terminal set, backward sequence, handover rule and certificate of a spec.

:func:`make_design` runs five timed steps, and the times it stores add up to
the design stage (apart from bookkeeping of a few microseconds):

``checks``        the drift check of :mod:`ccgmpc.design.drift` and the claims of an
                  external-acceleration estimate (:mod:`ccgmpc.design.estimate`);
``terminal set``  the terminal set and its claims (RPI, F ⊆ X, −K F ⊆ U);
``sequence``      the robust (or thesis) backward sequence and its claim (with the
                  larger terminal sets tried when the first gives no sequence);
``certificate``   the region of attraction is non-empty, and the thrust claim (on the
                  true states e + [r; 0; −â] when there is an estimate);
``handover``      the precomputed tests of the LQR handover;

plus ``F∞ comparison`` when asked for (``compare_finf``): the distance of the
terminal set to F_∞ with 10 001 terms, which costs seconds and feeds one note.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np

from ccgmpc.data.certificate import Certificate, Claim
from ccgmpc.data.design import Design, Handover, Mode
from ccgmpc.design.drift import DRIFT_CLAIM, drift_claim
from ccgmpc.design.estimate import FIXES as ESTIMATE_FIXES
from ccgmpc.design.estimate import estimate_claims
from ccgmpc.design.reference import FIXES as REFERENCE_FIXES
from ccgmpc.design.reference import reference_claims, true_state_offsets
from ccgmpc.design.thrust import thrust_certificate, thrust_floor
from ccgmpc.sets import CCG

if TYPE_CHECKING:
    from ccgmpc.design.invariance import Method, TerminalSet
    from ccgmpc.design.model import Model

SOLVER_MARGIN = 1e-6
"""ε of the robust step: the successor may miss Ŝ_j by ε per coordinate (solver error)."""

SequenceResult = tuple[tuple[CCG, ...], tuple[CCG, ...], Claim, str]
"""(sequence, tightened sets, the claim the sequence carries, the disturbance in words)."""


class NoRobustDesign(ValueError):
    """The spec admits no design whose guarantee holds under its disturbance."""


def make_design(
    model: Model,
    mode: Mode = "robust",
    terminal_method: Method | None = None,
    terms: int | None = None,
    compare_finf: bool = False,
) -> Design:
    """Terminal set, sequence X_0 … X_{n_horizons·N} and certificate for ``model``.

    ``robust`` (default): certified RPI terminal set Ω_k and robust backward sets;
    raises :class:`NoRobustDesign` with the reason in plain words when the
    spec admits none.  ``thesis``: F_s of eq. 4.17 and Algorithm 2 untouched;
    the certificate is marked as holding without disturbance only.
    ``compare_finf`` adds a note with max_l h_F(l)/h_{F∞}(l) − 1 (module docstring).
    """
    method: Method = terminal_method or ("certified" if mode == "robust" else "thesis")
    timings: dict[str, float] = {}
    with _timed(timings, "checks"):
        drift = drift_claim(model)
        claims = ([drift] if drift is not None else []) + estimate_claims(model)
        if model.reference is not None:
            claims += reference_claims(model, model.reference)
    if mode == "robust":
        _require_robust(claims)
    chosen = model.terminal_terms if terms is None else terms
    with _timed(timings, "terminal set"):
        term, terminal_claims = _terminal_with_claims(model, method, chosen)
    if mode == "robust":
        _require_robust(claims + terminal_claims)
    with _timed(timings, "sequence"):
        if mode == "robust":
            retry = method == "certified" and chosen is None
            term, terminal_claims, result = _robust_from_smallest_k(
                model, term, terminal_claims, retry
            )
        else:
            result = _nominal_sequence(model, term)
        sequence, tightened, sequence_claim, disturbance = result
    claims += terminal_claims
    with _timed(timings, "certificate"):
        claims += [sequence_claim, _roa_claim(sequence[-1], len(sequence) - 1)]
        thrust_claims, thrust_notes = thrust_certificate(model, _true_states(model, sequence))
        claims += thrust_claims
    if mode == "robust":
        _require_robust(claims)
    with _timed(timings, "handover"):
        handover = _handover(model, term, claims)
    notes: tuple[str, ...] = thrust_notes
    if compare_finf and model.D.n_generators:
        with _timed(timings, "F∞ comparison"):
            notes += (_finf_note(model, term),)
    if mode == "thesis":
        notes += ("thesis mode: the guarantee holds without disturbance only",)
        if not handover.lqr_allowed:
            notes += (
                "thesis mode: not recursively feasible once j reaches 0 (tick ≥ "
                f"{(model.n_horizons - 1) * model.N}): the LQR handover is off and X_0 is not "
                "certified invariant, so problem 0 can become infeasible; the runtime then "
                "tries the larger j and, if none solves, applies the fallback Π_U(−K x)",
            )
    cert = Certificate(mode, disturbance, tuple(claims), notes)
    return Design(
        mode, method, tuple(sequence), tuple(tightened), handover, cert, timings, SOLVER_MARGIN
    )


def _true_states(model: Model, sets: tuple[CCG, ...]) -> tuple[CCG, ...]:
    """The sets of true states x = e + x̄ whose thrust the vehicle produces: each set ⊕ the
    offsets ā − â of the reference and the estimate (:func:`true_state_offsets`; p and v
    do not enter the thrust), else the sets."""
    offsets = true_state_offsets(model)
    return sets if offsets is None else tuple(S + offsets for S in sets)


def _terminal_with_claims(
    model: Model, method: Method, terms: int | None
) -> tuple[TerminalSet, list[Claim]]:
    """The terminal set and its claims RPI, F ⊆ X, −K F ⊆ U."""
    from ccgmpc.design import invariance

    term = _terminal(model, method, terms)
    claims = invariance.check_terminal(term, model.A_cl, model.K, model.X, model.U, model.D)
    return term, list(claims)


def _terminal(model: Model, method: Method, terms: int | None) -> TerminalSet:
    from ccgmpc.design import invariance

    if model.terminal is not None and method == "thesis":
        return invariance.TerminalSet(model.terminal, "given", 0)
    if method == "certified" and terms is None:
        return invariance.admissible_certified_rpi(
            model.A_cl, model.P, model.K, model.X, model.U, model.D
        )
    return invariance.terminal_set(
        method, model.A_cl, model.P, model.D, model.N * model.n_horizons - 1, terms
    )


RETRY_TERMS = 3
"""How many larger admissible k the robust design tries when the sequence from Ω_k fails."""


def _robust_from_smallest_k(
    model: Model, term: TerminalSet, claims: list[Claim], retry: bool
) -> tuple[TerminalSet, list[Claim], SequenceResult]:
    """(terminal set, its claims, robust sequence) from the first Ω_k that gives a sequence.

    ``term`` is tried first.  With ``retry`` (k picked automatically) and a failed
    sequence, the Ω_k' with k < k' ≤ k + ``RETRY_TERMS`` that are admissible as
    :func:`~ccgmpc.design.invariance.admissible_certified_rpi` requires are tried: the
    smallest admissible k gives the largest terminal set, but a larger k can leave
    the Pontryagin steps the room they need, and the smallest k grows with D, so
    without the retry the verdict was not monotone in D (docs/design.md, "Robust
    backward step").  The first failure is raised when none succeeds.
    """
    from ccgmpc.design import invariance

    try:
        return term, claims, _robust_sequence(model, term)
    except NoRobustDesign as err:
        if not retry:
            raise
        failure = err
    for k in range(term.terms + 1, term.terms + 1 + RETRY_TERMS):
        candidate = invariance.certified_rpi(model.A_cl, model.P, model.D, k)
        checked = invariance.check_terminal(
            candidate, model.A_cl, model.K, model.X, model.U, model.D
        )
        _, in_x, in_u = checked
        if not all(c.passed for c in checked) or (
            min(in_x.margin, in_u.margin) < invariance.ADMISSIBILITY_MARGIN
        ):
            continue
        try:
            return candidate, list(checked), _robust_sequence(model, candidate)
        except NoRobustDesign:
            continue
    raise failure


def _robust_sequence(model: Model, term: TerminalSet) -> SequenceResult:
    """Robust backward sets from the terminal set, the claim they carry, and D in words."""
    from ccgmpc.design import reachability

    try:
        rs = reachability.robust_sequence(
            model.A,
            model.B,
            model.X,
            model.U,
            model.D,
            term.set,
            model.N * model.n_horizons,
            SOLVER_MARGIN,
            thrust_floor(model),
            model.max_generators,
        )
    except reachability.GeneratorCapError as err:
        raise NoRobustDesign(
            f"controller.max_generators: {err}; raise it (each step of the sequence adds the "
            "ℓ2 blocks of U and of the thrust ball) or remove it"
        ) from None
    except ValueError as err:
        raise NoRobustDesign(
            f"no robust design found: the robust backward step failed ({err}); "
            "reduce the disturbance or build with --mode thesis"
        ) from None
    claim = Claim.from_margin(
        "sequence.robust",
        "x ∈ S_j ⇒ ∃u ∈ U: A x + B u + d ∈ S_{j−1} for all d ∈ D (j = 1 … J)",
        "by construction: S_j = X ∩ (A⁻¹Ŝ_{j−1} ⊕ (−A⁻¹B)U), Ŝ ⊆ S ⊖ (D ⊕ ε·B∞) inner",
        SOLVER_MARGIN - rs.residual,
        f"margin = ε − residual: the successor may miss Ŝ by ε = {SOLVER_MARGIN:g} per "
        f"coordinate (solver error); equations of Γ hold to {rs.residual:.1e}",
    )
    if claim.margin <= 0:
        raise NoRobustDesign(
            "no robust design: the robust sets leave no room for solver error "
            f"(margin ε − residual = {claim.margin:.1e}, as when the terminal set is a point), "
            "so the runtime could never accept an answer; build with --mode thesis"
        )
    return rs.sets, rs.tightened, claim, f"every disturbance sequence in D ({_describe(model.D)})"


def _nominal_sequence(model: Model, term: TerminalSet) -> SequenceResult:
    """Algorithm 2 from the terminal set, untouched, and its disturbance-free claim."""
    from ccgmpc.design import reachability

    sequence = reachability.nominal_sequence(
        model.A, model.B, model.X, model.U, term.set, model.N * model.n_horizons
    )
    claim = Claim(
        "sequence.nominal",
        "x ∈ X_j ⇒ ∃u ∈ U: A x + B u ∈ X_{j−1} (no disturbance)",
        "by construction: Algorithm 2, exact CCG operations",
        0.0,
        True,
        "holds only for d = 0",
    )
    return sequence, (), claim, "none"


def _roa_claim(region: CCG, index: int) -> Claim:
    """X_J ≠ ∅ iff min over A ξ = b of the largest block norm of ξ is ≤ 1."""
    return Claim.from_margin(
        "roa.nonempty",
        f"region of attraction X_{index} is non-empty",
        "min over ξ of the largest block norm (conic program)",
        1.0 - region.depth()[0],
    )


def _finf_note(model: Model, term: TerminalSet) -> str:
    """How far the terminal set is from F_∞ (10 001 terms): max over sampled l of h_F/h_F∞ − 1."""
    from ccgmpc.design import invariance

    gap = invariance.distance_to_finf(term.set, invariance.finf(model.A_cl, model.D))
    return (
        f"terminal set ({term.method}, {term.terms} terms): max_l h_F(l)/h_F∞(l) − 1 = {gap:+.2e}"
    )


def _require_robust(claims: list[Claim]) -> None:
    failed = [c for c in claims if not c.passed]
    if not failed:
        return
    first = failed[0]
    if first.name == DRIFT_CLAIM:
        reason = (
            f"no robust design exists: {first.detail}, so the acceleration drifts without bound"
        )
    else:
        reason = (
            f"no robust design: {first.statement} fails "
            f"(margin {first.margin:+.3g}, {first.method})"
        )
    fixes = {**ESTIMATE_FIXES, **REFERENCE_FIXES}
    fix = fixes.get(first.name, "reduce the disturbance (disturbance.Dmax or box)")
    raise NoRobustDesign(f"{reason}; {fix} or build with --mode thesis")


def _handover(model: Model, term: TerminalSet, claims: list[Claim]) -> Handover:
    """LQR allowed iff the terminal claims pass; fast tests precomputed for the runtime.

    For the certified set the membership tolerance is sound: x = Gξ with
    ‖ξ‖ ≤ 1 + τ lies within τ·max_i Σ_j |G_ij| of F in ∞-norm, A_cl moves that
    offset by at most ‖A_cl‖∞ times, and F absorbs δ (``rpi_tolerance``), so
    τ = δ / (‖A_cl‖∞ · max_i Σ_j |G_ij|) keeps the next state in F
    (docs/design.md, "Handover tolerance").  When F is a point (no disturbance, so
    ρ = 0) every τ is sound and the default 1e-9 stays.
    """
    from ccgmpc.design.invariance import rpi_tolerance

    F = term.set
    lo, hi = F.interval_hull()
    full_rank = F.n_generators and np.linalg.matrix_rank(F.G) == F.dim
    inner = np.linalg.pinv(F.G) if F.is_unconstrained and full_rank else None
    tol = 1e-9
    spread = float(np.abs(F.G).sum(axis=1).max(initial=0.0))
    spread *= float(np.abs(model.A_cl).sum(axis=1).max())
    if term.ellipsoid is not None and spread > 0:
        tol = rpi_tolerance(term, model.A_cl) / spread
    failed = [c for c in claims if c.name.startswith("terminal.") and not c.passed]
    reason = (
        "LQR handover disabled: " + "; ".join(f"{c.statement} not certified" for c in failed)
        if failed
        else "terminal set certified: RPI, inside X, −K F ⊆ U"
    )
    return Handover(not failed, reason, box_lo=lo, box_hi=hi, inner_map=inner, tol=tol)


def _describe(D: CCG) -> str:
    lo, hi = D.interval_hull()
    half = (hi - lo) / 2
    nz = half[half > 1e-12]
    if nz.size and np.allclose(nz, nz[0]):
        return f"box of half-width {nz[0]:g} on {nz.size} components"
    return "box with half-widths " + ", ".join(f"{h:g}" for h in half)


@contextmanager
def _timed(timings: dict[str, float], stage: str) -> Iterator[None]:
    start = time.perf_counter()
    yield
    timings[stage] = time.perf_counter() - start
