"""Elimination of the equality rows: every z with A_E z = b_E is z = A_E⁺ b_E + N w.

The columns of N are an orthonormal basis of null(A_E) and A_E⁺ is the
Moore–Penrose pseudo-inverse, so for b_E in the range of A_E the map w ↦ z is a
bijection onto the affine set {z : A_E z = b_E}.  The active-set polish and the
dense interior-point solver both work in the coordinates w, with the one
:class:`Reduction` of a problem (:func:`reduction`, computed once per problem).
"""

from __future__ import annotations

import threading
import weakref
from dataclasses import dataclass

import numpy as np
import scipy.linalg as la

from ccgmpc.data.conic import ConeRows, ConicProblem


def null_space_and_pinv(AE: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An orthonormal basis of null(A_E) and A_E⁺, from a pivoted QR of A_Eᵀ when A_E has
    full row rank (A_Eᵀ Π = Q R gives A_E⁺ = Q_r R_r⁻ᵀ Πᵀ), else from an SVD."""
    Q, R, piv = la.qr(AE.T, pivoting=True)
    d = np.abs(np.diag(R))
    if d.size and d.min() > d.max() * 1e-12:
        r = d.size
        pinv = np.empty((AE.shape[1], AE.shape[0]))
        pinv[:, piv] = Q[:, :r] @ la.solve_triangular(R[:r, :r], np.eye(r), trans="T")
        return Q[:, r:], pinv
    Us, sv, Vt = la.svd(AE, full_matrices=True)
    rank = int((sv > sv.max() * 1e-12).sum()) if sv.size else 0
    return Vt[rank:].T, (Vt[:rank].T / sv[:rank]) @ Us[:, :rank].T


def eliminate(A: np.ndarray, eq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, A_E⁺) for the rows ``eq`` of the dense A; (I, an n×0 matrix) without rows."""
    if eq.size:
        return null_space_and_pinv(A[eq])
    return np.eye(A.shape[1]), np.zeros((A.shape[1], 0))


@dataclass(frozen=True, eq=False)
class Reduction:
    """The elimination of a problem's equality rows (module docstring), as a reduction:
    ``apply(z, b)`` = w = Nᵀ(z − z_p(b)) and ``invert(w, b)`` = z_p(b) + N w, with the
    particular point z_p(b) = A_E⁺ b_E.  ``invert(apply(z, b), b)`` is the orthogonal
    projection of z onto {z : A_E z = A_E z_p(b)}, z itself when A_E z = b_E.
    The arrays are read-only (one Reduction is shared)."""

    eq: np.ndarray
    """The zero-cone rows E of b."""
    N: np.ndarray
    """n × n_w, an orthonormal basis of null(A_E)."""
    AE_pinv: np.ndarray
    """n × |E|, A_E⁺."""

    @classmethod
    def of(cls, A: np.ndarray, eq: np.ndarray) -> Reduction:
        """The reduction of the rows ``eq`` of the dense A."""
        N, AE_pinv = eliminate(A, eq)
        arrays = (np.array(eq, dtype=int), np.ascontiguousarray(N), np.ascontiguousarray(AE_pinv))
        for a in arrays:
            a.flags.writeable = False
        return cls(*arrays)

    @property
    def n_w(self) -> int:
        """The unknowns left, dim null(A_E)."""
        return int(self.N.shape[1])

    def particular(self, b: np.ndarray) -> np.ndarray:
        """z_p(b) = A_E⁺ b_E."""
        return self.AE_pinv @ b[self.eq]

    def apply(self, z: np.ndarray, b: np.ndarray) -> np.ndarray:
        """w = Nᵀ(z − z_p(b))."""
        return self.N.T @ (z - self.particular(b))

    def invert(self, w: np.ndarray, b: np.ndarray) -> np.ndarray:
        """z = z_p(b) + N w."""
        return self.particular(b) + self.N @ w


_CACHE: weakref.WeakKeyDictionary[ConicProblem, Reduction] = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


def reduction(problem: ConicProblem) -> Reduction:
    """The :class:`Reduction` of ``problem``, computed on first use and shared while the
    problem lives (the dense solver and the polish of one problem use the same one)."""
    with _LOCK:
        found = _CACHE.get(problem)
        if found is None:
            found = Reduction.of(problem.A.toarray(), ConeRows.of(problem.cones).zero)
            _CACHE[problem] = found
        return found
