"""The realised model mismatch of a closed-loop run, measured against the disturbance set D.

The design assumes the plant is x(k+1) = A x(k) + B u(k) + d(k) with d(k) ∈ D
(eq. 4.11 for the quadrotor).  On any other plant the same equation *defines*
the realised mismatch

    d_k = x_{k+1} − A x_k − B u_k                                   (model coordinates),

and the guarantee of the robust design applies to the run only if d_k ∈ D at
every tick.  :func:`measure` reports, per physical quantity (position,
velocity, acceleration), the largest ‖d_k‖∞ over the run, and the fraction of
ticks with d_k ∉ D.

With an onboard estimate â_k of the external acceleration the controller
regulates e_k = x_k − x̄_k, x̄_k = [r_k; 0; −â_k], and since A x̄ − x̄ = −E â
(E = (A − I) S, S the acceleration rows, :mod:`ccgmpc.flight.estimator`) and
x̄_{k+1} − x̄_k = [Δr; 0; −Δâ_k] with A[Δr; 0; 0] = [Δr; 0; 0], the error obeys
e_{k+1} = A e_k + B u_k + d_e,k (r_{k+1} taken as the r the tick was flown with) with

    d_e,k = d_k − E â_k + S (â_{k+1} − â_k)                          (:func:`residual`),

the residual mismatch: what neither the model nor the estimate accounts for,
plus the estimate's own step.  The certificate covers the flight iff d_e,k ∈ D,
‖â_k‖∞ ≤ W and ‖â_{k+1} − â_k‖∞ ≤ δ at every tick, for the W and δ the build
certified (:func:`certificate`); without an estimate â ≡ 0 and d_e = d.

Membership d ∈ D is decided exactly when D is an axis-aligned box
(:meth:`CCG.as_box`), i.e. a zonotope whose generator matrix has at most one
non-zero per row and per column (the quadrotor's D of eq. 4.11 and the per-component box): then
d ∈ D ⇔ |d_i − c_i| ≤ h_i for every i, with h_i = 0 on the rows D does not
disturb.  ``tol`` (absolute, default 1e-9) absorbs floating-point rounding of
x_{k+1} − A x_k − B u_k only; it is far below any physical mismatch.  Any other D
is decided by the conic membership test of :meth:`CCG.contains`.

:func:`quantile_box` and :func:`quantile_dmax` turn a sample of d_k into the
bounds :mod:`ccgmpc.cli.calibrate` recommends.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
import numpy.typing as npt

from ccgmpc.sets import CCG

ROUNDING_TOL = 1e-9
"""Absolute margin on |d_i − c_i| ≤ h_i for the rounding of x⁺ − A x − B u (module docstring)."""
QUANTITIES: tuple[str, ...] = ("position", "velocity", "acceleration")


def realised(
    states: npt.ArrayLike, inputs: npt.ArrayLike, A: npt.ArrayLike, B: npt.ArrayLike
) -> np.ndarray:
    """d_k = x_{k+1} − A x_k − B u_k for k = 0 … T−1, as rows (T, n_x).

    ``states`` holds x_0 … x_T (T+1 rows), ``inputs`` u_0 … u_{T−1}.
    """
    X = np.asarray(states, dtype=float)
    U = np.asarray(inputs, dtype=float)
    A_, B_ = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    if X.ndim != 2 or U.ndim != 2 or len(X) != len(U) + 1:
        raise ValueError(f"states must have one row more than inputs, got {X.shape} and {U.shape}")
    return X[1:] - X[:-1] @ A_.T - U @ B_.T


def outside(d: npt.ArrayLike, D: CCG, tol: float = ROUNDING_TOL) -> np.ndarray:
    """Boolean per row of ``d``: d_k ∉ D (exact for a box D, up to the rounding margin ``tol``)."""
    rows = np.atleast_2d(np.asarray(d, dtype=float))
    box = D.as_box()
    if box is not None:
        c, h = box
        return (np.abs(rows - c) > h + tol).any(axis=1)
    return np.array([not D.contains(r, tol) for r in rows], dtype=bool)


def component_slices(n_x: int, groups: Mapping[str, Sequence[int]] | None = None) -> dict:
    """Quantity → state indices: ``groups`` when given, else thirds of x = [p; v; a]."""
    if groups:
        return {q: tuple(int(i) for i in idx) for q, idx in groups.items() if q in QUANTITIES}
    if n_x % 3:
        raise ValueError(f"x = [p; v; a] needs a state dimension divisible by 3, got {n_x}")
    n = n_x // 3
    return {q: tuple(range(j * n, (j + 1) * n)) for j, q in enumerate(QUANTITIES)}


@dataclass(frozen=True)
class MismatchReport:
    """The mismatch of one run against D.

    ``max_norm[q]`` = max_k ‖d_k[q]‖∞ per quantity q; ``ticks`` the number of
    d_k; ``outside_fraction`` the fraction with d_k ∉ D; ``outside_acceleration``
    the fraction whose acceleration part alone already leaves D's acceleration
    box (None when D is not a box); ``D_half_widths[q]`` the box of D per
    quantity (None when D is not a box).
    """

    max_norm: dict[str, float]
    ticks: int
    outside_fraction: float
    outside_acceleration: float | None
    D_half_widths: dict[str, list[float]] | None = field(default=None)

    def as_dict(self) -> dict:
        """JSON-ready form (the ``mismatch`` entry of a flight summary)."""
        return {
            "max_abs": dict(self.max_norm),
            "ticks": self.ticks,
            "outside_D_fraction": self.outside_fraction,
            "outside_D_acceleration_fraction": self.outside_acceleration,
            "D_half_widths": self.D_half_widths,
        }


def measure(
    d: npt.ArrayLike,
    D: CCG,
    groups: Mapping[str, Sequence[int]] | None = None,
    tol: float = ROUNDING_TOL,
) -> MismatchReport:
    """Per-quantity max ‖d_k‖∞ and the fraction of ticks with d_k ∉ D (module docstring)."""
    rows = np.atleast_2d(np.asarray(d, dtype=float))
    slices = component_slices(rows.shape[1], groups)
    max_norm = {q: float(np.abs(rows[:, list(idx)]).max(initial=0.0)) for q, idx in slices.items()}
    out = outside(rows, D, tol) if len(rows) else np.zeros(0, dtype=bool)
    box = D.as_box()
    acc_out: float | None = None
    widths: dict[str, list[float]] | None = None
    if box is not None:
        c, h = box
        widths = {q: h[list(idx)].tolist() for q, idx in slices.items()}
        if "acceleration" in slices and len(rows):
            a = list(slices["acceleration"])
            acc_out = float((np.abs(rows[:, a] - c[a]) > h[a] + tol).any(axis=1).mean())
    return MismatchReport(
        max_norm, len(rows), float(out.mean()) if len(rows) else 0.0, acc_out, widths
    )


def residual(
    d: npt.ArrayLike, estimates: npt.ArrayLike, A: npt.ArrayLike, acceleration: Sequence[int]
) -> np.ndarray:
    """d_e,k = d_k − E â_k + S (â_{k+1} − â_k) for k = 0 … T−1 (module docstring).

    ``d`` holds d_0 … d_{T−1} (T rows), ``estimates`` â_0 … â_T (T+1 rows).
    """
    rows = np.atleast_2d(np.asarray(d, dtype=float))
    est = np.asarray(estimates, dtype=float)
    A_ = np.asarray(A, dtype=float)
    acc = list(acceleration)
    if est.shape != (len(rows) + 1, len(acc)):
        raise ValueError(f"estimates must be ({len(rows) + 1}, {len(acc)}), got {est.shape}")
    S = np.eye(A_.shape[0])[:, acc]
    E = (A_ - np.eye(A_.shape[0])) @ S
    return rows - est[:-1] @ E.T + np.diff(est, axis=0) @ S.T


@dataclass(frozen=True)
class EstimateReport:
    """The estimate â_0 … â_T of one flight against its budget: ``bound`` W and ``rate`` δ,
    the largest ‖â_k‖∞ and ‖â_{k+1} − â_k‖∞, and the fractions of ticks k = 0 … T−1 with
    ‖â_k‖∞ > W or ‖â_{k+1} − â_k‖∞ > δ (exact comparisons: the estimator's bounds hold in
    floating point).  ``certified``: the build's certificate holds this budget."""

    bound: float
    rate: float
    max_abs: float
    max_step: float
    outside_bound_fraction: float
    outside_rate_fraction: float
    certified: bool

    @classmethod
    def of(
        cls, estimates: npt.ArrayLike, bound: float, rate: float, certified: bool
    ) -> EstimateReport:
        """The report of the estimates (T+1 rows) against W = ``bound`` and δ = ``rate``."""
        est = np.atleast_2d(np.asarray(estimates, dtype=float))
        size = np.abs(est[:-1]).max(axis=1, initial=0.0)
        step = np.abs(np.diff(est, axis=0)).max(axis=1, initial=0.0)
        ticks = len(step)
        return cls(
            float(bound), float(rate), float(np.abs(est).max(initial=0.0)),
            float(step.max(initial=0.0)),
            float((size > bound).mean()) if ticks else 0.0,
            float((step > rate).mean()) if ticks else 0.0, bool(certified),
        )  # fmt: skip

    @property
    def held(self) -> bool:
        """The budget is certified and held at every tick."""
        return self.certified and self.outside_bound_fraction == self.outside_rate_fraction == 0


