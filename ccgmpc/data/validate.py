"""Structural validation of artifacts read from a cache file (numpy/scipy only, no build code).

The checksum (:mod:`ccgmpc.data.hdf5`) shows that a file is the one the build
wrote; these checks show that what it holds is self-consistent, so a file
damaged before it was sealed, or sealed by something else, is refused too:

* **Shapes.**  A (n×n), B (n×m), K (m×n), P, Q, A_cl (n×n), R (m×m); X, D, every
  set of the sequence in Rⁿ, U in Rᵐ; the sequence has J + 1 = N·n_horizons + 1
  sets, the robust tightened sets J; handover box (n,), inner map (n_g×n);
  state groups index 0 … n−1; labels one per state and input.
* **Model.**  Ts > 0 equals the stored spec's (``spec_facts``: what the build's
  spec parser read from the stored spec text) and, for ``triple_integrator``
  specs, A and B equal the zero-order hold of ṗ = v, v̇ = a − K_d v, ȧ = u over
  the stored Ts (eq. 4.3 when the stored ``drag`` K_d is 0 or absent, as in
  files written before drag existed), computed as exp([[A_c, B_c], [0, 0]]·Ts)
  (:func:`zero_order_hold`); the stored drag rates are non-negative and the
  stored estimate (``estimate_bound`` W > 0, ``estimate_rate`` δ ≥ 0, both or
  neither, and an optional ``estimate_gain`` λ ∈ (0, 1]) finite; for ``linear`` specs
  A and B equal the stored spec's matrices.  Both to a relative :data:`MODEL_RTOL`.
  Q = Qᵀ ⪰ 0, R = Rᵀ ≻ 0.
* **LQR.**  With S = R + BᵀPB: ‖K − S⁻¹BᵀPA‖ ≤ :data:`RICCATI_RTOL`·‖K‖,
  ‖P − (AᵀPA − AᵀPB S⁻¹BᵀPA + Q)‖ ≤ RICCATI_RTOL·‖P‖ (the discrete Riccati
  equation, §4.2.2), P = Pᵀ, A_cl = A − BK to MODEL_RTOL, ρ(A_cl) < 1.
* **Problems.**  Each problem passed the checks of its constructor on the way in
  (:class:`~ccgmpc.data.conic.ConicProblem`: cone kinds and dimensions ≥ 1 covering
  the rows, shapes, finite data, P symmetric positive semidefinite, slices inside z).
  Here: one per index of the mode's family with the mode's role; n_x = n, n_u = m;
  ``u_slice`` and ``x_slice`` N·m and (N+1)·n long and disjoint.  The zero-cone rows must imply
  x(0) = x̂ and x(1) = A x(0) + B u(0) on the variables the slices name
  (:func:`_first_step_rows`), so the runtime reads u(0) where the dynamics put it.
* **Certificate.**  Every margin a number (not NaN); a passed claim has margin ≥ 0; the
  LQR handover is allowed only if every ``terminal.*`` claim passed; a robust
  build has no failed claim (the build refuses to write one, so such a file is
  damaged).  A thesis build with failed claims loads and reads NOT CERTIFIED.
* **Constants.**  The design's solver margin equals the stored
  ``build_constants["solver_margin"]``.

Every failure raises :class:`ValueError` with one line naming the part.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg

from ccgmpc.data.artifacts import Artifacts
from ccgmpc.data.conic import ConeRows, ConicProblem

MODEL_RTOL = 1e-12
"""Relative tolerance of A, B against the spec and of A_cl against A − BK."""
RICCATI_RTOL = 1e-8
"""Relative tolerance of K and P against the Riccati equation (solver error is ~1e-13)."""
ROW_RTOL = 1e-9
"""Least-squares residual admitted when the equality rows imply the first step."""


def validate(a: Artifacts) -> None:
    """Run every check of the module docstring; ValueError (one line) on the first failure."""
    n, m = _model_shapes(a)
    _sets(a, n, m)
    _model_against_spec(a, n)
    _riccati(a)
    _problems(a, n, m)
    _certificate(a)
    margin = a.build_constants.get("solver_margin")
    if margin is not None and margin != a.design.solver_margin:
        raise ValueError(
            f"design solver margin {a.design.solver_margin} differs from the stored "
            f"build constant {margin}"
        )


def _fail_unless(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


def _is_int(value: Any, low: int = 0) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= low


def _model_shapes(a: Artifacts) -> tuple[int, int]:
    n, m = a.B.shape if a.B.ndim == 2 else (0, 0)
    _fail_unless(n >= 1 and m >= 1, f"model/B has shape {a.B.shape}, expected n×m")
    want = {"A": (n, n), "K": (m, n), "P": (n, n), "Q": (n, n), "R": (m, m), "A_cl": (n, n)}
    for key, shape in want.items():
        got = getattr(a, key).shape
        _fail_unless(got == shape, f"model/{key} has shape {got}, expected {shape}")
    _fail_unless(
        isinstance(a.Ts, float) and np.isfinite(a.Ts) and a.Ts > 0,
        f"model Ts = {a.Ts} is not a positive number",
    )
    for key in ("N", "n_horizons"):
        _fail_unless(_is_int(getattr(a, key), 1), f"model {key} = {getattr(a, key)!r}")
    _fail_unless(len(a.state_labels) == n, f"{len(a.state_labels)} state labels for {n} states")
    _fail_unless(len(a.input_labels) == m, f"{len(a.input_labels)} input labels for {m} inputs")
    for group, idx in a.groups.items():
        _fail_unless(all(_is_int(i) and i < n for i in idx), f"state group {group!r} indexes {idx}")
    return n, m


def _sets(a: Artifacts, n: int, m: int) -> None:
    d = a.design
    _fail_unless(d.mode == a.mode, f"design mode {d.mode!r} differs from file mode {a.mode!r}")
    for key, dim in (("X", n), ("U", m), ("D", n)):
        got = getattr(a, key).dim
        _fail_unless(got == dim, f"sets/{key} has dimension {got}, expected {dim}")
    J = a.N * a.n_horizons
    _fail_unless(len(d.sequence) == J + 1, f"{len(d.sequence)} sequence sets, expected {J + 1}")
    n_tight = J if a.mode == "robust" else 0
    _fail_unless(
        len(d.tightened) == n_tight, f"{len(d.tightened)} tightened sets, expected {n_tight}"
    )
    for label, S in [
        *(("sequence", S) for S in d.sequence),
        *(("tightened", S) for S in d.tightened),
    ]:
        _fail_unless(S.dim == n, f"a {label} set has dimension {S.dim}, expected {n}")
    h = d.handover
    _fail_unless(
        h.box_lo.shape == (n,) and h.box_hi.shape == (n,) and bool((h.box_lo <= h.box_hi).all()),
        "handover box is not an interval of Rⁿ",
    )
    F = d.terminal
    _fail_unless(
        h.inner_map is None or h.inner_map.shape == (F.n_generators, n),
        "handover inner map does not match the terminal set",
    )
    _fail_unless(
        isinstance(h.tol, float) and np.isfinite(h.tol) and h.tol >= 0,
        f"handover tol = {h.tol!r}",
    )
    _fail_unless(
        isinstance(d.solver_margin, float) and np.isfinite(d.solver_margin) and d.solver_margin > 0,
        f"design solver margin = {d.solver_margin!r}",
    )


def _spec_matrices(a: Artifacts) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) the stored spec defines (``spec_facts``): its own matrices, or the zero-order
    hold of the triple integrator with the stored drag (eq. 4.3 without) at its Ts."""
    facts = a.spec_facts
    kind, Ts = facts.get("kind"), facts.get("Ts")
    _fail_unless(
        isinstance(Ts, float) and Ts == a.Ts,
        f"model Ts = {a.Ts} differs from the stored spec's Ts = {Ts!r}",
    )
    if kind == "linear":
        try:
            return np.array(facts["A"], dtype=float), np.array(facts["B"], dtype=float)
        except (KeyError, TypeError, ValueError):
            raise ValueError("the stored spec's system.A or system.B is unreadable") from None
    _fail_unless(kind == "triple_integrator", f"the stored spec has system.kind {kind!r}")
    axes = facts.get("axes")
    _fail_unless(axes in (2, 3) and _is_int(axes), f"the stored spec has system.axes {axes!r}")
    _fail_unless(
        a.estimate is None
        or (
            a.estimate.bound > 0
            and a.estimate.rate >= 0
            and (a.estimate.gain is None or 0 < a.estimate.gain <= 1)
        ),
        f"the stored estimate {a.estimate!r} is not W > 0, δ ≥ 0 (and a gain in (0, 1])",
    )
    drag = a.drag
    _fail_unless(
        drag.shape == (axes,) and bool((drag >= 0).all()),
        f"the stored spec's model.drag {drag.tolist()} is not {axes} rates ≥ 0",
    )
    return zero_order_hold(a.Ts, drag)


