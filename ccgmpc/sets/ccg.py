"""Constrained convex generators (CCGs), thesis Definition 3.2.2.

A CCG is the set

    Z = { G ξ + c : A ξ = b, ξ ∈ C_1 × … × C_p },

where every block C_i is the unit ℓ∞ box (``"linf"``) or the unit ℓ2 ball
(``"l2"``) of its dimension.  With only ℓ∞ blocks, Z is a constrained
zonotope (Definition 3.2.1).

The operations are the closed forms of thesis eq. 3.24 and 4.7; they are exact
and return new frozen objects.  The queries (support function, membership,
emptiness, ...) are small conic programs solved with Clarabel directly; this
module never imports cvxpy, so the online runtime can load sets cheaply.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from ccgmpc.sets import _conic

ConeKind = Literal["linf", "l2"]
Block = tuple[ConeKind, int]
ArrayLike = npt.ArrayLike
KINDS: tuple[ConeKind, ...] = ("linf", "l2")


def _owned(value: ArrayLike) -> np.ndarray:
    """A read-only float64 array holding ``value``.

    Read-only float64 arrays are taken as they are (they are either another
    set's data or a fresh result frozen by an operation, see :func:`_frozen`),
    so chains of operations on sets with 30 000 generators copy nothing twice.
    """
    if isinstance(value, np.ndarray) and value.dtype == np.float64 and not value.flags.writeable:
        return value
    return np.array(value, dtype=float, copy=True)


def _frozen(arr: np.ndarray) -> np.ndarray:
    """Mark a freshly computed array read-only so the constructor adopts it without a copy."""
    arr.setflags(write=False)
    return arr


def _as_matrix(value: ArrayLike, name: str, rows: int | None = None) -> np.ndarray:
    arr = _owned(value)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array, got shape {arr.shape}")
    if rows is not None and arr.shape[0] != rows:
        raise ValueError(f"{name} must have {rows} rows, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite entries")
    arr.setflags(write=False)
    return arr


def _as_vector(value: ArrayLike, name: str, size: int | None = None) -> np.ndarray:
    arr = _owned(value).reshape(-1)
    if size is not None and arr.size != size:
        raise ValueError(f"{name} must have {size} entries, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite entries")
    arr.setflags(write=False)
    return arr


def _merge_columns(H: np.ndarray, keep: int) -> np.ndarray:
    """Merge columns of H in place down to ``keep`` (:meth:`CCG.merge_generators`): the
    mask of the columns left, each merged column h_k + s h_j stored in column k."""
    n = H.shape[1]
    alive = np.ones(n, dtype=bool)
    dots = H.T @ H
    for _ in range(n - keep):
        if keep == 0:
            alive[:] = False
            break
        sq = np.diag(dots).copy()
        small, big = np.minimum.outer(sq, sq), np.maximum.outer(sq, sq)
        with np.errstate(divide="ignore", invalid="ignore"):
            cost = small - np.where(big > 0, dots**2 / big, 0.0)
        cost[~alive] = np.inf
        cost[:, ~alive] = np.inf
        np.fill_diagonal(cost, np.inf)
        a, b = np.unravel_index(int(np.argmin(cost)), cost.shape)
        j, k = (a, b) if sq[a] <= sq[b] else (b, a)
        H[:, k] += np.copysign(1.0, dots[j, k]) * H[:, j]
        alive[j] = False
        dots[:, k] = dots[k, :] = H.T @ H[:, k]
    return alive


def _normalise_cones(cones: Sequence[tuple[str, int]] | None, n_gen: int) -> tuple[Block, ...]:
    """Validate a block list against ξ and merge adjacent ℓ∞ blocks (a box of boxes is a box)."""
    blocks = [("linf", n_gen)] if cones is None else [(str(k), d) for k, d in cones]
    merged: list[Block] = []
    for kind, raw_dim in blocks:
        if isinstance(raw_dim, bool) or int(raw_dim) != raw_dim:
            raise ValueError(f"cone dimension must be an integer, got {raw_dim!r}")
        dim = int(raw_dim)
        if kind not in KINDS:
            raise ValueError(f"cone kind must be one of {KINDS}, got {kind!r}")
        if dim < 0:
            raise ValueError(f"cone dimension must be non-negative, got {dim}")
        if dim == 0:
            continue
        if kind == "linf" and merged and merged[-1][0] == "linf":
            merged[-1] = ("linf", merged[-1][1] + dim)
        else:
            merged.append((kind, dim))  # type: ignore[arg-type]
    total = sum(d for _, d in merged)
    if total != n_gen:
        raise ValueError(f"cones cover {total} generators but G has {n_gen} columns")
    return tuple(merged)


@dataclass(frozen=True, eq=False, repr=False)
class CCG:
    """The set {G ξ + c : A ξ = b, ξ ∈ C_1 × … × C_p} (thesis Def. 3.2.2).

    Parameters
    ----------
    G : (n, n_g) generator matrix.
    c : (n,) centre.
    A, b : (n_c, n_g) and (n_c,) equality constraints on ξ; default none.
    cones : ``(kind, dim)`` blocks covering ξ in order, ``kind`` in
        ``{"linf", "l2"}``; default a single ℓ∞ block.
    """

    G: np.ndarray
    c: np.ndarray
    A: np.ndarray
    b: np.ndarray
    cones: tuple[Block, ...]

    # Make ``ndarray @ Z`` and ``ndarray + Z`` call __rmatmul__ / __radd__ instead
    # of numpy broadcasting over Z as an object scalar.
    __array_ufunc__ = None

    def __init__(
        self,
        G: ArrayLike,
        c: ArrayLike,
        A: ArrayLike | None = None,
        b: ArrayLike | None = None,
        cones: Sequence[tuple[str, int]] | None = None,
    ) -> None:
        G_ = _as_matrix(G, "G")
        n, n_gen = G_.shape
        c_ = _as_vector(c, "c", n)
        if (A is None) != (b is None):
            raise ValueError("A and b must be given together")
        A_ = _as_matrix(np.zeros((0, n_gen)) if A is None else A, "A")
        if A_.shape[1] != n_gen:
            raise ValueError(f"A must have {n_gen} columns (one per generator), got {A_.shape}")
        b_ = _as_vector(np.zeros(0) if b is None else b, "b", A_.shape[0])
        object.__setattr__(self, "G", G_)
        object.__setattr__(self, "c", c_)
        object.__setattr__(self, "A", A_)
        object.__setattr__(self, "b", b_)
        object.__setattr__(self, "cones", _normalise_cones(cones, n_gen))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def box(cls, half_widths: ArrayLike, center: ArrayLike | None = None) -> CCG:
        """The box {x : |x_i − c_i| ≤ h_i}: G = diag(h), one ℓ∞ block (eq. 4.4)."""
        h = _as_vector(half_widths, "half_widths")
        if np.any(h < 0):
            raise ValueError("half_widths must be non-negative")
        c = np.zeros(h.size) if center is None else center
        return cls(np.diag(h), c).reduce()

    @classmethod
    def ball(cls, radius: float, dim: int, center: ArrayLike | None = None) -> CCG:
        """The Euclidean ball {x : ‖x − c‖₂ ≤ r}: G = r I, one ℓ2 block (eq. 4.6, 4.10)."""
        if not np.isfinite(radius) or radius < 0:
            raise ValueError(f"radius must be finite and non-negative, got {radius}")
        c = np.zeros(dim) if center is None else center
        if radius == 0:
            return cls.point(c)
        return cls(radius * np.eye(dim), c, cones=[("l2", dim)])

    @classmethod
    def point(cls, x: ArrayLike) -> CCG:
        """The singleton {x}: no generators."""
        x_ = _as_vector(x, "x")
        return cls(np.zeros((x_.size, 0)), x_, cones=[])

    # ------------------------------------------------------------------ shape
    @property
    def dim(self) -> int:
        """Dimension n of the ambient space."""
        return self.G.shape[0]

    @property
    def n_generators(self) -> int:
        """Number of generators n_g (length of ξ)."""
        return self.G.shape[1]

    @property
    def n_constraints(self) -> int:
        """Number of equality constraints n_c."""
        return self.A.shape[0]

    def blocks(self) -> Iterator[tuple[ConeKind, slice]]:
        """Yield ``(kind, slice of ξ)`` for every cone block in order."""
        start = 0
        for kind, dim in self.cones:
            yield kind, slice(start, start + dim)
            start += dim

    def __repr__(self) -> str:
        blocks = ", ".join(f"{k}:{d}" for k, d in self.cones) or "none"
        return (
            f"CCG(dim={self.dim}, generators={self.n_generators}, "
            f"constraints={self.n_constraints}, blocks=[{blocks}])"
        )

    # ------------------------------------------------------------------ operations
    def affine_map(self, R: ArrayLike, t: ArrayLike | None = None) -> CCG:
        """R Z + t = (R G, R c + t, A, b, C), thesis eq. 3.24a."""
        R_ = _as_matrix(R, "R")
        if R_.shape[1] != self.dim:
            raise ValueError(f"R must have {self.dim} columns, got shape {R_.shape}")
        t_ = np.zeros(R_.shape[0]) if t is None else _as_vector(t, "t", R_.shape[0])
        return CCG(_frozen(R_ @ self.G), R_ @ self.c + t_, self.A, self.b, self.cones)

    def translate(self, t: ArrayLike) -> CCG:
        """Z + t."""
        return CCG(self.G, self.c + _as_vector(t, "t", self.dim), self.A, self.b, self.cones)

    def minkowski_sum(self, other: CCG) -> CCG:
        """Z ⊕ W, thesis eq. 3.24b."""
        if other.dim != self.dim:
            raise ValueError(f"Minkowski sum of sets in R^{self.dim} and R^{other.dim}")
        return CCG(
            _frozen(np.hstack([self.G, other.G])),
            self.c + other.c,
            _blkdiag(self.A, other.A),
            np.concatenate([self.b, other.b]),
            self.cones + other.cones,
        )

    def intersect(self, other: CCG, R: ArrayLike | None = None) -> CCG:
        """Generalised intersection Z ∩_R Y = {z ∈ Z : R z ∈ Y}, thesis eq. 3.24c."""
        R_ = np.eye(self.dim) if R is None else _as_matrix(R, "R")
        if R_.shape != (other.dim, self.dim):
            raise ValueError(f"R must have shape {(other.dim, self.dim)}, got {R_.shape}")
        A = _frozen(
            np.block(
                [
                    [self.A, np.zeros((self.n_constraints, other.n_generators))],
                    [np.zeros((other.n_constraints, self.n_generators)), other.A],
                    [R_ @ self.G, -other.G],
                ]
            )
        )
        b = np.concatenate([self.b, other.b, other.c - R_ @ self.c])
        G = _frozen(np.hstack([self.G, np.zeros((self.dim, other.n_generators))]))
        return CCG(G, self.c, A, b, self.cones + other.cones)

    def cartesian(self, other: CCG) -> CCG:
        """Cartesian product Z × W, thesis eq. 4.7."""
        return CCG(
            _blkdiag(self.G, other.G),
            np.concatenate([self.c, other.c]),
            _blkdiag(self.A, other.A),
            np.concatenate([self.b, other.b]),
            self.cones + other.cones,
        )

    def project(self, dims: Sequence[int]) -> CCG:
        """Exact projection onto the coordinates ``dims``: (G[dims], c[dims], A, b, C)."""
        idx = np.asarray(dims, dtype=int).reshape(-1)
        if idx.size == 0 or np.any(idx < 0) or np.any(idx >= self.dim):
            raise ValueError(f"dims must be indices in [0, {self.dim}), got {list(idx)}")
        return CCG(self.G[idx], self.c[idx], self.A, self.b, self.cones)

    def scale_generators(self, factors: ArrayLike) -> CCG:
        """(G diag(s), c, A diag(s), b, C): each ξ_i scaled by s_i ∈ [0, 1]."""
        s = _as_vector(factors, "factors", self.n_generators)
        return CCG(self.G * s, self.c, self.A * s, self.b, self.cones)

    def as_cz(self) -> CCG:
        """The constrained zonotope with every ℓ2 block read as the ℓ∞ box of the
        same generators (the thesis' CZ comparison, §5.3); an outer polytope of Z."""
        return CCG(self.G, self.c, self.A, self.b, [("linf", self.n_generators)])

    def reduce(self, tol: float = 1e-12) -> CCG:
        """Exact clean-up: drop generators that are zero in both G and A, and, when
        the equality rows are linearly dependent, replace them by an orthonormal
        basis of their row space.

        Dropping ξ_i with zero columns in G and A is exact for both block kinds
        (a coordinate projection of a unit box or ball is a unit box or ball).
        Rows are compared after scaling each to unit norm (which does not change
        {ξ : A ξ = b}), so the rank test does not depend on the scale of A.
        When b is not in the range of A the set is empty; one inconsistent row
        0ᵀξ = 1 is kept so that :meth:`is_empty` still reports it.
        """
        g_tol = tol * max(1.0, float(np.abs(self.G).max(initial=0.0)))
        a_tol = tol * max(1.0, float(np.abs(self.A).max(initial=0.0)))
        used = (np.abs(self.G).max(axis=0, initial=0.0) > g_tol) | (
            np.abs(self.A).max(axis=0, initial=0.0) > a_tol
        )
        kept_cones: list[Block] = []
        for kind, sl in self.blocks():
            kept_cones.append((kind, int(used[sl].sum())))
        G, A = self.G[:, used], self.A[:, used]
        A, b = _row_basis(A, self.b, tol, a_tol)
        return CCG(G, self.c, A, b, kept_cones)

    def merge_generators(self, max_generators: int) -> CCG:
        """An inner approximation with at most ``max_generators`` generators.

        Tying two ℓ∞ coordinates, ξ_j = s ξ_k with s = ±1, keeps every other
        coordinate free and |ξ_j| = |ξ_k| ≤ 1, so it restricts ξ to a subset of
        the feasible ones: the set with the lifted column h_k = [g_k; a_k] of G
        and A replaced by h_k + s h_j and column j removed is contained in Z,
        whatever the constraints A ξ = b.  Parallel columns, h_j = λ h_k, merge
        exactly (ξ_k h_k + ξ_j h_j spans [−1 − |λ|, 1 + |λ|] h_k).  Writing
        h_j = λ h_k + r with r ⊥ h_k (h_j the shorter), the support function of
        the lifted zonotope drops by at most 2‖r‖ in any unit direction; each
        merge takes the pair of ℓ∞ columns with the smallest ‖r‖, s = sign(h_kᵀh_j)
        (O(n²) per merge for n columns).  ℓ2 blocks are kept whole; ValueError
        when they alone hold more than ``max_generators`` generators.
        """
        if isinstance(max_generators, bool) or int(max_generators) != max_generators:
            raise ValueError(f"max_generators must be an integer, got {max_generators!r}")
        linf = np.zeros(self.n_generators, dtype=bool)
        for kind, sl in self.blocks():
            linf[sl] = kind == "linf"
        keep_linf = int(max_generators) - int((~linf).sum())
        if keep_linf < 0:
            raise ValueError(
                f"the ℓ2 blocks alone hold {int((~linf).sum())} generators, more than "
                f"max_generators = {max_generators}"
            )
        if linf.sum() <= keep_linf:
            return self
        H = np.vstack([self.G, self.A])[:, linf].copy()
        alive = _merge_columns(H, keep_linf)
        cols, cones, start = [], [], 0
        for kind, sl in self.blocks():
            if kind == "linf":
                kept = np.flatnonzero(alive[start : start + (sl.stop - sl.start)]) + start
                cols.append(H[:, kept])
                start += sl.stop - sl.start
                cones.append(("linf", kept.size))
            else:
                cols.append(np.vstack([self.G[:, sl], self.A[:, sl]]))
                cones.append((kind, sl.stop - sl.start))
        lifted = np.hstack(cols)
        return CCG(lifted[: self.dim], self.c, lifted[self.dim :], self.b, cones)

    def __add__(self, other: CCG | ArrayLike) -> CCG:
        if isinstance(other, CCG):
            return self.minkowski_sum(other)
        return self.translate(other)

    def __radd__(self, other: ArrayLike) -> CCG:
        return self.translate(other)

    def __mul__(self, other: CCG) -> CCG:
        if not isinstance(other, CCG):
            return NotImplemented
        return self.cartesian(other)

    def __rmatmul__(self, R: ArrayLike) -> CCG:
        return self.affine_map(R)

    def __neg__(self) -> CCG:
        return CCG(-self.G, -self.c, self.A, self.b, self.cones)

    # ------------------------------------------------------------------ closed-form pieces
    @property
    def is_unconstrained(self) -> bool:
        """True when there are no equality rows: support functions are closed-form."""
        return self.n_constraints == 0

    def _closed_form_support(self, L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """h(l) = lᵀc + Σ_linf |lᵀg_i| + Σ_l2 ‖G_bᵀ l‖ and the maximising ξ, for A empty."""
        M = L @ self.G
        xi = np.zeros_like(M)
        for kind, sl in self.blocks():
            if kind == "linf":
                xi[:, sl] = np.sign(M[:, sl])
            else:
                norms = np.linalg.norm(M[:, sl], axis=1, keepdims=True)
                xi[:, sl] = np.divide(M[:, sl], norms, out=np.zeros_like(M[:, sl]), where=norms > 0)
        return np.einsum("ij,ij->i", M, xi) + L @ self.c, xi

    # ------------------------------------------------------------------ queries
    def support(self, directions: ArrayLike) -> np.ndarray | float:
        """Support function h_Z(l) = max {lᵀx : x ∈ Z}.

        ``directions`` is one vector (returns a float) or an (m, n) array (returns
        m values).  Exact closed form when A is empty, otherwise one conic program
        per direction.  Returns ``-inf`` for an empty set.
        """
        L, single = self._directions(directions)
        values = self._support_points(L)[0]
        return float(values[0]) if single else values

    def support_point(self, direction: ArrayLike) -> np.ndarray:
        """A point x* ∈ Z with lᵀx* = h_Z(l): a boundary point in direction l."""
        L, _ = self._directions(direction)
        value, xi = self._support_points(L)
        if not np.isfinite(value[0]):
            raise ValueError("support point of an empty set")
        return self.G @ xi[0] + self.c

    def _support_points(self, L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.is_unconstrained:
            return self._closed_form_support(L)
        values = np.empty(L.shape[0])
        xis = np.zeros((L.shape[0], self.n_generators))
        problem = _conic.SupportProblem(self.A, self.b, self.cones)
        for i, d in enumerate(L):
            ok, xi = problem.maximise(self.G.T @ d)
            values[i] = (d @ (self.G @ xi) + d @ self.c) if ok else -np.inf
            xis[i] = xi
        return values, xis

    def _support_upper(self, L: np.ndarray) -> np.ndarray:
        """Upper bounds u(l) ≥ h_Z(l) for the rows of L: the closed form when A is
        empty, else max(primal value, dual objective) of each conic program
        (−inf when infeasible)."""
        if self.is_unconstrained:
            return self._closed_form_support(L)[0]
        problem = _conic.SupportProblem(self.A, self.b, self.cones)
        upper = np.empty(L.shape[0])
        for i, d in enumerate(L):
            ok, _, u = problem.maximise_with_bound(self.G.T @ d)
            upper[i] = u + d @ self.c if ok else -np.inf
        return upper

    def _directions(self, directions: ArrayLike) -> tuple[np.ndarray, bool]:
        L = np.asarray(directions, dtype=float)
        single = L.ndim <= 1
        L = L.reshape(1, -1) if single else L
        if L.ndim != 2 or L.shape[1] != self.dim:
            raise ValueError(f"directions must have {self.dim} columns, got shape {L.shape}")
        if not np.all(np.isfinite(L)):
            raise ValueError("directions contain non-finite entries")
        return L, single

    def interval_hull(self) -> tuple[np.ndarray, np.ndarray]:
        """Tightest box [lo, hi] ⊇ Z from the 2n support values along ±e_i."""
        E = np.eye(self.dim)
        h = np.asarray(self.support(np.vstack([E, -E])))
        return -h[self.dim :], h[: self.dim]

    def as_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(c, h) when Z is written as an axis-aligned box, Z = {z : |z_i − c_i| ≤ h_i}: no
        equality rows, ∞-norm cones only and at most one non-zero per row and per column
        of G (the form :meth:`box` builds); None otherwise (Z may be a box in another form)."""
        if not self.is_unconstrained or any(kind != "linf" for kind, _ in self.cones):
            return None
        nonzero = self.G != 0.0
        if (nonzero.sum(axis=0) > 1).any() or (nonzero.sum(axis=1) > 1).any():
            return None
        return np.array(self.c, dtype=float), np.abs(self.G).sum(axis=1)

    def depth(self) -> tuple[float, np.ndarray]:
        """min over ξ of the largest block norm subject to A ξ = b, and the minimiser.

        The set is non-empty iff the minimum is ≤ 1 (docs/design.md, "CCG sets"); G ξ* + c
        is a "central" point of Z whenever the minimum is < 1.  An inconsistent A ξ = b
        (b̂ outside the range of Â, the rank test of :meth:`reduce`) gives ``inf`` without a
        conic solve, which may not detect it (Clarabel stops at its iteration limit).
        """
        if self.is_unconstrained:
            return 0.0, np.zeros(self.n_generators)
        zero_tol = 1e-12 * max(1.0, float(np.abs(self.A).max(initial=0.0)))
        if _row_space(self.A, self.b, 1e-12, zero_tol)[2]:
            return float("inf"), np.zeros(self.n_generators)
        return _conic.min_block_norm(self.A, self.b, self.cones)

    def is_empty(self, tol: float = 1e-7) -> bool:
        """True iff no ξ in the cones satisfies A ξ = b (up to ``tol``)."""
        return self.depth()[0] > 1.0 + tol

    def center_point(self) -> np.ndarray:
        """G ξ* + c for the ξ* of :meth:`depth`: a point of Z away from its boundary."""
        t, xi = self.depth()
        if t > 1.0 + 1e-7:
            raise ValueError("the set is empty")
        return self.G @ xi + self.c

    def contains(self, x: ArrayLike, tol: float = 1e-7) -> bool:
        """x ∈ Z, tested as min {max block norm of ξ : G ξ + c = x, A ξ = b} ≤ 1 + tol."""
        return self.membership_depth(x) <= 1.0 + tol

    def membership_depth(self, x: ArrayLike) -> float:
        """min {max block norm of ξ : G ξ + c = x, A ξ = b}; ``inf`` if no ξ exists.

        x ∈ Z iff the value is ≤ 1; values below 1 measure how deep inside x is.
        """
        x_ = _as_vector(x, "x", self.dim)
        A = np.vstack([self.G, self.A])
        b = np.concatenate([x_ - self.c, self.b])
        return _conic.min_block_norm(A, b, self.cones)[0]

    def sample(self, n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """``n`` points of Z (rows), each a strict convex combination of a central
        point and a support point in a random direction, so each lies in Z."""
        gen = np.random.default_rng(rng)
        centre = self.center_point()
        L = gen.standard_normal((n, self.dim))
        values, xi = self._support_points(L)
        boundary = xi @ self.G.T + self.c
        # A nearly empty set (depth within tolerance of 1) can make a support
        # problem report infeasibility; its ξ is meaningless, use the centre.
        boundary[~np.isfinite(values)] = centre
        lam = gen.uniform(0.0, 1.0, size=(n, 1)) ** (1.0 / max(self.dim, 1))
        return centre + lam * 0.999 * (boundary - centre)

    def norm_bound(self, center: ArrayLike | None = None, R: ArrayLike | None = None) -> float:
        """A sound upper bound on max {‖R x − center‖₂ : x ∈ Z} (R = I by default).

        The minimum of two upper bounds: the triangle inequality over blocks,
        Σ_linf ‖R g_i‖ + Σ_l2 ‖R G_b‖₂ + ‖R c − center‖ (valid whatever A is), and
        for full-dimensional images of dimension ≤ 3 the largest vertex norm of the
        outer polytope {y : lᵀy ≤ u(l)}, with u(l) ≥ h(l) upper support bounds
        (closed form, or the conic dual objective, plus a 1e-7 relative slack) in
        many directions.  For an empty set the value is still finite (and sound).
        """
        RZ = self if R is None else self.affine_map(R)
        ctr = np.zeros(RZ.dim) if center is None else _as_vector(center, "center", RZ.dim)
        bounds = [_triangle_bound(RZ, ctr)]
        if RZ.dim <= 3:
            bounds.append(_polytope_vertex_bound(RZ, ctr))
        return float(min(bounds))

    def equals(self, other: CCG) -> bool:
        """Identical representation (not set equality)."""
        return self.cones == other.cones and all(
            np.array_equal(getattr(self, k), getattr(other, k)) for k in ("G", "c", "A", "b")
        )


def _blkdiag(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    out = np.zeros((X.shape[0] + Y.shape[0], X.shape[1] + Y.shape[1]))
    out[: X.shape[0], : X.shape[1]] = X
    out[X.shape[0] :, X.shape[1] :] = Y
    return _frozen(out)


def _row_basis(
    A: np.ndarray, b: np.ndarray, tol: float, zero_tol: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Rows spanning the same affine constraint {ξ : A ξ = b}, without redundant rows.

    Rows with norm ≤ ``zero_tol`` read as 0 = b_i.  The others are scaled to unit
    norm (b_i / ‖a_i‖ is then the offset of the hyperplane in ξ units) before the
    rank test, so the test is scale-free.  A consistent, full-rank A is returned
    unchanged; otherwise the result is (U_rᵀ Â, U_rᵀ b̂) for the leading left
    singular vectors U_r of the scaled Â, plus one row 0ᵀξ = 1 when b̂ is not in
    the range of Â (the set is empty).
    """
    A_new, b_new, inconsistent = _row_space(A, b, tol, zero_tol)
    if inconsistent:
        A_new = np.vstack([A_new, np.zeros((1, A.shape[1]))])
        b_new = np.append(b_new, 1.0)
    return A_new, b_new


def _row_space(
    A: np.ndarray, b: np.ndarray, tol: float, zero_tol: float = 0.0
) -> tuple[np.ndarray, np.ndarray, bool]:
    """(rows of :func:`_row_basis` without its 0ᵀξ = 1 row, whether A ξ = b has no solution)."""
    if A.shape[0] == 0:
        return A, b, False
    norms = np.linalg.norm(A, axis=1)
    zero = norms <= zero_tol
    inconsistent = bool(np.any(np.abs(b[zero]) > max(zero_tol, 1e-12)))
    A_hat, b_hat = A[~zero] / norms[~zero, None], b[~zero] / norms[~zero]
    if A_hat.shape[0]:
        U, s, _ = np.linalg.svd(A_hat, full_matrices=False)
        rank = int(np.sum(s > max(tol, np.finfo(float).eps) * s[0] * max(A_hat.shape)))
    else:
        U, rank = np.zeros((0, 0)), 0
    if rank == A.shape[0]:
        return A, b, False
    Ur = U[:, :rank]
    residual = b_hat - Ur @ (Ur.T @ b_hat)
    inconsistent |= bool(np.linalg.norm(residual) > 1e-9 * max(1.0, np.linalg.norm(b_hat)))
    return Ur.T @ A_hat, Ur.T @ b_hat, inconsistent


def _triangle_bound(Z: CCG, center: np.ndarray) -> float:
    total = float(np.linalg.norm(Z.c - center))
    for kind, sl in Z.blocks():
        block = Z.G[:, sl]
        if kind == "linf":
            total += float(np.linalg.norm(block, axis=0).sum())
        elif block.size:
            total += float(np.linalg.norm(block, 2))
    return total


def _polytope_vertex_bound(Z: CCG, center: np.ndarray, n_dirs: int = 400) -> float:
    """Largest ‖v − center‖ over the vertices v of P = {y : lᵀy ≤ u(l)} ⊇ Z.

    u(l) ≥ h_Z(l) are the upper support bounds of :meth:`CCG._support_upper`
    plus a relative slack, so P contains Z.  Returns ``inf`` (no bound) when a
    value is not finite, when P is flat or too thin (Chebyshev radius ≈ 0), or when
    Qhull fails; the caller then keeps the triangle bound.
    """
    from scipy.optimize import linprog
    from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

    L = _sphere_directions(Z.dim, n_dirs)
    h = Z._support_upper(L)
    if not np.all(np.isfinite(h)):
        return float("inf")
    scale = max(1.0, float(np.abs(h).max()))
    h = h + 1e-7 * scale
    if Z.dim == 1:
        return float(max(h[0] - center[0], h[1] + center[0]))
    # Chebyshev centre of P (rows of L are unit vectors): max r s.t. L y + r ≤ h.
    cost = np.zeros(Z.dim + 1)
    cost[-1] = -1.0
    lp = linprog(
        cost,
        A_ub=np.hstack([L, np.ones((L.shape[0], 1))]),
        b_ub=h,
        bounds=[(None, None)] * Z.dim + [(0.0, None)],
        method="highs",
    )
    if lp.status != 0 or lp.x[-1] <= 1e-6 * scale:
        return float("inf")
    try:
        hs = HalfspaceIntersection(np.hstack([L, -h[:, None]]), lp.x[:-1])
        vertices = hs.intersections[ConvexHull(hs.intersections).vertices]
    except (QhullError, ValueError):
        return float("inf")
    return float(np.linalg.norm(vertices - center, axis=1).max())


def _sphere_directions(dim: int, n: int) -> np.ndarray:
    """Deterministic, well-spread unit directions: ±e_i, then a Fibonacci lattice."""
    E = np.eye(dim)
    if dim == 1:
        return np.vstack([E, -E])
    if dim == 2:
        theta = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
        return np.column_stack([np.cos(theta), np.sin(theta)])
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5**0.5) * i
    pts = np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])
    if dim == 3:
        return np.vstack([E, -E, pts])
    raise ValueError("sphere directions are implemented for dimensions 1 to 3")


def sphere_directions(dim: int, n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
    """``n`` unit directions in R^dim: deterministic lattices for dim ≤ 3, random otherwise."""
    if dim <= 3:
        return _sphere_directions(dim, n)
    L = np.random.default_rng(rng).standard_normal((n, dim))
    return L / np.linalg.norm(L, axis=1, keepdims=True)
