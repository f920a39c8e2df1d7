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

    â_{k+1} = Π_δ(â_k, Π_W(â_k + clip(λ (y_k − â_k), −δ, δ))),

Π_W the clip to [−W, W] and Π_δ(â_k, ·) the step shortened, one ulp at a time,
until the computed |â_{k+1} − â_k| is ≤ δ.  Clipping onto an interval that holds
â_k moves a point towards â_k, so the bounds hold exactly in floating point:

    ‖â_k‖∞ ≤ W    and    ‖â_{k+1} − â_k‖∞ ≤ δ        for every k and every input.

On a constant y_k = c with ‖c‖∞ < W each component steps by ±δ while
λ|c_i − â_i| > δ and then decays geometrically, â_i − c_i ← (1 − λ)(â_i − c_i),
so â → c.

**Use.**  The flight loop regulates e = x − x̄ with x̄ = [r; 0; −â] (hover at r
against the acceleration â), so a constant w leaves no steady offset; the error
dynamics see d_k − E â_k plus the step â_{k+1} − â_k on the acceleration rows.

Build-free: numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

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


def effect_matrix(A: npt.ArrayLike, acceleration: tuple[int, ...]) -> np.ndarray:
    """E = (A − I) S: the one-tick effect of a constant external acceleration (module docstring)."""
    A_ = np.asarray(A, dtype=float)
    S = np.eye(A_.shape[0])[:, list(acceleration)]
    return (A_ - np.eye(A_.shape[0])) @ S


class AccelerationEstimator:
    """The filter of the module docstring for a model (A, acceleration rows).

    ``value`` is â_k, the estimate to use at the current tick; :meth:`update` takes
    the realised mismatch of the tick just flown and moves it to â_{k+1}.
    """

    def __init__(
        self,
        config: EstimatorConfig,
        A: npt.ArrayLike,
        acceleration: tuple[int, ...],
        initial: npt.ArrayLike | None = None,
    ) -> None:
        self.config = config
        E = effect_matrix(A, acceleration)
        self._pv = [i for i in range(E.shape[0]) if i not in set(acceleration)]
        self._solve = np.linalg.pinv(E[self._pv])
        self._n = len(acceleration)
        self.value = np.zeros(self._n)
        self.reset(initial)

    def reset(self, initial: npt.ArrayLike | None = None) -> None:
        """Start at ``initial`` (e.g. what hover before take-off measured), clipped to W."""
        a0 = np.zeros(self._n) if initial is None else np.asarray(initial, dtype=float)
        if a0.shape != (self._n,) or not np.isfinite(a0).all():
            raise ValueError(f"initial estimate must be {self._n} finite numbers, got {initial!r}")
        W = self.config.bound
        self.value = np.clip(a0, -W, W)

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
        step = np.clip(cfg.gain * (y - a), -cfg.rate, cfg.rate)
        self.value = bounded_step(a, np.clip(a + step, -cfg.bound, cfg.bound), cfg.rate)
        return self.value.copy()


def bounded_step(previous: np.ndarray, candidate: np.ndarray, rate: float) -> np.ndarray:
    """``candidate`` moved towards ``previous`` by ulps until fl(|candidate − previous|) ≤ rate."""
    out = candidate.copy()
    while True:
        over = np.abs(out - previous) > rate
        if not over.any():
            return out
        out[over] = np.nextafter(out[over], previous[over])
