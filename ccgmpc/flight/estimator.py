"""A bounded, rate-limited estimate â of the external acceleration (wind, drag the model lacks).

**What is estimated.**  An acceleration w that is constant over a tick and enters
the translation, v̇ = a + w (a the thrust-and-gravity acceleration of the state),
moves the state by exactly what an offset of a by w does, because the model's a
integrates the jerk alone (ȧ = u, with or without a drag term on v).  Its effect
over one tick is therefore

    x⁺ = A x + B u + E w,      E = (A − I) S,      S = [0; 0; I] (the a rows),

with E = [Ts²/2 I; Ts I; 0] for the triple integrator of eq. 4.3.  The realised
mismatch d_k = x_{k+1} − A x_k − B u_k of the previous tick gives, by least
squares on its position and velocity rows only (the acceleration rows are the
thrust and rate lag, which w does not cause),

    y_k = argmin_w ‖d_k,pv − E_pv w‖ = E_pv⁺ d_k,pv.

**The filter.**  A first-order low-pass with gain λ ∈ (0, 1], its step limited to
δ per component and its value to the box of half-width W:

    â_{k+1} = Π_δ(â_k, Π_W(â_k + clip(λ (z_k − â_k), −δ, δ))),

with the target z_k = y_k for λ < 1.  With λ = 1 the estimate is meant to follow a
changing w (a gust), and â_{k+1} is used over tick k + 1 while y_k measured tick k:
the target is then the measurement extrapolated one tick, z_k = y_k + (y_k − y_{k−1})
(z_k = y_k on the first update after a reset), which removes the one-tick lag a ramp
in w would otherwise leave (``EstimatorConfig.trend``).

Π_W the clip to [−W, W] and Π_δ(â_k, ·) the step shortened, one ulp at a time,
until the computed |â_{k+1} − â_k| is ≤ δ.  Clipping onto an interval that holds
â_k moves a point towards â_k, so the bounds hold exactly in floating point:

    ‖â_k‖∞ ≤ W    and    ‖â_{k+1} − â_k‖∞ ≤ δ        for every k and every input.

**The step and the tick's own lag** (``residual_box``).  The error the controller
regulates sees, on its acceleration rows, d_a,k + (â_{k+1} − â_k): the tick's own
thrust and rate lag d_a,k (the a rows of d_k, known when â_{k+1} is chosen) plus the
estimate's step.  When the design's D is an axis-aligned box, centre c_a and
half-widths h_a on those rows, the step is also clipped, before Π_W and Π_δ, onto
the interval I = [c_a − h'_a − d_a,k, c_a + h'_a − d_a,k], h'_a = (1 − ρ) h_a with the
room ρ = :data:`EDGE_ROOM`, that keeps their sum in D:

    s = clip(clip(clip(λ (z_k − â_k), −δ, δ), I), −δ, δ).

A step already in I is left alone (the filter above, unchanged); one outside it is
shortened to I's nearer end, so the estimate never adds a full δ to a tick whose lag
already used part of D_a.  The outer clip keeps |s| ≤ δ whatever d_a,k is, and Π_W
and Π_δ only shorten s towards 0, so both bounds above hold as before; when
|d_a,k − c_a| ≤ h'_a, I holds 0 and every shortening stays in I, so d_a,k + s lies in
D with ρ h_a to spare.  That room covers the rounding: the step the residual sees is
fl(â_{k+1} − â_k), within a few ulps of W + δ of s (about 10⁻¹⁵ m/s²), far below
ρ h_a (2.5·10⁻¹⁰ m/s² for h_a = 0.25), so the acceleration rows of the residual lie in
D itself, not only within a rounding tolerance of it.  It costs lag on those ticks
only: â follows the measurement by up to |d_a,k| less.

On a constant y_k = c with ‖c‖∞ < W each component steps by ±δ while
λ|c_i − â_i| > δ and then decays geometrically, â_i − c_i ← (1 − λ)(â_i − c_i),
so â → c (z_k = c then for every λ).

**Use.**  The flight loop regulates e = x − x̄ with x̄ = [r; 0; −â] (hover at r
against the acceleration â), so a constant w leaves no steady offset; the error
dynamics see d_k − E â_k plus the step â_{k+1} − â_k on the acceleration rows.

Build-free: numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

EDGE_ROOM = 1e-9
"""ρ: the relative room the step leaves inside D's acceleration box (module docstring)."""
DEFAULT_BOUND = 1.5
"""W (m/s²): the largest external acceleration estimated, per component."""
DEFAULT_RATE = 0.05
"""δ (m/s² per tick): the largest change of the estimate in one tick, per component."""
DEFAULT_GAIN = 0.3
"""λ: the low-pass gain per tick."""


@dataclass(frozen=True)
class EstimatorConfig:
    """``bound`` W (m/s²), ``rate`` δ (m/s² per tick), ``gain`` λ ∈ (0, 1] (module docstring)."""

    bound: float = DEFAULT_BOUND
    rate: float = DEFAULT_RATE
    gain: float = DEFAULT_GAIN

    def __post_init__(self) -> None:
        for name in ("bound", "rate"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"estimator {name} must be a non-negative number, got {value!r}")
        if not (np.isfinite(self.gain) and 0 < self.gain <= 1):
            raise ValueError(f"estimator gain must be in (0, 1], got {self.gain!r}")

    @property
    def trend(self) -> float:
        """β, the weight of the measurement's last change in the target z_k = y_k +
        β (y_k − y_{k−1}): 1 for the gain λ = 1 that follows a gust, 0 for a low-pass
        (module docstring).  Not part of the certificate, as the gain is not."""
        return 1.0 if self.gain == 1 else 0.0


