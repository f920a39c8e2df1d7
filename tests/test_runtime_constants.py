"""The public constant views the C exporter reads (issue 22 follow-up).

Each view is a frozen dataclass with read-only arrays, views of what the runtime object
computed at construction (two calls share memory: nothing is recomputed), and every
number is checked against an independent computation: the matrices against the set's
own data, β against 1/σ_min from an SVD (and the Frobenius norm of the pseudo-inverse,
the bound the certificates use), the norms against numpy's, the hull against
support points.  ``ccgmpc/export/c_library.py`` reads no private attribute of another
object (an AST scan), so these views are the exporter's whole interface to the runtime.
"""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

import ccgmpc.export.c_library as c_library
from ccgmpc.runtime import Controller
from ccgmpc.runtime.checks import DepthCertificate, InputProjector, SuccessorCertificate
from ccgmpc.runtime.handover import BoxEllipsoidTest
from ccgmpc.runtime.ipm import DenseIPM, compiled_library
from ccgmpc.runtime.polish import Polisher
from ccgmpc.runtime.polish import compiled_library as polish_library
from ccgmpc.sets import CCG

EPS = float(np.finfo(float).eps)
ALLOWED_PRIVATE = {"_fields_"}
"""ctypes' own attribute, not a private one of ours."""


def private_reads(source: str) -> list[str]:
    """Every ``obj._name`` in ``source`` whose ``obj`` is not ``self`` (dunders and
    ``ALLOWED_PRIVATE`` aside), as ``"line: obj._name"``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Attribute) or not node.attr.startswith("_"):
            continue
        if node.attr in ALLOWED_PRIVATE or node.attr.startswith("__"):
            continue
        if isinstance(node.value, ast.Name) and node.value.id == "self":
            continue
        found.append(f"{node.lineno}: {ast.unparse(node)}")
    return found


def test_the_exporter_reads_no_private_attribute() -> None:
    source = Path(c_library.__file__).read_text()
    assert private_reads(source) == []


def test_the_scan_finds_private_reads() -> None:
    source = "def f(cert, ctrl):\n    return cert._beta, ctrl._rule.hull(1), self._x, t._fields_\n"
    assert private_reads(source) == ["2: cert._beta", "2: ctrl._rule"]


def _frozen_and_read_only(view: object) -> list[np.ndarray]:
    """Assert ``view`` is a frozen dataclass whose arrays cannot be written; its arrays."""
    first = dataclasses.fields(view)[0].name  # type: ignore[arg-type]
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(view, first, 0)
    arrays = [v for v in vars(view).values() if isinstance(v, np.ndarray)]
    for a in arrays:
        assert not a.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            a.flat[0] = 1.0
    return arrays


def _gauge(Z: CCG, xi: np.ndarray) -> float:
    return max(
        float(np.abs(xi[sl]).max()) if kind == "linf" else float(np.linalg.norm(xi[sl]))
        for kind, sl in Z.blocks()
        if sl.stop > sl.start
    )


def _constrained(rng: np.random.Generator) -> CCG:
    """A CCG in ℝ³ with 3 ℓ∞ and one 2-dim ℓ2 generator block and one equality row whose
    solution set meets the interior of the unit ball of the gauge."""
    A = rng.normal(size=(1, 5))
    return CCG(rng.normal(size=(3, 5)), rng.normal(size=3), A, A @ np.full(5, 0.1),
               cones=[("linf", 3), ("l2", 2)])  # fmt: skip


def test_successor_constants_are_the_certificates_numbers() -> None:
    rng = np.random.default_rng(3)
    Z = _constrained(rng)
    A_dyn, B_dyn = rng.normal(size=(3, 3)), rng.normal(size=(3, 2))
    cert = SuccessorCertificate(Z, (A_dyn, B_dyn))
    k = cert.constants()
    _frozen_and_read_only(k)
    assert np.shares_memory(k.stack, cert.constants().stack)
    assert (k.n, k.n_xi, k.p, k.empty) == (3, 5, 1, False)
    assert np.array_equal(k.stack, np.vstack([Z.A, Z.G]))
    assert np.array_equal(k.offset, np.concatenate([-Z.b, Z.c]))
    for v in rng.normal(size=(5, 5)):
        assert np.allclose(Z.A @ (k.null_map @ v + k.shift), Z.b, atol=1e-12)
    sigma_min = scipy.linalg.svdvals(Z.A).min()
    assert 1.0 / sigma_min <= k.beta <= (1.0 + 1e-9) / sigma_min
    assert 0.0 < k.rho < 1e-12
    g_inf = float(np.abs(Z.G).sum(axis=1).max())
    assert g_inf <= k.g_norm <= g_inf * (1 + 1e-12)
    assert np.allclose(Z.A @ k.xi_c, Z.b, atol=1e-12) and k.mu_c == _gauge(Z, k.xi_c) < 1.0
    assert k.gamma == SuccessorCertificate.GAMMA and k.target == 1.0 - k.gamma
    assert k.rounding == 4 * (5 + 2) * EPS and k.r_scale == 1.0 + 5 * EPS
    size = 2 * (g_inf + float(np.abs(Z.c).max()))
    assert size <= k.size <= size * (1 + 1e-12) + 1e-300
    assert k.y_round is not None
    gamma, a_norm, b_norm = k.y_round
    assert gamma >= 5 * EPS and a_norm >= np.linalg.norm(A_dyn, np.inf)
    assert b_norm >= np.linalg.norm(B_dyn, np.inf)


def test_without_equality_rows_or_dynamics_the_optional_constants_are_absent() -> None:
    k = SuccessorCertificate(CCG.box([1.0, 2.0])).constants()
    assert (k.p, k.null_map, k.shift, k.beta, k.rho, k.y_round) == (0, None, None, 0.0, 0.0, None)
    assert np.array_equal(k.stack, np.diag([1.0, 2.0]))


def test_depth_constants_are_the_certificates_numbers() -> None:
    Z = _constrained(np.random.default_rng(4))
    certificate = DepthCertificate(Z)
    k = certificate.constants()
    _frozen_and_read_only(k)
    assert np.shares_memory(k.M, certificate.constants().M)
    M = np.vstack([Z.G, Z.A])
    assert np.array_equal(k.M, M) and np.array_equal(k.offset, np.concatenate([Z.c, -Z.b]))
    frobenius = float(np.linalg.norm(np.linalg.pinv(M)))
    sigma_min = scipy.linalg.svdvals(M).min()
    assert k.available and 1.0 / sigma_min <= k.beta <= frobenius * (1.0 + 1e-9)
    assert k.m_norm >= np.linalg.norm(M, np.inf) and k.n == 3
    assert k.cb_norm == float(np.abs(np.concatenate([Z.c, Z.b])).max())
    flat = DepthCertificate(CCG(np.array([[1.0, 0.0], [1.0, 0.0]]), np.zeros(2))).constants()
    assert not flat.available and flat.beta == np.inf


def test_input_constants_describe_u() -> None:
    U = CCG.ball(2.0, 3, center=[0.5, -1.0, 0.0])
    k = InputProjector(U).constants()
    assert k is not None
    _frozen_and_read_only(k)
    assert np.allclose(k.G_inv @ U.G, np.eye(3), atol=1e-15)
    assert np.array_equal(k.center, U.c) and not k.centred and k.c_norm == 1.0
    assert k.rho_scale > 1.0 and k.inverse >= 1.0 and k.abs >= 4 * EPS * np.sqrt(3) * 0.5
    centred = InputProjector(CCG.box([1.0, 3.0])).constants()
    assert centred is not None and centred.centred
    cut = CCG(np.eye(2), np.zeros(2), np.array([[1.0, 1.0]]), np.zeros(1))
    assert InputProjector(cut).constants() is None


def test_box_ellipsoid_constants_describe_the_split() -> None:
    rng = np.random.default_rng(5)
    G_l = rng.normal(size=(3, 4))
    G_e = np.diag([0.5, 0.8, 0.3]) @ np.linalg.qr(rng.normal(size=(3, 3)))[0]
    F = CCG(np.hstack([G_l, G_e]), rng.normal(size=3), cones=[("linf", 4), ("l2", 3)])
    k = BoxEllipsoidTest(F).constants()
    _frozen_and_read_only(k)
    assert list(k.lin) == [0, 1, 2, 3] and k.e == slice(4, 7)
    assert np.array_equal(k.G_l, G_l) and np.array_equal(k.c, F.c)
    assert np.allclose(k.G_e_inv @ G_e, np.eye(3), atol=1e-12)
    H = np.linalg.solve(G_e, G_l)
    assert np.allclose(k.H, H, atol=1e-12) and np.allclose(k.H_pinv, np.linalg.pinv(H))
    assert k.step * scipy.linalg.svdvals(H).max() ** 2 == pytest.approx(1.0, rel=1e-12)


@pytest.fixture(scope="module")
def controller(cache_file: Path) -> Controller:
    return Controller.load(cache_file, time_budget=np.inf)


def test_the_controllers_views(controller: Controller) -> None:
    c = controller
    F = c.terminal
    h = c.handover_constants()
    for view in (h, h.depth, *([h.box_ellipsoid] if h.box_ellipsoid is not None else [])):
        _frozen_and_read_only(view)
    assert 1.0 < h.limit <= 1.0 + c.handover.tol
    assert np.array_equal(h.box_lo, c.handover.box_lo) and np.array_equal(h.c, F.c)
    assert np.array_equal(h.depth.M, np.vstack([F.G, F.A]))
    assert (h.box_ellipsoid is not None) == BoxEllipsoidTest.applies(F)
    for m in (c.indices[0], c.indices[-1]):
        lo, hi = c.region_hull(m)
        S = c.sequence[m]
        for i in range(S.dim):
            e = np.eye(S.dim)[i]
            assert lo[i] <= S.support_point(-e)[i] and S.support_point(e)[i] <= hi[i]
        hint = c.generator_hint(m)
        assert hint is None or hint.stop - hint.start == c.design.tightened[m - 1].n_generators


@pytest.mark.skipif(compiled_library()[0] is None or polish_library()[0] is None,
                    reason="the compiled extensions are not built")  # fmt: skip
def test_the_compiled_problems(controller: Controller) -> None:
    m = controller.indices[0]
    problem = controller.problems[m]
    for solver in (DenseIPM(problem).compiled, controller.polisher(m).compiled):
        assert solver is not None
        with pytest.raises(dataclasses.FrozenInstanceError):
            solver.work = (0,)  # type: ignore[misc]
        fields = dict(solver.fields)
        assert (fields["n"], fields["m"]) == (problem.n_variables, problem.n_rows)
        assert min(solver.work) > 0
        for value in fields.values():
            assert not isinstance(value, np.ndarray) or not value.flags.writeable
    assert Polisher(problem, engine="numpy").compiled is None
