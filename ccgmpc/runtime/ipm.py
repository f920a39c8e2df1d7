"""A dense interior-point solver for the compiled problems, in compiled C (``ipm.c``).

For one problem in Clarabel form (:mod:`ccgmpc.data.conic`)

    min ½ zᵀ P z + qᵀ z   s.t.   A z + s = b,   s ∈ {0}ᵐᵉ × K,   K = ℝ₊ˡ × Q^{d₁} × …,

the equality rows are eliminated once per problem (:mod:`ccgmpc.runtime.elimination`):
z = A_E⁺ b_E + N w.  What remains is the cone program in w

    min ½ wᵀ H w + cᵀ w   s.t.   G w + s = h,   s ∈ K,

with H = NᵀPN, G = A_K N, h = b_K − A_K A_E⁺ b_E and c = Nᵀq + NᵀP A_E⁺ b_E: only h
and c depend on the state, through b.  It is solved by the primal–dual
predictor–corrector method with Nesterov–Todd scaling of Vandenberghe's CVXOPT cone
solvers (coneqp).  At (w, s, z) with s, z ∈ int K the scaling W (W = diag(√(sᵢ/zᵢ))
on ℝ₊ˡ; W = η(2vvᵀ − J) with vᵀJv = 1 on each Q^d) satisfies W z = W⁻¹ s = λ, and
a Newton direction for the complementarity target λ ∘ (W Δz + W⁻¹ Δs) = r_c is

    (H + GᵀW⁻²G) Δw = −r_d − GᵀW⁻¹(W⁻¹ r_p + λ ⧹ r_c),

with r_d = Hw + c + Gᵀz and r_p = Gw + s − h: one dense Cholesky factorisation of
n_w × n_w per iteration, two solves (predictor r_c = −λ∘λ, corrector
r_c = −λ∘λ − Δs_a∘Δz_a + σμe with Mehrotra's σ = (μ_aff/μ)³), and a step of 0.99
of the largest one that stays in K (closed form per cone).  The start is CVXOPT's:
(H + GᵀG) w = −c + Gᵀh, s = h − Gw, z = −s, each shifted into K.

**What it does not do.**  It gives no infeasibility verdict.  It stops with
"solved" when the scaled residuals and the gap are below ``IPM_TOL``, or (the early stop,
with the polish on) below ``EARLY_TOL`` once the active set the polish reads off the
iterate is clear and settled; otherwise when
its dual is a Farkas direction to ``FARKAS`` (a strong hint, not a verdict), after
``MAX_ITER`` iterations, when w grows past ``DIVERGED`` or when a point leaves K
numerically — and it never reports "infeasible".  :meth:`DenseIPM.refine` continues
the last iteration, to ``IPM_TOL`` after an early stop and then to ``REFINE_TOL``, when
the polish asks for it.  That is why the controller
uses it only with Clarabel behind it (:class:`~ccgmpc.runtime.ladder.LadderBackend`):
whenever this solver does not report "solved", Clarabel answers for the index.
Its answer is not trusted either way: the active-set polish makes u(0) exact and the
successor certificate decides acceptance, exactly as for every other backend.

**Why dense.**  After the compact form and the elimination, the problems of a
quadrotor design have n_w ≤ 50 unknowns and ≤ 130 cone rows; a dense factorisation
of that size costs less than a sparse solver's bookkeeping
(``scripts/bench_step.py --backend ipm`` measures it against Clarabel and the
generated solvers in one process).
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable

import numpy as np

from ccgmpc.data.conic import ConeRows, ConicProblem
from ccgmpc.runtime.elimination import reduction
from ccgmpc.runtime.ladder import LadderBackend
from ccgmpc.runtime.native import (
    CompiledProblem,
    Pinned,
    ReadOnlyBuffer,
    load_extension,
    read_only_view,
)
from ccgmpc.runtime.status import SolveStatus

IPM_ABI = 3
"""Version of ipm.c's entry points that this module calls (3: the field ``G`` holds G row
by row, ABI 2's ``Gt`` held Gᵀ)."""
IPM_TOL = 1e-5
"""Stopping tolerance on the primal and dual residuals (each scaled by max(1, ‖h‖∞),
max(1, ‖c‖∞)) and on the gap sᵀz (absolute, or relative to the objective).  The
polish, not this tolerance, makes u(0) exact: it only needs the active set, and where
that is not yet readable :meth:`DenseIPM.refine` continues to ``REFINE_TOL``
(``scripts/sweep_ipm_tol.py`` measures the choice; docs/performance.md)."""
UNPOLISHED_IPM_TOL = 1e-8
"""The stopping tolerance when the controller does not polish (``polish=False``): the
answer is then applied as the solver leaves it, so it stops where Clarabel does by
default."""
EQUALITY_TOL = 1e-9
"""Largest scaled ‖(I − A_E A_E⁺) b_E‖∞ for which rank-deficient equality rows count as
consistent (full-rank rows always are)."""
REFINE_TOL = 1e-11
"""Tolerance of :meth:`DenseIPM.refine`, the continuation run when the polish of the
``IPM_TOL`` answer does not certify: on states barely inside their region the active set
is only readable closer to the optimum (docs/performance.md)."""
MAX_ITER = 60
"""The most iterations of one solve.  The edge of the region S_J takes the most: at depth
1 − 1e-9 up to 29 at ``IPM_TOL`` for J = 12 (configs/phantom4pro.yaml) and up to 45 for
J = 24 (``n_horizons: 6``), against a median of 8 on the sampled states.  Stopping short
hands the index to Clarabel, which then solves the whole problem again: at 30 that cost
the J = 24 edge ticks their time budget (docs/performance.md, "The tick at index J")."""
STEP_FRACTION = 0.99
REG = 1e-11
"""Added to the diagonal of H + GᵀW⁻²G: H is singular on the stage sets' generator
variables, and near the optimum W⁻² spans orders of magnitude."""
DIVERGED = 1e10
"""Bound on ‖w‖∞ past which the iteration is abandoned (an infeasible or unbounded
problem, which Clarabel then classifies)."""

