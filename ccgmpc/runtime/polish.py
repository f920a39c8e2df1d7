"""Exact answers: an active-set polish of the interior-point solution and a KKT check.

For one problem in Clarabel form (:mod:`ccgmpc.data.conic`)

    min ½ zᵀ P z + qᵀ z   s.t.   A z + s = b,   s ∈ K = {0}ᵐᵉ × ℝ₊ᵐⁿ × SOC × …,

a point (z, y) is optimal iff the KKT conditions hold: s = b − A z ∈ K
(primal feasibility), y ∈ K* = ℝᵐᵉ × ℝ₊ᵐⁿ × SOC × … (dual feasibility),
sᵀy = 0 cone by cone (complementarity) and P z + q + Aᵀ y = 0 (stationarity).

**Polish.**  From the interior-point pair (z, y) the active set is read off by
comparing slacks with duals (a row is active when its dual exceeds its slack; without
duals, when its slack is below ``ACTIVE_TOL``): a non-negative row with s_i ≈ 0 is an equality;
a second-order block with s ≈ 0 is pinned at the apex (all its rows are
equalities, its dual free inside K*); a block with s₀ ≈ ‖s₁‖ is on the
boundary, where complementarity forces y = α J s with J = diag(1, −I), α ≥ 0,
and the block contributes φ(z) = ½ sᵀJ s = 0.  Newton's method then solves

    Nᵀ (P z + q + A_Nᵀ y_N + A_0ᵀ y_0 + Σ_K α_K A_Kᵀ J s_K) = 0,
    s_N = 0,  s_0 = 0,  ½ s_Kᵀ J s_K = 0,

over z = z_p + N w, where the columns of N span the null space of the
equality rows A_E (precomputed, orthonormal) and z_p = A_E⁺ b_E, so A_E z = b_E
holds exactly at every iterate.  The Hessian of the Lagrangian is
P − Σ α_K A_Kᵀ J A_K.  The equality duals are y_E = −(A_Eᵀ)⁺ (P z + q + …)
afterwards.  Everything that does not depend on the active set (A N, Nᵀ P N,
A_E⁺, (A_Eᵀ)⁺) is factored once per problem; a tick solves small dense systems
of a few dozen unknowns (numpy: LAPACK at every step; C: a factorisation, then chord
steps while the residual falls 10× per step, refactored otherwise, giving up after eight
factorisations or when the residual grows 10⁶-fold; the factorisation is block Cholesky
with the Schur complement of the multiplier block where every pivot shows the w block
clearly positive definite, LU with partial pivoting elsewhere).  After each round,
rows with a negative multiplier (beyond the check's tolerance) leave and violated rows join
(``ACTIVE_SET_ROUNDS``).

**Check.**  The polished pair counts as *certified* only if every KKT residual
is within its tolerance (:class:`KKTTolerances`).  Otherwise the polish
reports failure and the caller keeps the interior-point answer.

**Engines.**  The same algorithm runs in compiled C (``polish.c``, built by pip
as the optional extension ``ccgmpc.runtime._polish`` and called through ctypes,
tens of microseconds per polish) or in numpy (about ten times slower); ``"auto"``
takes C when the extension is present.  The C engine needs the duals y, so a
call without them uses numpy.
"""

from __future__ import annotations

import ctypes
import threading
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse as sp

from ccgmpc.data.conic import ConeRows, ConicProblem
from ccgmpc.runtime.elimination import reduction
from ccgmpc.runtime.native import CompiledProblem, Pinned, load_extension

ACTIVE_TOL = 1e-5
"""Slack below which a row or a cone counts as active when no duals are given, and the
largest violation that an active-set round lets pass."""
NEWTON_STEPS = 12
STEP_TOL = 1e-13
RESIDUAL_TOL = 1e-12
REG = 1e-9
"""Regularisation δ added to the w block of the Newton matrix.  The generator variables of
the stage sets carry no cost and are often not pinned by the active constraints, so the
unregularised matrix is singular there; with δ the matrix [[H + δI, Cᵀ], [−C, εI]] is
nonsingular, a Newton step becomes a step of iterative refinement, and the iteration
still ends at a point of the active-set KKT system (the KKT check, not the iteration,
certifies it)."""
REG_MULTIPLIER = 1e-14
"""Regularisation ε of the multiplier block (ε = δ stalled the polish on boundary states).
Newton's constraint correction runs through the Schur complement C H̃⁻¹ Cᵀ, where
H̃ = H − Σ α_K A_KᵀJ A_K + δI carries the cone multipliers α_K.  Near the boundary of S_m
the duals grow like depth^(−1/2) (|y| ~ 10³ at depth 10⁻⁹ in the default build) and the
Schur complement falls to ~10⁻¹⁴, far below δ = 10⁻⁹: the step then only moved α, the cone
equations ½ sᵀJs stayed at ~10⁻¹¹, and sᵀy = 2αφ ≈ 5·10⁻⁸ failed the KKT check
(docs/performance.md, "Boundary states")."""
ACTIVE_SET_ROUNDS = 5
"""Active-set corrections: rows whose multiplier is negative beyond the KKT check's dual
tolerance leave, rows violated by more than half its primal tolerance (at most
``ACTIVE_TOL``) join.  A multiplier of −1e-12 is zero to the check: dropping such weakly
active cones (10 of 12 on a state of S_10) and adding them back one round at a time did
not converge within the rounds."""


