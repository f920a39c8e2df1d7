"""Robust positively invariant terminal sets for x⁺ = A_cl x + d, d ∈ D (thesis §4.2.2).

Four constructions, selected by name in :func:`terminal_set`:

``thesis``
    F_s of thesis eq. 4.17 / Algorithm 1:
    ⊕_{i=0}^{s} A_clⁱ D ⊕ ((I − A_cl)⁻¹ − Σ_{i=0}^{s} A_clⁱ) D.
    The tail is one linear image of D, a *subset* of ⊕_{i>s} A_clⁱ D, so F_s is
    an inner approximation of F_∞ and in general not RPI (docs/design.md,
    "Thesis deviations").
``inner``
    The truncated sum ⊕_{i=0}^{s} A_clⁱ D alone (Table 5.1 "Inner RPI").
``finf``
    F_∞ truncated after ``terms`` terms, ⊕_{i<terms} A_clⁱ D (eq. 4.16, 5.1; the
    thesis' K = terms − 1 = 10 000), assembled in one pre-allocated generator matrix.
``certified``
    Ω_k = F_k ⊕ A_clᵏ Ω₀ with F_k = ⊕_{i<k} A_clⁱ D and the Lyapunov ellipsoid
    Ω₀ = {x : ‖P^½ x‖ ≤ ρ}, ρ = max_{d ∈ vert D} ‖P^½ d‖ / (1 − σ),
    σ = ‖P^½ A_cl P^{-½}‖₂ < 1 (docs/design.md, "Terminal set").  Ω₀ is RPI because
    ‖P^½(A_cl x + d)‖ ≤ σρ + ‖P^½ d‖ ≤ ρ, hence
    A_cl Ω_k ⊕ D = F_k ⊕ A_clᵏ(A_cl Ω₀ ⊕ D) ⊆ Ω_k: RPI by construction, and
    F_∞ ⊆ Ω_k.  This is the set every guarantee is built on.

:func:`check_terminal` returns the claims RPI, F ⊆ X and K F ⊆ U with sound
margins (exact support functions and sound norm upper bounds).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ccgmpc.data.certificate import Claim
from ccgmpc.sets import CCG, sphere_directions
from ccgmpc.sets.norms import containment_margin, is_norm_product
from ccgmpc.sets.zonotope import require_zonotope, zonotope_vertices

Method = Literal["thesis", "inner", "finf", "certified"]
METHODS: tuple[Method, ...] = ("thesis", "inner", "finf", "certified")
TerminalKind = Literal["thesis", "inner", "finf", "certified", "given"]
"""How a terminal set was obtained: one of :data:`METHODS`, or ``"given"`` by the spec."""


@dataclass(frozen=True, eq=False)
class LyapunovEllipsoid:
    """Ω₀ = {x : xᵀ P x ≤ ρ²}, RPI for A_cl under D when σ < 1."""

    P: np.ndarray
    rho: float
    sigma: float
    disturbance_gain: float

    @property
    def level(self) -> float:
        return self.rho**2

    def as_ccg(self) -> CCG:
        """ρ P^{-½} B₂ as a CCG with one ℓ2 block."""
        return CCG(
            self.rho * _inv_sqrtm(self.P),
            np.zeros(self.P.shape[0]),
            cones=[("l2", self.P.shape[0])],
        )


@dataclass(frozen=True, eq=False)
class TerminalSet:
    """A terminal-set candidate and how it was built."""

    set: CCG
    method: TerminalKind
    terms: int
    ellipsoid: LyapunovEllipsoid | None = None


def disturbance_orbit(A_cl: np.ndarray, D: CCG, terms: int) -> np.ndarray:
    """[G_D, A_cl G_D, …, A_cl^{terms−1} G_D] in one pre-allocated array."""
    n, m = D.G.shape
    out = np.empty((n, terms * m))
    block = D.G.copy()
    for i in range(terms):
        out[:, i * m : (i + 1) * m] = block
        block = A_cl @ block
    return out


def _orbit_set(A_cl: np.ndarray, D: CCG, terms: int) -> CCG:
    """F_terms = ⊕_{i<terms} A_clⁱ D for an unconstrained ℓ∞ D centred at 0."""
    require_zonotope(D)
    G = disturbance_orbit(A_cl, D, terms)
    return CCG(G, np.zeros(D.dim))


def inner_rpi(A_cl: np.ndarray, D: CCG, steps: int) -> CCG:
    """⊕_{i=0}^{steps} A_clⁱ D (Algorithm 1, lines 1–4)."""
    return _orbit_set(A_cl, D, steps + 1)


def thesis_mrpi(A_cl: np.ndarray, D: CCG, steps: int) -> CCG:
    """F_s of thesis eq. 4.17 (Algorithm 1) with the sum truncated after ``steps``."""
    n = A_cl.shape[0]
    tail = np.linalg.inv(np.eye(n) - A_cl) - sum(
        (np.linalg.matrix_power(A_cl, i) for i in range(steps + 1)), np.zeros((n, n))
    )
    return inner_rpi(A_cl, D, steps) + D.affine_map(tail)


FINF_TERMS = 10_001
"""Terms of the thesis' F_∞ (eq. 5.1 with K = 10 000): 30 003 generators for a 3-D box D."""