def certificate(
    d: npt.ArrayLike,
    estimates: npt.ArrayLike | None,
    A: npt.ArrayLike,
    D: CCG,
    groups: Mapping[str, Sequence[int]] | None = None,
    budget: tuple[float, float] | None = None,
    certified: tuple[float, ...] | None = None,
) -> dict:
    """The per-flight certificate report (module docstring): ``max_abs`` of the realised
    d_k, and for the residual d_e,k of :func:`residual` the :class:`MismatchReport` entries
    (``outside_D_fraction`` the share of ticks with d_e,k ∉ D, decided as :func:`outside`),
    ``residual_max_abs``, ``estimate`` (an :class:`EstimateReport` of the estimates against
    ``budget`` (W, δ) the estimator ran with, certified when the build's ``certified``
    (W, δ) holds it; None without an estimate) and ``guarantee_held``."""
    rows = np.atleast_2d(np.asarray(d, dtype=float))
    slices = component_slices(rows.shape[1], groups)
    raw = measure(rows, D, groups)
    if estimates is None:
        report, est = raw, None
    else:
        if budget is None:
            raise ValueError("an estimate needs its budget (W, δ)")
        d_e = residual(rows, estimates, A, slices["acceleration"])
        report = measure(d_e, D, groups)
        covered = certified is not None and budget[0] <= certified[0] and budget[1] <= certified[1]
        est = EstimateReport.of(estimates, *budget, covered)
    out = report.as_dict()
    out["residual_max_abs"] = out["max_abs"]
    out["max_abs"] = dict(raw.max_norm)
    out["estimate"] = None if est is None else asdict(est)
    out["guarantee_held"] = report.outside_fraction == 0 and (est is None or est.held)
    return out


