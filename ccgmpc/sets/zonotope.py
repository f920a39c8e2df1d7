"""Zonotopes: CCGs with only ℓ∞ generators and no equality rows.

A zonotope Z = {G θ + c : ‖θ‖∞ ≤ 1} with m generators is the convex hull of
the 2^m points G θ + c, θ ∈ {±1}^m; every vertex is among them.  Disturbance
sets are zonotopes, and a convex function of the disturbance (a norm, a
membership depth) attains its maximum over Z at one of these points.
"""

from __future__ import annotations

from itertools import product

import numpy as np

from ccgmpc.sets.ccg import CCG

MAX_VERTEX_GENERATORS = 16
"""Largest generator count for which :func:`zonotope_vertices` enumerates 2^m points."""


def require_zonotope(Z: CCG, name: str = "the disturbance set") -> None:
    """Raise ``ValueError`` unless Z is a zonotope small enough to enumerate."""
    if not Z.is_unconstrained or any(kind != "linf" for kind, _ in Z.cones):
        raise ValueError(f"{name} must be a zonotope (ℓ∞ generators, no constraints), got {Z!r}")
    if Z.n_generators > MAX_VERTEX_GENERATORS:
        raise ValueError(
            f"{name} has {Z.n_generators} generators; vertex enumeration is limited to "
            f"{MAX_VERTEX_GENERATORS}"
        )


def zonotope_vertices(Z: CCG) -> np.ndarray:
    """The 2^m points G θ + c, θ ∈ {±1}^m, as rows (a superset of the vertices of Z)."""
    require_zonotope(Z)
    m = Z.n_generators
    thetas = np.array(list(product((-1.0, 1.0), repeat=m)), dtype=float).reshape(2**m, m)
    return thetas @ Z.G.T + Z.c
