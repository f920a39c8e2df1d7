"""The disturbance laws d ∈ D of the linear plant, x⁺ = A x + B u + d.

D = {G_D θ + c_D : ‖θ‖∞ ≤ 1} is a zonotope.  The laws are

* ``"none"``:   d = 0;
* ``"random"``: θ uniform in the box [−1, 1]^{n_θ};
* ``"vertex"``: θ a uniformly random vertex of {±1}^{n_θ};
* ``"worst"``:  the vertex whose successor is deepest outside (or least inside)
  the set the guarantee says x⁺ must lie in.  Membership depth is convex in x⁺,
  hence in θ, so its maximum over the box is attained at a vertex.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np

from ccgmpc.sets import CCG
from ccgmpc.sets.zonotope import require_zonotope
from ccgmpc.sets.zonotope import zonotope_vertices as disturbance_vertices

DisturbanceKind = Literal["none", "random", "vertex", "worst"]
DISTURBANCES: tuple[DisturbanceKind, ...] = ("none", "random", "vertex", "worst")
MEMBERSHIP_TOL = 1e-6
"""Tolerance of the constraint checks: x ∈ X and u ∈ U up to a relative 1e-6 on block norms."""


class DisturbanceLaw:
    """Draws d ∈ D by one of :data:`DISTURBANCES` (module docstring); the law of
    :func:`simulate` and of the ``linear`` plant of ``ccgmpc fly``.

    ValueError when D does not suit the law (``random``, ``vertex`` and ``worst``
    need a zonotope small enough to enumerate).  The caller checks ``kind``.
    """

    def __init__(self, D: CCG, kind: DisturbanceKind, rng: np.random.Generator) -> None:
        if kind == "random":
            require_zonotope(D, "D of the disturbance law")
        self.vertices = disturbance_vertices(D) if kind in ("vertex", "worst") else None
        self.D, self.kind, self.rng = D, kind, rng

    def draw(
        self, nominal: np.ndarray, depth: Callable[[np.ndarray], float] | None = None
    ) -> np.ndarray:
        """d for the successor ``nominal`` + d; ``worst`` maximises ``depth(nominal + v)``
        over the vertices v of D (the membership depth in the set x⁺ must lie in)."""
        D, kind, vertices = self.D, self.kind, self.vertices
        if kind == "random":
            return D.G @ self.rng.uniform(-1.0, 1.0, D.n_generators) + D.c
        if kind == "vertex":
            assert vertices is not None
            return vertices[self.rng.integers(len(vertices))]
        if kind == "worst":
            assert vertices is not None and depth is not None
            return vertices[int(np.argmax([depth(nominal + v) for v in vertices]))]
        return np.zeros(D.dim)
