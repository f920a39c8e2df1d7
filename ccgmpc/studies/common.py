"""What the studies share: the bundled configs, the thesis' reference numbers, and set probes."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TypeVar

import numpy as np

from ccgmpc.sets import CCG

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
THESIS_CFG = CONFIGS / "thesis_phantom.yaml"
DEFAULT_CFG = CONFIGS / "phantom4pro.yaml"
TOY_CFG = CONFIGS / "thesis_toy2d.yaml"

STEPS = 30
"""Ticks per closed-loop run (J = 12 plus room to settle)."""
DEPTH_TOL = 1e-6
"""x ∉ Z when its membership depth exceeds 1 + DEPTH_TOL."""

THESIS_51 = {"thesis": (39, 3.04e-3), "inner": (36, 2.26e-3), "finf": (30_003, 3.98)}
"""Thesis Table 5.1: (generators, seconds) of F_s, the inner RPI set and F_∞."""
THESIS_52 = {"thesis": (183, 1.12e-2), "finf": (30_147, 4.27)}
"""Thesis Table 5.2: (generators, seconds) of X_12 from F_s and from F_∞."""

T = TypeVar("T")


def median_time(
    fn: Callable[[], T], repeats: int, clock: Callable[[], float] = time.perf_counter
) -> tuple[T, float]:
    """The result of ``fn`` and the median time over ``repeats`` ≥ 1 calls, read from
    ``clock`` (wall time by default; ``time.process_time`` for this process' CPU time)."""
    times, out = [], None
    for _ in range(max(1, repeats)):
        start = clock()
        out = fn()
        times.append(clock() - start)
    assert out is not None
    return out, statistics.median(times)


def outside(Z: CCG, x: np.ndarray) -> bool:
    """x ∉ Z: membership depth above 1 + DEPTH_TOL."""
    return Z.membership_depth(x) > 1.0 + DEPTH_TOL


def ray_extent(Z: CCG, x: np.ndarray, d: np.ndarray, T: float) -> tuple[float, float]:
    """(t_min, t_max) with x + t d ∈ Z, from the support of Z ∩ {x + s d : |s| ≤ T} along ±d."""
    seg = CCG(T * d[:, None], x)
    W = seg.intersect(Z)
    h = np.asarray(W.support(np.vstack([d, -d])))
    dd = float(d @ d)
    return float(-(h[1] + d @ x) / dd), float((h[0] - d @ x) / dd)


def region_scale(Z: CCG) -> tuple[np.ndarray, float]:
    """Half-widths of the interval hull of Z (floored at 1e-9) and a ray length that crosses Z."""
    lo, hi = Z.interval_hull()
    half = np.maximum((hi - lo) / 2, 1e-9)
    return half, float(4 * np.linalg.norm(hi - lo) + 1.0)


def interval_bands(seq: Sequence[CCG], dims: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """(len(seq), len(dims)) lower and upper support values of each set along ±e_d."""
    lo, hi = [], []
    for Z in seq:
        E = np.eye(Z.dim)[list(dims)]
        h = np.asarray(Z.support(np.vstack([E, -E])))
        hi.append(h[: len(dims)])
        lo.append(-h[len(dims) :])
    return np.array(lo), np.array(hi)


def polygon_area(P: np.ndarray) -> float:
    """Shoelace area of the polygon with vertices P (rows, in order)."""
    x, y = P[:, 0], P[:, 1]
    return 0.5 * abs(float(x @ np.roll(y, -1) - y @ np.roll(x, -1)))