EARLY_TOL = 3e-3
"""The early stop (``DenseIPM(early_tol=EARLY_TOL)``: the controller's dense solver when it
polishes; off by default, so ``ccgmpc export --c`` keeps the plain stop): a fresh solve also
stops once
its scaled residuals and gap are below ``EARLY_TOL`` and the active set the polish reads
off the iterate (a non-negative row is active when its slack is below its dual; a cone is
at the apex when s₀ < z₀ − ‖z₁‖, else on the boundary when z₀ > s₀ − ‖s₁‖) holds every
one of those comparisons by the factor ``SPLIT`` and is the same as at the previous
iterate.  It saves the last iterations where the active set is already readable; where it
is not, the polish fails and :meth:`DenseIPM.refine` continues the same iteration to
``IPM_TOL`` first, then to ``REFINE_TOL`` (docs/performance.md, "The tick at index J")."""
SPLIT = 30.0
"""The margin of the early stop's comparisons (``EARLY_TOL``)."""

IPM_NOTE = "ipm (compiled dense interior point, Clarabel behind it)"
"""The backend note of a controller that solves with this module."""

FARKAS = 1e-5
"""The iteration stops once its dual z is a Farkas direction to this precision: z ∈ K,
hᵀz < 0 and ‖Gᵀz‖∞ ≤ FARKAS·|hᵀz|.  Then 0 ≤ sᵀz = hᵀz − wᵀGᵀz for every feasible
(w, s), so every feasible w has ‖w‖₁ ≥ 1/FARKAS = 10⁵, while the inputs are scaled to
the unit ball and the generator variables have norm ≤ 1.  On an infeasible problem z
grows along such a direction within about ten iterations, so the iteration stops
there instead of at ``MAX_ITER``; the verdict is still Clarabel's."""

_STATUS: dict[int, tuple[SolveStatus, str]] = {
    1: (SolveStatus.SOLVED, "solved"),
    0: (SolveStatus.ITERATION_LIMIT, "iteration limit reached"),
    -1: (SolveStatus.NUMERICAL_ERROR, "numerical error"),
    -2: (SolveStatus.DIVERGED, "iterates diverge (a hint of infeasibility, no verdict)"),
    -3: (SolveStatus.FARKAS_HINT, "stopped at a Farkas direction (a hint, no verdict)"),
}


class _ProblemC(ctypes.Structure):
    """``ccg_ipm_problem`` of ipm.c (checked against its layout report at load)."""

    _fields_ = [
        *((name, ctypes.c_int) for name in ("n", "m", "n_eq", "n_w", "n_k", "n_nn", "n_soc")),
        *((name, ctypes.c_void_p) for name in ("eq", "krow", "dim")),
        *((name, ctypes.c_void_p) for name in ("G", "H", "L0", "c0", "Tc", "Th", "N", "AEp")),
        *((name, ctypes.c_double) for name in ("step_fraction", "reg", "diverged")),
        ("farkas", ctypes.c_double),
        ("max_iter", ctypes.c_int),
        ("early_tol", ctypes.c_double),
        ("split", ctypes.c_double),
    ]


