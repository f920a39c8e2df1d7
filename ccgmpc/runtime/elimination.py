"""Elimination of the equality rows: every z with A_E z = b_E is z = A_E⁺ b_E + N w.

The columns of N are an orthonormal basis of null(A_E) and A_E⁺ is the
Moore–Penrose pseudo-inverse, so for b_E in the range of A_E the map w ↦ z is a
bijection onto the affine set {z : A_E z = b_E}.  The active-set polish and the
dense interior-point solver both work in the coordinates w.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as la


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
