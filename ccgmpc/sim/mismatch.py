"""The realised model mismatch of a closed-loop run, measured against the disturbance set D.

The design assumes the plant is x(k+1) = A x(k) + B u(k) + d(k) with d(k) ∈ D
(eq. 4.11 for the quadrotor).  On any other plant the same equation *defines*
the realised mismatch

    d_k = x_{k+1} − A x_k − B u_k                                   (model coordinates),

and the guarantee of the robust design applies to the run only if d_k ∈ D at
every tick.  :func:`measure` reports, per physical quantity (position,
velocity, acceleration), the largest ‖d_k‖∞ over the run, and the fraction of
ticks with d_k ∉ D.

Membership d ∈ D is decided exactly when D is an axis-aligned box, i.e. a
zonotope whose generator matrix has at most one non-zero per row and per
column (the quadrotor's D of eq. 4.11 and the per-component box): then
d ∈ D ⇔ |d_i − c_i| ≤ h_i for every i, with h_i = 0 on the rows D does not
disturb.  ``tol`` (absolute, default 1e-9) absorbs floating-point rounding of
x_{k+1} − A x_k − B u_k only; it is far below any physical mismatch.  Any other D
is decided by the conic membership test of :meth:`CCG.contains`.

:func:`quantile_box` and :func:`quantile_dmax` turn a sample of d_k into the
bounds :mod:`ccgmpc.cli.calibrate` recommends.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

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


def box_of(D: CCG) -> tuple[np.ndarray, np.ndarray] | None:
    """(centre c, half-widths h) if D is an axis-aligned box (module docstring), else None."""
    if not D.is_unconstrained or any(kind != "linf" for kind, _ in D.cones):
        return None
    G = np.asarray(D.G, dtype=float)
    nonzero = G != 0.0
    if (nonzero.sum(axis=0) > 1).any() or (nonzero.sum(axis=1) > 1).any():
        return None
    return np.asarray(D.c, dtype=float).copy(), np.abs(G).sum(axis=1)


def outside(d: npt.ArrayLike, D: CCG, tol: float = ROUNDING_TOL) -> np.ndarray:
    """Boolean per row of ``d``: d_k ∉ D (exact for a box D, up to the rounding margin ``tol``)."""
    rows = np.atleast_2d(np.asarray(d, dtype=float))
    box = box_of(D)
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
    box = box_of(D)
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