def quantile_box(d: npt.ArrayLike, q: float, tol: float = ROUNDING_TOL) -> np.ndarray:
    """Half-widths h of a centred box {|d_i| ≤ h_i} holding a fraction ≥ q of the rows of ``d``.

    The box has the shape of the per-coordinate q-quantiles w_i of |d_i| and is
    scaled by s = the q-quantile of max_i |d_i|/w_i, so it holds ≥ q of the
    samples *jointly*, h = s·w; among boxes of that shape it is the smallest.
    Coordinates whose mismatch never exceeds ``tol`` (rounding) get h_i = 0.
    """
    rows = np.abs(np.atleast_2d(np.asarray(d, dtype=float)))
    if not 0.0 < q <= 1.0:
        raise ValueError(f"quantile must be in (0, 1], got {q}")
    if not len(rows):
        raise ValueError("no mismatch samples")
    live = rows.max(axis=0) > tol
    h = np.zeros(rows.shape[1])
    if not live.any():
        return h
    w = np.quantile(rows[:, live], q, axis=0, method="inverted_cdf")
    w = np.where(w > 0, w, rows[:, live].max(axis=0))
    s = float(np.quantile((rows[:, live] / w).max(axis=1), q, method="inverted_cdf"))
    h[live] = s * w
    return h


def quantile_dmax(d: npt.ArrayLike, q: float, acceleration: Sequence[int]) -> float:
    """The q-quantile of ‖d_k[a]‖∞: the smallest scalar Dmax (eq. 4.11) holding ≥ q of d_k[a]."""
    rows = np.atleast_2d(np.asarray(d, dtype=float))
    if not 0.0 < q <= 1.0:
        raise ValueError(f"quantile must be in (0, 1], got {q}")
    norms = np.abs(rows[:, list(acceleration)]).max(axis=1)
    return float(np.quantile(norms, q, method="inverted_cdf"))