def compiled_library() -> tuple[ctypes.CDLL | None, str]:
    """The loaded extension ``ccgmpc.runtime._ipm`` and a one-line note, or None and why
    not (:func:`~ccgmpc.runtime.native.load_extension`)."""
    lib, note = load_extension(
        "ccgmpc.runtime._ipm", "ccg_ipm_abi", IPM_ABI, "ccg_ipm_layout", _ProblemC
    )
    if lib is not None:
        lib.ccg_ipm_dwork.restype = ctypes.c_size_t
        lib.ccg_ipm_dwork.argtypes = [ctypes.c_void_p]
        lib.ccg_ipm_padded.restype = ctypes.c_int
        lib.ccg_ipm_padded.argtypes = [ctypes.c_int]
        lib.ccg_ipm_padding_is_zero.restype = ctypes.c_int
        lib.ccg_ipm_padding_is_zero.argtypes = [ctypes.c_void_p] * 2
        lib.ccg_ipm_solve.restype = ctypes.c_int
        lib.ccg_ipm_solve.argtypes = [*[ctypes.c_void_p] * 6, ctypes.c_double, ctypes.c_int]
    return lib, note


class DenseIPM:
    """The dense interior-point solver of one problem (module docstring), in the
    ``solve(b)`` protocol of :mod:`ccgmpc.runtime.backends`.

    Raises ValueError when the compiled extension is missing.  ``dual`` holds the
    cone duals of the last solve in Clarabel's row order (zero on the equality rows,
    which the polish recomputes), as a read-only view of the buffer the C code writes
    (rebinding it raises AttributeError).  One object per thread, like every backend.
    """

    dual = ReadOnlyBuffer()
    """The dual y of the last solve in Clarabel's row order (read by the polish)."""

    def __init__(
        self,
        problem: ConicProblem,
        tol: float = IPM_TOL,
        max_iter: int = MAX_ITER,
        early_tol: float = 0.0,
        split: float = SPLIT,
    ) -> None:
        lib = _required_library()
        rows = ConeRows.of(problem.cones)
        P, A = problem.symmetric_P(), problem.A.toarray()
        q = np.asarray(problem.q, dtype=float)
        red = reduction(problem)
        eq, N, AEp = red.eq, red.N, red.AE_pinv
        soc = [np.arange(h, h + d) for h, d in zip(rows.soc_heads, rows.soc_dims, strict=True)]
        krow = np.concatenate([rows.nonneg, *soc]).astype(np.int32)
        G = A[krow] @ N
        H = N.T @ P @ N
        L0 = np.linalg.cholesky(H + G.T @ G + REG * np.eye(H.shape[0]))
        arrays = {
            "eq": eq, "krow": krow, "dim": rows.soc_dims, "G": _padded_rows(lib, G),
            "H": H, "L0": L0, "c0": N.T @ q, "Tc": N.T @ P @ AEp, "Th": A[krow] @ AEp, "N": N,
            "AEp": AEp,
        }  # fmt: skip
        ints = {"eq", "krow", "dim"}
        data = Pinned.of(
            (_c_array(a, np.int32 if k in ints else np.float64) for k, a in arrays.items()),
            read_only=True,
        )
        n, m = q.size, problem.n_rows
        self._problem = _ProblemC(
            n, m, eq.size, N.shape[1], krow.size, rows.nonneg.size, len(soc), *data.addresses,
            STEP_FRACTION, REG, DIVERGED, FARKAS, max_iter,
            early_tol, split,
        )  # fmt: skip
        self._data = data
        self._problem_address = ctypes.addressof(self._problem)
        self._tol = float(tol)
        self._stage = 2
        """Stages of :meth:`refine` done since the last solve (2: none left)."""
        self._eq = eq
        self._residual_map: np.ndarray | None = None
        if q.size - N.shape[1] < eq.size:
            self._residual_map = np.eye(eq.size) - A[eq] @ AEp
        """I − A_E A_E⁺ when A_E lacks full row rank: then b_E may lie outside the range of
        A_E, the elimination would return the least-squares point, and ``solve`` refuses."""
        self._work = np.zeros(int(lib.ccg_ipm_dwork(ctypes.addressof(self._problem))))
        self._b = np.zeros(m)
        self._z = np.zeros(n)
        self._dual = np.zeros(m)
        self._info = np.zeros(4)
        self._lib = lib
        self._buffers = Pinned.of((self._work, self._b, self._z, self._dual, self._info))
        if not self.padding_is_zero():
            raise RuntimeError("ipm.c's zero padding of G' or of the workspace is not zero")

    def padding_is_zero(self) -> bool:
        """Whether the padding of the rows of G and W⁻¹G past column n_w is zero (ipm.c's
        normal-matrix tiles read it whole and discard it; nothing writes there)."""
        return bool(self._lib.ccg_ipm_padding_is_zero(self._address, self._buffers.addresses[0]))

    @property
    def _address(self) -> int:
        return self._problem_address

    @property
    def unknowns(self) -> int:
        """n_w, the unknowns left after the elimination (the Cholesky factor's size)."""
        return int(self._problem.n_w)

    @property
    def residuals(self) -> tuple[float, float, float]:
        """(scaled primal residual, scaled dual residual, gap) at the last iterate."""
        return float(self._info[1]), float(self._info[2]), float(self._info[3])

    @property
    def compiled(self) -> CompiledProblem:
        """The problem exactly as ipm.c reads it, and its workspace size (``dwork``
        doubles); what ``ccgmpc export --c`` writes out."""
        return CompiledProblem.of(self._problem, self._data, (self._work.size,))

    @property
    def residual_map(self) -> np.ndarray | None:
        """I − A_E A_E⁺ (read-only) when the equality rows A_E lack full row rank (``solve``
        refuses a b with ‖(I − A_E A_E⁺) b_E‖∞ > ``EQUALITY_TOL`` scaled), else None."""
        return None if self._residual_map is None else read_only_view(self._residual_map)

    def solve(self, b: np.ndarray) -> tuple[SolveStatus, str, np.ndarray, int]:
        """Solve for b from the start to ``tol``."""
        if b.shape != self._b.shape:
            raise ValueError(f"b must have shape {self._b.shape}, got {b.shape}")
        self._b[:] = b
        self._stage = 0
        if self._residual_map is not None:
            bE = b[self._eq]
            gap = float(np.abs(self._residual_map @ bE).max(initial=0.0))
            if not gap <= EQUALITY_TOL * max(1.0, float(np.abs(bE).max(initial=0.0))):
                words = "inconsistent equality rows"
                return SolveStatus.NOT_SOLVED, words, np.zeros(self._z.size), 0
        return self._run(self._tol, resume=False)

    def refine(self) -> tuple[np.ndarray, int] | None:
        """Continue the last solve from where it stopped, one stage per call: first to
        ``tol`` (no further iteration unless the solve stopped early at ``EARLY_TOL``: the
        iterate a solve without the early stop ends at), then to ``REFINE_TOL``; returns
        the last iterate z (whatever the status: the polish's KKT check judges it, not this
        solver) and the further iterations, None once both stages are done.  ``dual`` is
        updated."""
        if self._stage >= 2:
            return None
        self._stage += 1
        _, _, z, its = self._run(self._tol if self._stage == 1 else REFINE_TOL, resume=True)
        return z, its

    def _run(self, tol: float, resume: bool) -> tuple[SolveStatus, str, np.ndarray, int]:
        addresses = self._buffers.addresses
        code = int(self._lib.ccg_ipm_solve(self._problem_address, *addresses, tol, int(resume)))
        found = _STATUS.get(code)
        status, words = found or (SolveStatus.NOT_SOLVED, f"unknown status {code}")
        if status.usable and not np.isfinite(self._z).all():
            status, words = SolveStatus.NUMERICAL_ERROR, "non-finite solution"
        return status, words, self._z.copy(), int(self._info[0])