def effect_matrix(A: npt.ArrayLike, acceleration: tuple[int, ...]) -> np.ndarray:
    """E = (A − I) S: the one-tick effect of a constant external acceleration (module docstring)."""
    A_ = np.asarray(A, dtype=float)
    S = np.eye(A_.shape[0])[:, list(acceleration)]
    return (A_ - np.eye(A_.shape[0])) @ S


class AccelerationEstimator:
    """The filter of the module docstring for a model (A, acceleration rows).

    ``value`` is â_k, the estimate to use at the current tick; :meth:`update` takes
    the realised mismatch of the tick just flown and moves it to â_{k+1}.
    ``residual_box`` (c_a, h_a), the centre and half-widths of an axis-aligned box D on
    the acceleration rows, also keeps the step within the part of D the tick's own lag
    left (module docstring); None: the filter alone.  ``trend`` β of the target z_k
    (None: ``config.trend``).
    """

    def __init__(
        self,
        config: EstimatorConfig,
        A: npt.ArrayLike,
        acceleration: tuple[int, ...],
        initial: npt.ArrayLike | None = None,
        residual_box: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
        trend: float | None = None,
    ) -> None:
        self.config = config
        self.trend = config.trend if trend is None else float(trend)
        if not (np.isfinite(self.trend) and 0 <= self.trend <= 1):
            raise ValueError(f"estimator trend must be in [0, 1], got {trend!r}")
        E = effect_matrix(A, acceleration)
        self._acc = list(acceleration)
        self._pv = [i for i in range(E.shape[0]) if i not in set(acceleration)]
        self._solve = np.linalg.pinv(E[self._pv])
        self._n = len(acceleration)
        self._box = None if residual_box is None else _box(residual_box, self._n)
        self.value = np.zeros(self._n)
        self._last: np.ndarray | None = None
        self.reset(initial)

    def reset(self, initial: npt.ArrayLike | None = None) -> None:
        """Start at ``initial`` (e.g. what hover before take-off measured), clipped to W."""
        a0 = np.zeros(self._n) if initial is None else np.asarray(initial, dtype=float)
        if a0.shape != (self._n,) or not np.isfinite(a0).all():
            raise ValueError(f"initial estimate must be {self._n} finite numbers, got {initial!r}")
        W = self.config.bound
        self.value = np.clip(a0, -W, W)
        self._last = None

    def measurement(self, d: npt.ArrayLike) -> np.ndarray:
        """y = E_pv⁺ d_pv, the acceleration the position and velocity rows of d show."""
        return self._solve @ np.asarray(d, dtype=float)[self._pv]

    def update(self, d: npt.ArrayLike) -> np.ndarray:
        """â_{k+1} from the realised mismatch d_k of the tick just flown; returns it.

        A non-finite d (a failed estimate) leaves â unchanged.
        """
        y = self.measurement(d)
        if not np.isfinite(y).all():
            return self.value.copy()
        cfg, a = self.config, self.value
        target = y if self._last is None or not self.trend else y + self.trend * (y - self._last)
        self._last = y
        step = np.clip(cfg.gain * (target - a), -cfg.rate, cfg.rate)
        if self._box is not None:
            step = np.clip(self.residual_interval_step(d, step), -cfg.rate, cfg.rate)
        self.value = bounded_step(a, np.clip(a + step, -cfg.bound, cfg.bound), cfg.rate)
        return self.value.copy()

    def residual_interval_step(self, d: npt.ArrayLike, step: np.ndarray) -> np.ndarray:
        """``step`` clipped onto I = [c_a − h'_a − d_a, c_a + h'_a − d_a] (module docstring),
        component by component; a component whose d_a is not finite keeps its step."""
        assert self._box is not None
        centre, half = self._box
        half = half * (1.0 - EDGE_ROOM)
        d_a = np.asarray(d, dtype=float)[self._acc]
        lo, hi = centre - half - d_a, centre + half - d_a
        ok = np.isfinite(d_a)
        return np.where(ok, np.clip(step, np.where(ok, lo, 0.0), np.where(ok, hi, 0.0)), step)


def _box(box: tuple[npt.ArrayLike, npt.ArrayLike], n: int) -> tuple[np.ndarray, np.ndarray]:
    centre, half = (np.asarray(v, dtype=float).reshape(-1) for v in box)
    if centre.shape != (n,) or half.shape != (n,):
        raise ValueError(f"residual box must be {n} centres and {n} half-widths, got {box!r}")
    if not (np.isfinite(centre).all() and np.isfinite(half).all() and (half >= 0).all()):
        raise ValueError(f"residual box must be finite with half-widths ≥ 0, got {box!r}")
    return centre, half


def bounded_step(previous: np.ndarray, candidate: np.ndarray, rate: float) -> np.ndarray:
    """``candidate`` moved towards ``previous`` by ulps until fl(|candidate − previous|) ≤ rate."""
    out = candidate.copy()
    while True:
        over = np.abs(out - previous) > rate
        if not over.any():
            return out
        out[over] = np.nextafter(out[over], previous[over])
