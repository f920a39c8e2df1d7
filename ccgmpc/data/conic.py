"""Parametric conic problems in solver form, shared by the compiler and the runtime.

One MPC problem (thesis eq. 4.22, or its robust counterpart) with the measured
state x as its only parameter, canonicalised to Clarabel's standard form

    min ½ zᵀ P z + qᵀ z   s.t.   A z + s = b(x),   s ∈ K,   b(x) = b₀ + B_x x,

where K is a product of zero, non-negative and second-order cones listed in
order as ``(kind, dim)`` with kind in ``{"zero", "nonneg", "soc"}``.  Slices
locate u(0), the input sequence and the predicted states inside z.  Only numpy
and scipy are needed to hold it (and Clarabel to solve it); the compiler fills
it, the runtime solves it.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any, Literal

import clarabel
import numpy as np
import scipy.sparse as sp

from ccgmpc.sets.solver import clarabel_settings as clarabel_settings

ConeName = Literal["zero", "nonneg", "soc"]
CONE_NAMES: tuple[ConeName, ...] = ("zero", "nonneg", "soc")
ProblemRole = Literal["state_index", "terminal_index"]
"""What ``ConicProblem.index`` means: the state index m of x̂ ∈ S_m (robust mode) or
the terminal-set index j of x(N) ∈ X_j (thesis mode)."""
ROLES: tuple[ProblemRole, ...] = ("state_index", "terminal_index")


@dataclass(frozen=True, eq=False)
class ConicProblem:
    """The conic data of one parametric MPC problem (see module docstring).

    ``index`` is the sequence index this problem serves (its meaning is given by
    ``role``: the terminal-set index j in thesis mode, the state index m in
    robust mode).  ``u_slice`` covers u(0..N−1) stacked, ``x_slice`` covers
    x(0..N) stacked; u(0) is the first ``n_u`` entries of ``u_slice``.

    A compact problem (:mod:`ccgmpc.offline.compact`) solves for a smaller vector
    y; then ``lift``, ``lift_x`` and ``lift_0`` map it back to the original
    layout, z = lift·y + lift_x·x + lift_0, and the slices refer to that z.
    They are ``None`` for a problem in its compiled layout (z = y).
    """

    index: int
    role: ProblemRole
    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    b0: np.ndarray
    Bx: np.ndarray
    cones: tuple[tuple[ConeName, int], ...]
    u_slice: tuple[int, int]
    x_slice: tuple[int, int]
    n_u: int
    n_x: int
    lift: sp.csc_matrix | None = None
    lift_x: np.ndarray | None = None
    lift_0: np.ndarray | None = None

    def __post_init__(self) -> None:
        """Check every invariant the runtime's solvers rely on (:func:`_check`): this
        constructor is the one place a problem enters the runtime."""
        object.__setattr__(self, "cones", _check_cones(self.cones))
        _check(self)

    def __reduce__(self) -> tuple[Any, tuple[dict[str, Any]]]:
        """Pickles and copies are rebuilt through the constructor, so they pass its checks."""
        return _rebuild, ({f.name: getattr(self, f.name) for f in fields(self)},)

    def symmetric_P(self) -> np.ndarray:
        """The dense symmetric P the stored one stands for, triu(P) + triu(P, 1)ᵀ (the
        constructor admits its upper triangle alone, or the whole symmetric matrix)."""
        return _symmetric(self.P)

    @property
    def n_variables(self) -> int:
        return self.q.size

    @property
    def n_rows(self) -> int:
        return self.b0.size

    def b(self, x: np.ndarray) -> np.ndarray:
        """b(x) = b₀ + B_x x."""
        return self.b0 + self.Bx @ x

    @property
    def is_compact(self) -> bool:
        """True when the solution vector must be lifted to the compiled layout."""
        return self.lift is not None

    def full(self, z: np.ndarray, x: np.ndarray | None = None) -> np.ndarray:
        """The solution in the compiled layout: z itself, or lift·z + lift_x·x + lift_0.

        x is the measured state; it is needed only to recover x(0) of a compact
        problem (the inputs never depend on it, so ``None`` reads as 0 there).
        """
        if self.lift is None:
            return np.asarray(z)
        out = self.lift @ z + self.lift_0  # type: ignore[operator]
        return out if x is None else out + self.lift_x @ x  # type: ignore[operator]

    @functools.cached_property
    def _readout(self) -> _Readout | None:
        """The rows of the lift that hold u(0..N−1) and x(0..N), dense, built on first use
        (compact problems only): a scipy row slice per call costs tens of microseconds,
        these products about one."""
        return None if self.lift is None else _Readout.of(self)

    def first_input(self, z: np.ndarray) -> np.ndarray:
        """u(0) from a solution vector z."""
        r = self._readout
        if r is None:
            return z[self.u_slice[0] : self.u_slice[0] + self.n_u]
        return r.inputs[: self.n_u] @ z + r.inputs_0[: self.n_u]

    def inputs(self, z: np.ndarray) -> np.ndarray:
        """u(0..N−1) as an (N, n_u) array."""
        r = self._readout
        out = np.asarray(z)[slice(*self.u_slice)] if r is None else r.inputs @ z + r.inputs_0
        return out.reshape(-1, self.n_u)

    def states(self, z: np.ndarray, x: np.ndarray | None = None) -> np.ndarray:
        """x(0..N) as an (N+1, n_x) array.

        A compact problem has substituted x(0) = x; without the measured x its
        row 0 is NaN (rows 1..N never depend on it).
        """
        r = self._readout
        if r is None:
            return np.asarray(z)[slice(*self.x_slice)].reshape(-1, self.n_x)
        out = r.states @ z + r.states_0
        if x is not None:
            out += r.states_x @ x
        out = out.reshape(-1, self.n_x)
        if x is None:
            out[0] = np.nan
        return out


C_INT_MAX = 2**31 - 1
"""The compiled solvers index rows, variables and non-zeros with C ints."""
PSD_RTOL = 1e-10
"""Smallest eigenvalue of the symmetric P admitted, relative to max(1, its largest)."""


def _is_int(value: Any, low: int) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool) and value >= low


def _check_cones(cones: Any) -> tuple[tuple[ConeName, int], ...]:
    """The cone list as ``(kind, dim)`` tuples of a known kind and an int dim ≥ 1 (a block of
    size 0 has no head row: the compiled solvers would read past the data)."""
    try:
        pairs = [(kind, dim) for kind, dim in cones]
    except (TypeError, ValueError):
        raise ValueError("cones must be a sequence of (kind, dim) pairs") from None
    for kind, dim in pairs:
        if kind not in CONE_NAMES:
            raise ValueError(f"cone kinds must be in {CONE_NAMES}, got {kind!r}")
        if not _is_int(dim, 1):
            raise ValueError(f"every cone has dimension >= 1, got ({kind!r}, {dim!r})")
    return tuple((kind, int(dim)) for kind, dim in pairs)


def _finite(name: str, values: Any) -> None:
    data = values.data if sp.issparse(values) else values
    if not np.isfinite(np.asarray(data, dtype=float)).all():
        raise ValueError(f"{name} has non-finite entries")


def _check(p: ConicProblem) -> None:
    """Shapes, sizes within C ints, finite data, P symmetric positive semidefinite (stored
    as its upper triangle, or whole), cone rows = rows of A, role, n_u, n_x and the slices
    inside z; ValueError (one line) on the first failure."""
    for name in ("P", "A"):
        if not sp.issparse(getattr(p, name)):
            raise ValueError(f"{name} must be a scipy sparse matrix")
    for name, ndim in (("q", 1), ("b0", 1), ("Bx", 2)):
        value = getattr(p, name)
        if not isinstance(value, np.ndarray) or value.ndim != ndim:
            raise ValueError(f"{name} must be a {ndim}-dimensional numpy array")
    if not (_is_int(p.index, 0) and _is_int(p.n_u, 1) and _is_int(p.n_x, 1)):
        raise ValueError(f"index, n_u, n_x must be integers (>= 0, 1, 1): {p.index, p.n_u, p.n_x}")
    if p.role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {p.role!r}")
    n_z, m = p.q.size, p.b0.size
    if max(n_z, m, p.P.nnz, p.A.nnz) > C_INT_MAX or n_z < 1:
        raise ValueError(f"{n_z} variables, {m} rows: not a size the solvers index")
    if p.P.shape != (n_z, n_z):
        raise ValueError(f"P must be {n_z}×{n_z}, got {p.P.shape}")
    if p.A.shape != (m, n_z):
        raise ValueError(f"A must be {m}×{n_z}, got {p.A.shape}")
    if p.Bx.shape != (m, p.n_x):
        raise ValueError(f"Bx must be {m}×{p.n_x}, got {p.Bx.shape}")
    if sum(d for _, d in p.cones) != m:
        raise ValueError(f"the cone dimensions sum to {sum(d for _, d in p.cones)}, not {m} rows")
    for name in ("P", "q", "A", "b0", "Bx"):
        _finite(name, getattr(p, name))
    _check_psd(p.P)
    n_full = _check_lift(p)
    for name, width in (("u_slice", p.n_u), ("x_slice", p.n_x)):
        lo, hi = getattr(p, name)
        if not (_is_int(lo, 0) and _is_int(hi, lo) and hi <= n_full and (hi - lo) % width == 0):
            raise ValueError(f"{name} ({lo}, {hi}) is not a range of whole vectors inside z")


def _check_psd(P: sp.spmatrix) -> None:
    """P's lower triangle is zero or mirrors the upper one (the solvers read
    triu(P) + triu(P, 1)ᵀ), and that matrix is positive semidefinite to ``PSD_RTOL``."""
    lower = sp.tril(P, -1)
    if lower.nnz and abs(lower - sp.triu(P, 1).T).max() > 0.0:
        raise ValueError("P must be stored as its upper triangle or be symmetric")
    S = _symmetric(P)
    eig = np.linalg.eigvalsh(S) if S.size else np.zeros(1)
    if eig.min() < -PSD_RTOL * max(1.0, float(np.abs(eig).max())):
        raise ValueError(f"P is not positive semidefinite (eigenvalue {eig.min():.3e})")


def _rebuild(kwargs: dict[str, Any]) -> ConicProblem:
    return ConicProblem(**kwargs)


def _symmetric(P: sp.spmatrix) -> np.ndarray:
    U = sp.triu(P).toarray()
    return U + np.triu(U, 1).T


def _check_lift(p: ConicProblem) -> int:
    """The length of z in the compiled layout, after checking the lift's shapes."""
    lifts = (p.lift, p.lift_x, p.lift_0)
    if all(v is None for v in lifts):
        return p.q.size
    if any(v is None for v in lifts):
        raise ValueError("lift, lift_x and lift_0 must be given together")
    n_full = np.asarray(p.lift_0).size
    if p.lift.shape != (n_full, p.q.size) or np.shape(p.lift_x) != (n_full, p.n_x):  # type: ignore[union-attr]
        raise ValueError(f"lift must be {n_full}×{p.q.size} and lift_x {n_full}×{p.n_x}")
    for name, value in zip(("lift", "lift_x", "lift_0"), lifts, strict=True):
        _finite(name, value)
    return n_full