def _required_library() -> ctypes.CDLL:
    """The extension, or ValueError naming why it is not available."""
    lib, why = compiled_library()
    if lib is None:
        raise ValueError(f"the dense interior-point solver is not available: {why}")
    return lib


def _padded_rows(lib: ctypes.CDLL, G: np.ndarray) -> np.ndarray:
    """G in the layout of ipm.c: row by row, each row padded with zeros to
    ``ccg_ipm_padded(n_w)`` entries."""
    padded = np.zeros((G.shape[0], int(lib.ccg_ipm_padded(G.shape[1]))))
    padded[:, : G.shape[1]] = G
    return padded


def _c_array(a: np.ndarray, dtype: type) -> np.ndarray:
    """a as a fresh C-contiguous array of dtype (a one-element zero array when empty: C
    gets a valid address it never reads)."""
    return np.array(a, dtype=dtype, order="C") if a.size else np.zeros(1, dtype)


def dense_ipm_factory(
    fallback: Callable[[ConicProblem], object], tol: float = IPM_TOL, early_tol: float = 0.0
) -> Callable[[ConicProblem], object]:
    """A backend factory: per problem the dense solver (stopping at ``tol``, or early at
    ``early_tol``: ``EARLY_TOL``) with ``fallback(problem)`` (Clarabel) behind it, which
    answers whenever the dense solver does not report "solved".  Raises ValueError at once
    when the extension is missing."""
    _required_library()

    def make(problem: ConicProblem) -> LadderBackend:
        dense = DenseIPM(problem, tol=tol, early_tol=early_tol)
        return LadderBackend(dense, fallback(problem), name="ipm")

    return make