def zero_order_hold(Ts: float, drag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of ṗ = v, v̇ = a − K_d v, ȧ = u held over Ts, K_d = diag(drag), one axis per entry.

    States p, v, a (one block of ``len(drag)`` each), input the jerk u.  With
    M = [[A_c, B_c], [0, 0]]·Ts, A_c = [[0, I, 0], [0, −K_d, I], [0, 0, 0]] and
    B_c = [0; 0; I], exp(M) = [[A, B], [0, I]] (scipy.linalg.expm).  K_d = 0 gives
    eq. 4.3.  The a-rows are exactly [0, 0, I] and Ts·I: drag acts on v only.
    """
    k = np.asarray(drag, dtype=float)
    axes = k.size
    eye, n = np.eye(axes), 3 * axes
    M = np.zeros((4 * axes, 4 * axes))
    M[:axes, axes : 2 * axes] = eye
    M[axes : 2 * axes, axes : 2 * axes] = -np.diag(k)
    M[axes : 2 * axes, 2 * axes : n] = eye
    M[2 * axes : n, n:] = eye
    E = scipy.linalg.expm(M * Ts)
    return E[:n, :n], E[:n, n:]


def _close(X: np.ndarray, Y: np.ndarray, rtol: float) -> bool:
    return X.shape == Y.shape and bool(
        np.abs(X - Y).max(initial=0.0) <= rtol * max(np.abs(Y).max(initial=0.0), 1.0)
    )


def _model_against_spec(a: Artifacts, n: int) -> None:
    A, B = _spec_matrices(a)
    _fail_unless(_close(a.A, A, MODEL_RTOL), "model/A does not match the stored spec and Ts")
    _fail_unless(_close(a.B, B, MODEL_RTOL), "model/B does not match the stored spec and Ts")
    _fail_unless(
        np.array_equal(a.Q, a.Q.T) and np.linalg.eigvalsh(a.Q).min() >= -1e-12 * np.abs(a.Q).max(),
        "model/Q is not symmetric positive semidefinite",
    )
    _fail_unless(
        np.array_equal(a.R, a.R.T) and np.linalg.eigvalsh(a.R).min() > 0,
        "model/R is not symmetric positive definite",
    )


def _riccati(a: Artifacts) -> None:
    A, B, K, P, Q, R = a.A, a.B, a.K, a.P, a.Q, a.R
    _fail_unless(_close(P, P.T, MODEL_RTOL), "model/P is not symmetric")
    S = R + B.T @ P @ B
    try:
        K_ref = np.linalg.solve(S, B.T @ P @ A)
    except np.linalg.LinAlgError:
        raise ValueError("R + BᵀPB is singular: model/P or model/R is damaged") from None
    _fail_unless(
        _close(K, K_ref, RICCATI_RTOL), "model/K is not the LQR gain (R + BᵀPB)⁻¹BᵀPA of P"
    )
    P_ref = A.T @ P @ A - A.T @ P @ B @ K_ref + Q
    _fail_unless(
        _close(P, P_ref, RICCATI_RTOL), "model/P does not solve the discrete Riccati equation"
    )
    _fail_unless(_close(a.A_cl, A - B @ K, MODEL_RTOL), "model/A_cl differs from A − B K")
    rho = float(np.abs(np.linalg.eigvals(a.A_cl)).max())
    _fail_unless(rho < 1.0, f"the LQR closed loop is not stable (ρ(A_cl) = {rho:.6g})")


def _problems(a: Artifacts, n: int, m: int) -> None:
    J = a.N * a.n_horizons
    if a.mode == "thesis":
        expected, role = list(range(0, J - a.N + 1)), "terminal_index"
    else:
        expected, role = list(range(1, J + 1)), "state_index"
    got = [p.index for p in a.problems]
    _fail_unless(got == expected, f"problem indices {got}, the {a.mode} family is {expected}")
    for p in a.problems:
        where = f"problem {p.index}"
        n_full = p.lift_0.size if p.lift_0 is not None else p.n_variables
        _fail_unless(p.role == role, f"{where} has role {p.role!r}, expected {role!r}")
        _fail_unless((p.n_x, p.n_u) == (n, m), f"{where} has n_x={p.n_x}, n_u={p.n_u}")
        for name, length in (("u_slice", a.N * m), ("x_slice", (a.N + 1) * n)):
            lo, hi = getattr(p, name)
            _fail_unless(
                _is_int(lo) and _is_int(hi) and hi - lo == length and hi <= n_full,
                f"{where}: {name} ({lo}, {hi}) is not a range of {length} variables of z",
            )
        (u0, u1), (x0, x1) = p.u_slice, p.x_slice
        _fail_unless(u1 <= x0 or x1 <= u0, f"{where}: u_slice and x_slice overlap")
        _first_step_rows(p, a.A, a.B, where)


def _first_step_rows(p: ConicProblem, A: np.ndarray, B: np.ndarray, where: str) -> None:
    """The zero-cone rows imply x(0) = x̂ and x(1) = A x(0) + B u(0) on the sliced variables.

    With z = L y + L_x x̂ + l₀ the compiled layout (L = I, L_x = 0, l₀ = 0 unless
    the problem is compact) and D z − D_x x̂ = 0 the two statements (D selects
    x(0) and x(1) − A x(0) − B u(0) through the slices), the target rows are
    T = [D L, D L_x − D_x, D l₀] over (y, x̂, 1).  They follow from the equality
    rows A_eq y − B_x x̂ − b₀ = 0 iff T = Λᵀ[A_eq, −B_x, −b₀] for some Λ; only
    rows whose y-support lies in T's are needed, and the least-squares residual
    must vanish up to :data:`ROW_RTOL`.
    """
    n, m = p.n_x, p.n_u
    x0, u0 = p.x_slice[0], p.u_slice[0]
    n_full = p.lift_0.size if p.lift is not None else p.n_variables
    Dz = np.zeros((2 * n, n_full))
    Dx = np.zeros((2 * n, n))
    Dz[:n, x0 : x0 + n] = np.eye(n)
    Dx[:n] = np.eye(n)
    Dz[n:, x0 : x0 + n] = -A
    Dz[n:, x0 + n : x0 + 2 * n] = np.eye(n)
    Dz[n:, u0 : u0 + m] = -B
    if p.lift is None:
        Ty, Tx, T0 = Dz, -Dx, np.zeros(2 * n)
    else:
        Ty = np.asarray((p.lift.T @ Dz.T).T)
        Tx = Dz @ p.lift_x - Dx
        T0 = Dz @ p.lift_0
    scale = max(1.0, float(np.abs(Dz).max()))
    cols = np.flatnonzero((np.abs(Ty) > 1e-14 * scale).any(axis=0))
    rows = ConeRows.of(p.cones).zero
    Aeq = p.A.tocsr()[rows]
    inside = np.zeros(p.n_variables, dtype=bool)
    inside[cols] = True
    outside = np.diff(Aeq[:, np.flatnonzero(~inside)].tocsr().indptr)
    keep = rows[(outside == 0) & (np.diff(Aeq.indptr) > 0)]
    T = np.hstack([Ty[:, cols], Tx, T0[:, None]])
    if keep.size:
        W = np.hstack([p.A.tocsr()[keep][:, cols].toarray(), -p.Bx[keep], -p.b0[keep, None]])
        Lam = np.linalg.lstsq(W.T, T.T, rcond=None)[0]
        residual = float(np.abs(W.T @ Lam - T.T).max())
    else:
        residual = float(np.abs(T).max())
    _fail_unless(
        residual <= ROW_RTOL * scale,
        f"{where}: the equality rows do not give x(0) = x̂ and x(1) = A x(0) + B u(0) on "
        f"u_slice and x_slice (residual {residual:.1e})",
    )


def _certificate(a: Artifacts) -> None:
    cert, handover = a.design.certificate, a.design.handover
    for c in cert.claims:
        _fail_unless(
            isinstance(c.margin, float) and not np.isnan(c.margin),
            f"certificate claim {c.name} has margin {c.margin!r}",
        )
        _fail_unless(
            not c.passed or c.margin >= 0,
            f"certificate claim {c.name} passed with a negative margin {c.margin:+.3e}",
        )
    failed = [c.name for c in cert.claims if not c.passed]
    _fail_unless(
        not handover.lqr_allowed or not any(f.startswith("terminal.") for f in failed),
        f"the LQR handover is allowed although {', '.join(failed)} failed",
    )
    _fail_unless(
        a.mode != "robust" or not failed,
        f"robust build with failed certificate claims ({', '.join(failed)}); "
        "the build never writes such a file",
    )
    _fail_unless(cert.mode == a.mode, f"certificate mode {cert.mode!r} differs from {a.mode!r}")