CERTIFIED_TERMS = 40
"""Default k of the certified Ω_k, and the largest k :func:`admissible_certified_rpi` tries."""

ADMISSIBILITY_MARGIN = 0.02
"""X and U margin the terminal set chosen by :func:`admissible_certified_rpi` must leave."""


def finf(A_cl: np.ndarray, D: CCG, terms: int = FINF_TERMS) -> CCG:
    """⊕_{i<terms} A_clⁱ D, F_∞ truncated (thesis eq. 5.1 with K = terms − 1)."""
    if terms < 1:
        raise ValueError(f"terms must be at least 1, got {terms}")
    return _orbit_set(A_cl, D, terms)


def lyapunov_ellipsoid(
    A_cl: np.ndarray, P: np.ndarray, D: CCG, slack: float = 1e-2
) -> LyapunovEllipsoid:
    """Ω₀ = {x : ‖P^½ x‖ ≤ ρ} of the module docstring, with ρ enlarged by the relative ``slack``.

    The slack leaves room for s·max‖P½d‖ of extra disturbance in the P-norm,
    which :func:`rpi_tolerance` turns into a state-space margin.
    """
    S, S_inv = _sqrtm(P), _inv_sqrtm(P)
    sigma = float(np.linalg.norm(S @ A_cl @ S_inv, 2))
    if sigma >= 1.0:
        raise ValueError(f"‖P^½ A_cl P^-½‖ = {sigma:.6f} ≥ 1: P is not a Lyapunov matrix of A_cl")
    gain = float(np.linalg.norm(zonotope_vertices(D) @ S.T, axis=1).max())
    rho = (1.0 + slack) * gain / (1.0 - sigma)
    return LyapunovEllipsoid(P=P, rho=rho, sigma=sigma, disturbance_gain=gain)


def certified_rpi(
    A_cl: np.ndarray, P: np.ndarray, D: CCG, terms: int = CERTIFIED_TERMS
) -> TerminalSet:
    """Ω_k = F_k ⊕ A_clᵏ Ω₀ (RPI by construction, contains F_∞)."""
    ell = lyapunov_ellipsoid(A_cl, P, D)
    tail = ell.as_ccg().affine_map(np.linalg.matrix_power(A_cl, terms))
    return TerminalSet(_orbit_set(A_cl, D, terms) + tail, "certified", terms, ell)


def terminal_set(
    method: Method, A_cl: np.ndarray, P: np.ndarray, D: CCG, steps: int, terms: int | None = None
) -> TerminalSet:
    """Build the terminal set ``method`` (module docstring).

    ``steps`` is the thesis' truncation (N·n_horizons − 1); ``terms`` is the number of
    terms of ``finf`` (default 10 001, the thesis' K = 10 000) and k of ``certified``
    (default 40).
    """
    if method == "thesis":
        return TerminalSet(thesis_mrpi(A_cl, D, steps), method, steps + 1)
    if method == "inner":
        return TerminalSet(inner_rpi(A_cl, D, steps), method, steps + 1)
    if method == "finf":
        n_terms = FINF_TERMS if terms is None else terms
        return TerminalSet(finf(A_cl, D, n_terms), method, n_terms)
    if method == "certified":
        return certified_rpi(A_cl, P, D, CERTIFIED_TERMS if terms is None else terms)
    raise ValueError(f"unknown terminal-set method {method!r}; choose one of {METHODS}")


def rpi_tolerance(term: TerminalSet, A_cl: np.ndarray) -> float:
    """δ ≥ 0 such that A_cl Ω_k ⊕ D ⊕ δ·B∞ ⊆ Ω_k (sound).

    A_cl Ω_k ⊕ D ⊕ E = F_k ⊕ A_clᵏ(A_cl Ω₀ ⊕ D ⊕ A_cl^−k E), and Ω₀ absorbs any
    e with ‖P½ e‖ ≤ ρ(1 − σ) − max‖P½ d‖.  For ‖e‖∞ ≤ δ,
    ‖P½ A_cl^−k e‖ ≤ δ Σ_i ‖P½ A_cl^−k e_i‖.
    """
    ell = term.ellipsoid
    if ell is None:
        raise ValueError("the RPI tolerance is defined for the certified construction only")
    room = ell.rho * (1.0 - ell.sigma) - ell.disturbance_gain
    M = _sqrtm(ell.P) @ np.linalg.matrix_power(np.linalg.inv(A_cl), term.terms)
    return max(room, 0.0) / float(np.linalg.norm(M, axis=0).sum())


