"""Sets that are products of boxes and balls, read as norm constraints.

The admissible sets of a spec (X, U, boxes) are CCGs without equality rows in
which every block of ξ acts on its own coordinates through an invertible
square matrix G_b.  Such a set is

    Z = ∩_b {x : ‖M_b (x − c)‖_b ≤ 1},   M_b = G_b⁻¹ on the block's coordinates,

with ‖·‖_b the ℓ∞ norm for a box block and the ℓ2 norm for a ball block.  The
compiler writes these rows directly, and containment in Z is decided block by
block.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ccgmpc.sets.ccg import CCG, ConeKind


class NormBlock(NamedTuple):
    """One factor {x : ‖M (x − c)‖ ≤ 1} of a product of boxes and balls."""

    kind: ConeKind
    M: np.ndarray
    c: np.ndarray


def norm_blocks(Z: CCG) -> list[NormBlock]:
    """Z = ∩_b {x : ‖M_b(x − c)‖ ≤ 1} for a product of full-dimensional boxes and balls.

    Raises ``ValueError`` when Z has equality rows, when a block's generators
    are not square and invertible on their own coordinates, or when two blocks
    share a coordinate or a coordinate is flat.
    """
    if not Z.is_unconstrained:
        raise ValueError("norm_blocks needs a set without equality constraints")
    out, used = [], np.zeros(Z.dim, dtype=bool)
    for kind, sl in Z.blocks():
        Gb = Z.G[:, sl]
        rows = np.flatnonzero(np.abs(Gb).max(axis=1) > 0)
        if rows.size != Gb.shape[1] or used[rows].any():
            raise ValueError("set is not a product of full-dimensional boxes and balls")
        used[rows] = True
        M = np.zeros((rows.size, Z.dim))
        M[:, rows] = np.linalg.inv(Gb[rows])
        out.append(NormBlock(kind, M, Z.c))
    if not used.all():
        raise ValueError("set is flat in some coordinates; it is not a product of boxes and balls")
    return out


def is_norm_product(Z: CCG) -> bool:
    """True iff :func:`norm_blocks` can read Z as a product of boxes and balls."""
    try:
        norm_blocks(Z)
    except ValueError:
        return False
    return True


def box_extent(F: CCG, M: np.ndarray, c: np.ndarray) -> np.ndarray:
    """max_{x∈F} |m_iᵀ(x − c)| for every row m_i of M, from exact support functions
    (max(h_F(m_i) − m_iᵀc, h_F(−m_i) + m_iᵀc))."""
    h = np.asarray(F.support(np.vstack([M, -M])))
    shift = M @ c
    return np.maximum(h[: len(M)] - shift, h[len(M) :] + shift)


def containment_margin(F: CCG, Z: CCG) -> tuple[float, str]:
    """Sound margin of F ⊆ Z for a product Z of boxes and balls, and the method used.

    The margin is 1 − max_b max_{x∈F} ‖M_b(x − c)‖_b.  Box blocks use exact
    support functions (:func:`box_extent`); ball blocks use :meth:`CCG.norm_bound`, an upper bound.
    A margin ≥ 0 therefore proves F ⊆ Z.
    """
    worst, methods = 0.0, set()
    for kind, M, c in norm_blocks(Z):
        if kind == "linf":
            worst = max(worst, float(np.max(box_extent(F, M, c))))
            methods.add("exact support functions")
        else:
            worst = max(worst, F.norm_bound(center=M @ c, R=M))
            methods.add("norm upper bound")
    return 1.0 - worst, " + ".join(sorted(methods))