@dataclass(frozen=True)
class KKTTolerances:
    """Absolute tolerances of the KKT check, each scaled by max(1, ‖data‖∞).

    ``primal`` on the cone violation of s = b − A z (scaled by ‖b‖∞),
    ``dual`` on the cone violation of y, ``complementarity`` on |sᵀy| per cone
    and ``stationarity`` on ‖P z + q + Aᵀy‖∞ (scaled by ‖q‖∞).
    """

    primal: float = 1e-9
    dual: float = 1e-9
    complementarity: float = 1e-9
    stationarity: float = 1e-9


@dataclass(frozen=True, eq=False)
class KKTReport:
    """Residuals of the KKT conditions at (z, y) and whether all are within tolerance."""

    primal: float
    dual: float
    complementarity: float
    stationarity: float
    certified: bool


@dataclass(frozen=True, eq=False)
class PolishResult:
    """The polished (z, y), its KKT report, and ``certified`` = the report passed."""

    z: np.ndarray
    y: np.ndarray
    kkt: KKTReport | None
    certified: bool
    reason: str


Engine = Literal["auto", "c", "numpy"]


class Polisher:
    """Active-set polish and KKT check for one problem (module docstring).

    ``engine`` is ``"c"``, ``"numpy"`` or ``"auto"`` (C when the compiled extension
    loads); ``"c"`` without it raises ValueError with the reason.  The attribute
    ``engine`` says which one runs.  Safe to call from several threads: the C engine
    keeps one workspace per thread.
    """

    def __init__(
        self,
        problem: ConicProblem,
        tolerances: KKTTolerances | None = None,
        engine: Engine = "auto",
    ) -> None:
        self._tol = tolerances or KKTTolerances()
        self._P = problem.symmetric_P()
        self._q = np.asarray(problem.q, dtype=float)
        self._A = problem.A.toarray()
        self._rows = rows = ConeRows.of(problem.cones)
        self._eq, self._nn = rows.zero, rows.nonneg
        self._soc_start, self._soc_dim = rows.soc_heads, rows.soc_dims
        self._tails = rows.soc_tails
        pairs = zip(self._soc_start, self._soc_dim, strict=True)
        self._cone_rows = [np.arange(st, st + d) for st, d in pairs]
        self._reduction = red = reduction(problem)
        self._N, self._AE_pinv = red.N, red.AE_pinv
        self._AEt_pinv = self._AE_pinv.T.copy()
        self._AN = self._A @ self._N
        self._NPN = self._N.T @ self._P @ self._N
        self._Nt = np.ascontiguousarray(self._N.T)
        self._compiled: _CompiledPolish | None = None
        if engine != "numpy":
            lib, why = compiled_library()
            if lib is not None:
                self._compiled = _CompiledPolish(lib, self)
            elif engine == "c":
                raise ValueError(f"the compiled polish is not available: {why}")

    @property
    def tol(self) -> KKTTolerances:
        """The tolerances of the KKT check (fixed at construction: the C engine holds them)."""
        return self._tol

    @property
    def engine(self) -> Literal["c", "numpy"]:
        """The engine that runs: ``"c"`` or ``"numpy"``."""
        return "numpy" if self._compiled is None else "c"

    @property
    def compiled(self) -> CompiledProblem | None:
        """The problem exactly as polish.c reads it, and its workspace sizes (``dwork``
        doubles, ``iwork`` ints); None for the numpy engine.  What ``ccgmpc export --c``
        writes out."""
        return None if self._compiled is None else self._compiled.description()

    # ------------------------------------------------------------------ check
    def kkt(self, z: np.ndarray, y: np.ndarray, b: np.ndarray) -> KKTReport:
        """Residuals of the four KKT conditions (module docstring) at (z, y)."""
        s = b - self._A @ z
        primal = self._rows.violation(s)
        dual = float((-y[self._nn]).max(initial=0.0))
        comp = float(np.abs(s[self._nn] * y[self._nn]).max(initial=0.0))
        if self._soc_start.size:
            dual = max(dual, float(-self._rows.gaps(y).min()))
            sy = self._rows.tail_sums(s[self._tails] * y[self._tails])
            comp = max(comp, float(np.abs(s[self._soc_start] * y[self._soc_start] + sy).max()))
        stat = float(np.abs(self._P @ z + self._q + self._A.T @ y).max(initial=0.0))
        t = self.tol
        ok = (
            primal <= t.primal * max(1.0, float(np.abs(b).max(initial=0.0)))
            and dual <= t.dual
            and comp <= t.complementarity
            and stat <= t.stationarity * max(1.0, float(np.abs(self._q).max(initial=0.0)))
        )
        return KKTReport(primal, dual, comp, stat, bool(ok))

    # ------------------------------------------------------------------ polish
    def polish(self, z: np.ndarray, b: np.ndarray, y: np.ndarray | None = None) -> PolishResult:
        """Newton on the active set read from z (and the duals y when given: a row is
        active when its dual exceeds its slack), then the KKT check; never raises."""
        try:
            y0 = None if y is None else np.asarray(y, dtype=float)
            if self._compiled is not None and y0 is not None:
                return self._compiled.polish(np.asarray(z, dtype=float), b, y0)
            return self._polish(np.asarray(z, dtype=float), b, y0)
        except (np.linalg.LinAlgError, ValueError, FloatingPointError, TypeError) as exc:
            return PolishResult(z, np.zeros(b.size), None, False, f"polish failed: {exc}")

    def _polish(self, z: np.ndarray, b: np.ndarray, y0: np.ndarray | None) -> PolishResult:
        red = self._reduction
        zp = red.particular(b)
        w0 = red.apply(z, b)
        s = b - self._A @ red.invert(w0, b)
        apex: list[int] = []
        bound: list[int] = []
        if y0 is None:
            lin = self._nn[s[self._nn] <= ACTIVE_TOL]
        else:
            lin = self._nn[s[self._nn] < y0[self._nn]]
        if self._soc_start.size:
            gap_s = self._rows.gaps(s)
            if y0 is not None:
                at_apex = s[self._soc_start] < self._rows.gaps(y0)
                on_bound = ~at_apex & (y0[self._soc_start] > gap_s)
            else:
                tail = self._rows.tail_sums(s[self._tails] ** 2)
                at_apex = np.sqrt(tail + s[self._soc_start] ** 2) <= ACTIVE_TOL
                on_bound = ~at_apex & (gap_s <= ACTIVE_TOL)
            apex = [int(k) for k in np.flatnonzero(at_apex)]
            bound = [int(k) for k in np.flatnonzero(on_bound)]
        add_tol = min(ACTIVE_TOL, 0.5 * self.tol.primal * max(1.0, float(np.abs(b).max())))
        for _ in range(ACTIVE_SET_ROUNDS):
            z, y = self._newton(w0, zp, b, lin, apex, bound, y0)
            w0 = red.apply(z, b)
            s = b - self._A @ z
            drop_nn = lin[y[lin] < -self.tol.dual]
            drop_k = [k for k in bound if y[self._soc_start[k]] < -self.tol.dual]
            inactive = np.setdiff1d(self._nn, lin)
            add_nn = inactive[s[inactive] < -add_tol]
            violated = np.flatnonzero(self._rows.gaps(s) < -add_tol)
            add_k = [int(k) for k in violated if k not in bound and k not in apex]
            if not (drop_nn.size or drop_k or add_nn.size or add_k):
                break
            lin = np.union1d(np.setdiff1d(lin, drop_nn), add_nn).astype(int)
            bound = sorted(set(bound) - set(drop_k) | set(add_k))
        report = self.kkt(z, y, b)
        reason = "KKT conditions hold" if report.certified else "KKT check failed"
        return PolishResult(z, y, report, report.certified, reason)

    def _newton(
        self,
        w: np.ndarray,
        zp: np.ndarray,
        b: np.ndarray,
        nn_rows: np.ndarray,
        apex: list[int],
        bound: list[int],
        y0: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Newton on the active set (module docstring); returns (z, y) with the full dual."""
        A, N = self._A, self._N
        starts, dims = self._soc_start, self._soc_dim
        rows = self._cone_rows
        lin = np.concatenate([nn_rows, *(rows[k] for k in apex)]).astype(int)
        brows = np.concatenate([np.zeros(0, dtype=int), *(rows[k] for k in bound)]).astype(int)
        bdims = [int(dims[k]) for k in bound]
        seg = np.repeat(np.arange(len(bound)), bdims).astype(int)
        heads = np.cumsum([0, *bdims])[:-1].astype(int)
        sign = np.ones(brows.size)
        tails = np.ones(brows.size, dtype=bool)
        tails[heads] = False
        sign[tails] = -1.0
        n_w, n_l, n_k = w.size, lin.size, len(bound)
        AN_l, AN_k = self._AN[lin], self._AN[brows]
        A_l, A_k, b_l, b_k = A[lin], A[brows], b[lin], b[brows]
        A_lT, A_kT = A_l.T.copy(), A_k.T.copy()
        z = zp + N @ w
        if y0 is None:
            ylin, alpha = np.zeros(n_l), np.zeros(n_k)
        else:
            ylin = y0[lin].copy()
            s_heads = (b - A @ z)[starts[bound]] if n_k else np.zeros(0)
            alpha = y0[starts[bound]] / np.maximum(s_heads, 1e-300) if n_k else np.zeros(0)
        size = n_w + n_l + n_k
        K = np.zeros((size, size))
        F = np.zeros(size)
        for _ in range(NEWTON_STEPS):
            sk = b_k - A_k @ z
            Js = sign * sk
            grad = self._P @ z + self._q + A_lT @ ylin
            if n_k:
                Ck = np.add.reduceat(AN_k * Js[:, None], heads, axis=0)
                grad += A_kT @ (alpha[seg] * Js)
            F[:n_w] = self._Nt @ grad
            F[n_w : n_w + n_l] = b_l - A_l @ z
            if n_k:
                F[n_w + n_l :] = 0.5 * np.add.reduceat(Js * sk, heads)
            if np.abs(F).max() <= RESIDUAL_TOL:
                break
            K[:n_w, :n_w] = self._NPN
            if n_k:
                K[:n_w, :n_w] -= (AN_k.T * (alpha[seg] * sign)) @ AN_k
            K[:n_w, n_w : n_w + n_l] = AN_l.T
            K[n_w : n_w + n_l, :n_w] = -AN_l
            if n_k:
                K[:n_w, n_w + n_l :] = Ck.T
                K[n_w + n_l :, :n_w] = -Ck
            K[np.diag_indices(size)] += np.where(np.arange(size) < n_w, REG, REG_MULTIPLIER)
            step = np.linalg.solve(K, -F)
            w = w + step[:n_w]
            ylin = ylin + step[n_w : n_w + n_l]
            alpha = alpha + step[n_w + n_l :]
            z = zp + N @ w
            if np.abs(step).max() <= STEP_TOL:
                break
        y = np.zeros(b.size)
        y[lin] = ylin
        if n_k:
            y[brows] = alpha[seg] * sign * (b_k - A_k @ z)
        y[self._eq] = -(self._AEt_pinv @ (self._P @ z + self._q + A.T @ y))
        return z, y


# ---------------------------------------------------------------------- the C engine
_POINTERS = (
    *("P_ptr", "P_idx", "P_val", "q", "A_ptr", "A_idx", "A_val"),
    *("N", "AEp", "AEtp", "AN", "NPN", "eq", "nn", "head", "dim"),
)


class _ProblemC(ctypes.Structure):
    """``ccg_polish_problem`` of polish.c (checked against its layout report at load)."""

    _fields_ = [
        *((name, ctypes.c_int) for name in ("n", "m", "n_eq", "n_nn", "n_soc", "n_w")),
        *((name, ctypes.c_void_p) for name in _POINTERS),
        *((name, ctypes.c_double) for name in ("active_tol", "step_tol", "residual_tol", "reg")),
        ("newton_steps", ctypes.c_int),
        ("rounds", ctypes.c_int),
        *((name, ctypes.c_double) for name in ("tol_primal", "tol_dual", "tol_comp", "tol_stat")),
        ("reg_multiplier", ctypes.c_double),
    ]


POLISH_ABI = 2
"""Version of polish.c's entry points that this module calls."""


def compiled_library() -> tuple[ctypes.CDLL | None, str]:
    """The loaded extension ``ccgmpc.runtime._polish`` and a one-line note, or None and
    why not (:func:`~ccgmpc.runtime.native.load_extension`)."""
    lib, note = load_extension(
        "ccgmpc.runtime._polish", "ccg_polish_abi", POLISH_ABI, "ccg_polish_layout", _ProblemC
    )
    if lib is not None:
        lib.ccg_polish_dwork.restype = ctypes.c_size_t
        lib.ccg_polish_iwork.restype = ctypes.c_size_t
        lib.ccg_polish_dwork.argtypes = lib.ccg_polish_iwork.argtypes = [ctypes.c_void_p]
        lib.ccg_polish.restype = ctypes.c_int
        lib.ccg_polish.argtypes = [ctypes.c_void_p] * 9
    return lib, note


class _CompiledPolish:
    """The C engine of one :class:`Polisher`: its precomputed data as C arrays, and one
    workspace per thread."""

    def __init__(self, lib: ctypes.CDLL, pol: Polisher) -> None:
        def f64(a: np.ndarray) -> np.ndarray:
            return np.array(a, dtype=np.float64, order="C").reshape(-1) if a.size else np.zeros(1)

        def i32(a: np.ndarray) -> np.ndarray:
            return np.array(a, dtype=np.int32, order="C") if a.size else np.zeros(1, np.int32)

        n, m = pol._q.size, pol._A.shape[0]
        P, A = sp.csr_matrix(pol._P), sp.csr_matrix(pol._A)
        arrays = {
            "P_ptr": i32(P.indptr), "P_idx": i32(P.indices), "P_val": f64(P.data),
            "q": f64(pol._q),
            "A_ptr": i32(A.indptr), "A_idx": i32(A.indices), "A_val": f64(A.data),
            "N": f64(pol._N), "AEp": f64(pol._AE_pinv), "AEtp": f64(pol._AEt_pinv),
            "AN": f64(pol._AN), "NPN": f64(pol._NPN), "eq": i32(pol._eq), "nn": i32(pol._nn),
            "head": i32(pol._soc_start), "dim": i32(pol._soc_dim),
        }  # fmt: skip
        self._data = data = Pinned.of((arrays[k] for k in _POINTERS), read_only=True)
        t = pol.tol
        self._problem = _ProblemC(
            n, m, pol._eq.size, pol._nn.size, pol._soc_start.size, pol._N.shape[1],
            *data.addresses,
            ACTIVE_TOL, STEP_TOL, RESIDUAL_TOL, REG, NEWTON_STEPS, ACTIVE_SET_ROUNDS,
            t.primal, t.dual, t.complementarity, t.stationarity, REG_MULTIPLIER,
        )  # fmt: skip
        self._lib = lib
        self._address = address = ctypes.addressof(self._problem)
        self._sizes = int(lib.ccg_polish_dwork(address)), int(lib.ccg_polish_iwork(address))
        self._n, self._m = n, m
        self._local = threading.local()

    def description(self) -> CompiledProblem:
        """The problem struct, its pinned data and workspace sizes (:attr:`Polisher.compiled`)."""
        return CompiledProblem.of(self._problem, self._data, self._sizes)

    def _buffers(self) -> Pinned:
        """This thread's workspace and in/out arrays: (dwork, iwork, z0, y0, b, z, y, report)."""
        found = getattr(self._local, "buffers", None)
        if found is None:
            nd, ni = self._sizes
            found = Pinned.of((
                np.zeros(nd), np.zeros(ni, dtype=np.int32), np.zeros(self._n), np.zeros(self._m),
                np.zeros(self._m), np.zeros(self._n), np.zeros(self._m), np.zeros(4),
            ))  # fmt: skip
            self._local.buffers = found
        return found

    def polish(self, z: np.ndarray, b: np.ndarray, y: np.ndarray) -> PolishResult:
        if z.shape != (self._n,) or b.shape != (self._m,) or y.shape != (self._m,):
            raise ValueError("z, b and y do not match the problem's size")
        buffers = self._buffers()
        _, _, z0, y0, bb, z_out, y_out, report = buffers.arrays
        z0[:] = z
        y0[:] = y
        bb[:] = b
        code = self._lib.ccg_polish(self._address, *buffers.addresses)
        if code < 0:
            why = "a singular system or a diverging Newton iteration"
            return PolishResult(z, np.zeros(b.size), None, False, f"polish failed: {why}")
        kkt = KKTReport(*report.tolist(), bool(code == 1))
        reason = "KKT conditions hold" if kkt.certified else "KKT check failed"
        return PolishResult(z_out.copy(), y_out.copy(), kkt, kkt.certified, reason)