def admissible_certified_rpi(
    A_cl: np.ndarray,
    P: np.ndarray,
    K: np.ndarray,
    X: CCG,
    U: CCG,
    D: CCG,
    margin: float = ADMISSIBILITY_MARGIN,
    max_terms: int = CERTIFIED_TERMS,
) -> TerminalSet:
    """The certified Ω_k with the smallest k ≥ 1 whose X and U margins are both ≥ ``margin``.

    Every Ω_k is RPI; a small k keeps more of the ellipsoid, so the set is
    larger (earlier LQR handover, larger region of attraction) and has fewer
    generators (3k + n), while k → ∞ approaches F_∞.  The margin leaves room
    for the tolerance of the runtime's membership test.  Falls back to
    k = ``max_terms`` when no k qualifies (its checks then fail visibly).
    """
    for k in range(1, max_terms + 1):
        term = certified_rpi(A_cl, P, D, k)
        _, in_x, in_u = check_terminal(term, A_cl, K, X, U, D)
        if min(in_x.margin, in_u.margin) >= margin:
            return term
    return certified_rpi(A_cl, P, D, max_terms)


# ---------------------------------------------------------------------------- checks
def rpi_support_excess(
    F: CCG, A_cl: np.ndarray, D: CCG, n_dirs: int = 400, seed: int = 0
) -> tuple[float, np.ndarray]:
    """max over sampled l of (h_{A_cl F ⊕ D}(l) − h_F(l)) / h_F(l) and its direction.

    Exact supports, so a positive value *refutes* RPI soundly; a negative
    value over samples proves nothing.
    """
    L = sphere_directions(F.dim, n_dirs, rng=seed)
    L = np.vstack([L, np.eye(F.dim), -np.eye(F.dim)])
    h_F = np.asarray(F.support(L))
    h_next = np.asarray(F.support(L @ A_cl)) + np.asarray(D.support(L))
    ratio = (h_next - h_F) / np.maximum(np.abs(h_F), 1e-300)
    i = int(np.argmax(ratio))
    return float(ratio[i]), L[i]


def check_terminal(
    term: TerminalSet, A_cl: np.ndarray, K: np.ndarray, X: CCG, U: CCG, D: CCG
) -> tuple[Claim, ...]:
    """Claims RPI, F ⊆ X and −K F ⊆ U for a terminal set (module docstring)."""
    F = term.set
    if term.ellipsoid is not None:
        ell = term.ellipsoid
        delta = rpi_tolerance(term, A_cl)
        rpi = Claim.from_margin(
            "terminal.rpi",
            "A_cl F ⊕ D ⊕ δ·B∞ ⊆ F (terminal set robustly invariant, δ = margin)",
            f"by construction: F = F_{term.terms} ⊕ A_cl^{term.terms} Ω₀, "
            f"Ω₀ RPI (σ = {ell.sigma:.6f} < 1)",
            delta,
            "δ = (ρ(1 − σ) − max‖P½d‖) / Σ_i ‖P½ A_cl^−k e_i‖: the extra disturbance Ω₀ absorbs",
        )
    elif is_norm_product(F):
        margin, how = containment_margin(F.affine_map(A_cl) + D, F)
        rpi = Claim.from_margin(
            "terminal.rpi", "A_cl F ⊕ D ⊆ F (terminal set robustly invariant)", how, margin
        )
    else:
        excess, _ = rpi_support_excess(F, A_cl, D)
        rpi = Claim(
            "terminal.rpi",
            "A_cl F ⊕ D ⊆ F (terminal set robustly invariant)",
            "exact support functions in sampled directions (can refute, cannot prove)",
            -excess,
            False,
            (
                f"A_cl F ⊕ D sticks out of F by {100 * excess:.3f} % of h_F"
                if excess > 0
                else "no violation in sampled directions, but sampling does not certify"
            ),
        )
    m_x, how_x = containment_margin(F, X)
    m_u, how_u = containment_margin(F.affine_map(-K), U)
    return (
        rpi,
        Claim.from_margin("terminal.in_X", "F ⊆ X (terminal set admissible)", how_x, m_x),
        Claim.from_margin("terminal.K_in_U", "−K F ⊆ U (LQR input admissible in F)", how_u, m_u),
    )


def distance_to_finf(F: CCG, F_inf: CCG, n_dirs: int = 400, seed: int = 0) -> float:
    """max over sampled l of h_F(l)/h_{F∞}(l) − 1 (how much larger F is than F_∞)."""
    L = sphere_directions(F.dim, n_dirs, rng=seed)
    h_inf = np.asarray(F_inf.support(L))
    keep = h_inf > 1e-12 * np.abs(h_inf).max()
    return float(np.max(np.asarray(F.support(L[keep])) / h_inf[keep]) - 1.0)


# ---------------------------------------------------------------------------- helpers
def _sqrtm(P: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(P)
    return (V * np.sqrt(w)) @ V.T


def _inv_sqrtm(P: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(P)
    return (V / np.sqrt(w)) @ V.T