@dataclass(frozen=True, eq=False)
class _Readout:
    """u(0..N−1) = inputs·y + inputs_0 and x(0..N) = states·y + states_x·x + states_0 for a
    compact problem's solution y (the rows of z = lift·y + lift_x·x + lift_0)."""

    inputs: np.ndarray
    inputs_0: np.ndarray
    states: np.ndarray
    states_x: np.ndarray
    states_0: np.ndarray

    @classmethod
    def of(cls, p: ConicProblem) -> _Readout:
        lift = p.lift.toarray()  # type: ignore[union-attr]
        u, x = slice(*p.u_slice), slice(*p.x_slice)
        parts = (lift[u], p.lift_0[u], lift[x], p.lift_x[x], p.lift_0[x])  # type: ignore[index]
        return cls(*(np.ascontiguousarray(a, dtype=float) for a in parts))


def clarabel_cones(cones: Sequence[tuple[ConeName, int]]) -> list[Any]:
    """Clarabel cone objects for a ``(kind, dim)`` list."""
    make = {
        "zero": clarabel.ZeroConeT,
        "nonneg": clarabel.NonnegativeConeT,
        "soc": clarabel.SecondOrderConeT,
    }
    return [make[kind](dim) for kind, dim in cones]


@dataclass(frozen=True, eq=False)
class ConeRows:
    """Where each cone of a ``(kind, dim)`` list sits among the rows of A z + s = b.

    ``kinds`` is the kind of every row; ``zero`` and ``nonneg`` are the rows of those
    cones; ``soc_heads`` the first row of every second-order block, ``soc_dims`` its
    size, ``soc_tails`` the other rows of all blocks concatenated and ``soc_blocks`` the
    block of each of them (a block of size 1 has no tail: :meth:`tail_sums`).
    """

    kinds: np.ndarray
    zero: np.ndarray
    nonneg: np.ndarray
    soc_heads: np.ndarray
    soc_dims: np.ndarray
    soc_tails: np.ndarray
    soc_blocks: np.ndarray

    @classmethod
    def of(cls, cones: Sequence[tuple[ConeName, int]]) -> ConeRows:
        kinds = np.repeat([k for k, _ in cones], [d for _, d in cones])
        starts = np.cumsum([0] + [d for _, d in cones])[:-1]
        soc = [(int(st), d) for (k, d), st in zip(cones, starts, strict=True) if k == "soc"]
        tails = [np.arange(st + 1, st + d) for st, d in soc]
        return cls(
            kinds=kinds,
            zero=np.flatnonzero(kinds == "zero"),
            nonneg=np.flatnonzero(kinds == "nonneg"),
            soc_heads=np.array([st for st, _ in soc], dtype=int),
            soc_dims=np.array([d for _, d in soc], dtype=int),
            soc_tails=np.concatenate(tails).astype(int) if tails else np.zeros(0, dtype=int),
            soc_blocks=np.repeat(np.arange(len(soc)), [d - 1 for _, d in soc]).astype(int),
        )

    def tail_sums(self, values: np.ndarray) -> np.ndarray:
        """Per second-order block, the sum of ``values`` (one per row of ``soc_tails``) over
        its tail; 0 for a block of size 1."""
        return np.bincount(self.soc_blocks, weights=values, minlength=self.soc_heads.size)

    def gaps(self, v: np.ndarray) -> np.ndarray:
        """v₀ − ‖v₁:‖ for every second-order block (≥ 0 inside the cone)."""
        return v[self.soc_heads] - np.sqrt(self.tail_sums(v[self.soc_tails] ** 2))

    def violation(self, s: np.ndarray) -> float:
        """How far s is outside K: max(|s_zero|, −s_nonneg, −gap of each SOC block), ≥ 0."""
        v = float(np.abs(s[self.zero]).max(initial=0.0))
        v = max(v, float((-s[self.nonneg]).max(initial=0.0)))
        if self.soc_heads.size:
            v = max(v, float(-self.gaps(s).min()))
        return v
