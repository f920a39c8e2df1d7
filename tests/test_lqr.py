"""The LQR gain and cost matrix against python-control and a plain Riccati iteration."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from ccgmpc.design.model import Model, dlqr, triple_integrator

CONFIGS = ("phantom4pro", "thesis_phantom", "thesis_planar", "thesis_toy2d")


def _riccati_iteration(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, tol: float = 1e-13
) -> tuple[np.ndarray, np.ndarray]:
    """P ← Q + AᵀPA − AᵀPB (R + BᵀPB)⁻¹ BᵀPA from P = Q until it stops moving;
    K = (R + BᵀPB)⁻¹ BᵀPA."""
    P = Q.copy()
    for _ in range(100_000):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P_next = Q + A.T @ P @ A - A.T @ P @ B @ K
        if np.abs(P_next - P).max() <= tol * np.abs(P).max():
            P = P_next
            break
        P = P_next
    else:
        raise AssertionError("Riccati iteration did not converge")
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A), P


@pytest.mark.parametrize("name", CONFIGS)
def test_model_gain_matches_python_control(model_of: Callable[[str], Model], name: str) -> None:
    control = pytest.importorskip("control", reason="python-control is in the dev extra")
    m = model_of(name)
    K_ref, P_ref, _ = control.dlqr(m.A, m.B, m.Q, m.R)
    np.testing.assert_allclose(m.K, K_ref, rtol=1e-7, atol=1e-9 * np.abs(K_ref).max())
    np.testing.assert_allclose(m.P, P_ref, rtol=1e-7, atol=1e-9 * np.abs(P_ref).max())


@pytest.mark.parametrize("name", CONFIGS)
def test_model_gain_matches_riccati_iteration(model_of: Callable[[str], Model], name: str) -> None:
    m = model_of(name)
    K_ref, P_ref = _riccati_iteration(m.A, m.B, m.Q, m.R)
    np.testing.assert_allclose(m.K, K_ref, rtol=1e-6, atol=1e-8 * np.abs(K_ref).max())
    np.testing.assert_allclose(m.P, P_ref, rtol=1e-6, atol=1e-8 * np.abs(P_ref).max())
    assert np.abs(np.linalg.eigvals(m.A - m.B @ K_ref)).max() < 1


def test_dlqr_on_a_scalar_closed_form() -> None:
    """a = 2, b = 1, q = r = 1: P = 2 + √5 solves p = 1 + 4p − 4p²/(1 + p), k = 2p/(1 + p)."""
    K, P = dlqr(np.array([[2.0]]), np.array([[1.0]]), np.eye(1), np.eye(1))
    p = 2 + np.sqrt(5)
    assert P[0, 0] == pytest.approx(p, rel=1e-12)
    assert K[0, 0] == pytest.approx(2 * p / (1 + p), rel=1e-12)


def test_dlqr_on_a_triple_integrator_against_both() -> None:
    control = pytest.importorskip("control", reason="python-control is in the dev extra")
    A, B = triple_integrator(0.1, 2)
    Q, R = np.diag([10.0, 10.0, 1.0, 1.0, 0.1, 0.1]), 0.5 * np.eye(2)
    K, P = dlqr(A, B, Q, R)
    K_c, P_c, _ = control.dlqr(A, B, Q, R)
    K_r, P_r = _riccati_iteration(A, B, Q, R)
    for K_ref, P_ref in ((K_c, P_c), (K_r, P_r)):
        np.testing.assert_allclose(K, K_ref, rtol=1e-6)
        np.testing.assert_allclose(P, P_ref, rtol=1e-6)
