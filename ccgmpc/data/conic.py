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

from collections.abc import Sequence
from dataclasses import dataclass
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

    def __post_init__(self) -> None:
        n_z = self.q.size
        m = self.b0.size
        if self.P.shape != (n_z, n_z):
            raise ValueError(f"P must be {n_z}×{n_z}, got {self.P.shape}")
        if self.A.shape != (m, n_z):
            raise ValueError(f"A must be {m}×{n_z}, got {self.A.shape}")
        if self.Bx.shape != (m, self.n_x):
            raise ValueError(f"Bx must be {m}×{self.n_x}, got {self.Bx.shape}")
        if sum(d for _, d in self.cones) != m:
            raise ValueError("cone dimensions do not cover the rows of A")
        if self.role not in ROLES:
            raise ValueError(f"role must be one of {ROLES}, got {self.role!r}")
        if any(k not in CONE_NAMES for k, _ in self.cones):
            raise ValueError(f"cone kinds must be in {CONE_NAMES}")

    @property
    def n_variables(self) -> int:
        return self.q.size

    @property
    def n_rows(self) -> int:
        return self.b0.size

    def b(self, x: np.ndarray) -> np.ndarray:
        """b(x) = b₀ + B_x x."""
        return self.b0 + self.Bx @ x

    def first_input(self, z: np.ndarray) -> np.ndarray:
        """u(0) from a solution vector z."""
        start = self.u_slice[0]
        return z[start : start + self.n_u]

    def inputs(self, z: np.ndarray) -> np.ndarray:
        """u(0..N−1) as an (N, n_u) array."""
        return z[self.u_slice[0] : self.u_slice[1]].reshape(-1, self.n_u)

    def states(self, z: np.ndarray) -> np.ndarray:
        """x(0..N) as an (N+1, n_x) array."""
        return z[self.x_slice[0] : self.x_slice[1]].reshape(-1, self.n_x)

    # ------------------------------------------------------------------ HDF5
    def to_hdf5(self, group: Any) -> None:
        """Write into an h5py group (sparse matrices as CSC triplets)."""
        for name in ("P", "A"):
            mat: sp.csc_matrix = getattr(self, name).tocsc()
            sub = group.create_group(name)
            sub.create_dataset("data", data=mat.data)
            sub.create_dataset("indices", data=mat.indices.astype(np.int64))
            sub.create_dataset("indptr", data=mat.indptr.astype(np.int64))
            sub.attrs["shape"] = np.asarray(mat.shape, dtype=np.int64)
        for name in ("q", "b0", "Bx"):
            group.create_dataset(name, data=getattr(self, name))
        group.create_dataset("cone_kinds", data=np.array([k for k, _ in self.cones], dtype="S6"))
        group.create_dataset("cone_dims", data=np.array([d for _, d in self.cones], dtype=np.int64))
        group.attrs.update(
            {
                "kind": "ConicProblem",
                "index": self.index,
                "role": self.role,
                "u_slice": np.asarray(self.u_slice, dtype=np.int64),
                "x_slice": np.asarray(self.x_slice, dtype=np.int64),
                "n_u": self.n_u,
                "n_x": self.n_x,
            }
        )

    @classmethod
    def from_hdf5(cls, group: Any) -> ConicProblem:
        """Read a problem written by :meth:`to_hdf5`."""
        if group.attrs.get("kind") != "ConicProblem":
            raise ValueError(f"HDF5 group {group.name} does not hold a ConicProblem")

        def csc(name: str) -> sp.csc_matrix:
            sub = group[name]
            shape = tuple(int(s) for s in sub.attrs["shape"])
            return sp.csc_matrix((sub["data"][()], sub["indices"][()], sub["indptr"][()]), shape)

        kinds = [k.decode() for k in group["cone_kinds"][()]]
        dims = [int(d) for d in group["cone_dims"][()]]
        a = group.attrs
        return cls(
            index=int(a["index"]),
            role=str(a["role"]),  # type: ignore[arg-type]
            P=csc("P"),
            q=group["q"][()],
            A=csc("A"),
            b0=group["b0"][()],
            Bx=group["Bx"][()],
            cones=tuple(zip(kinds, dims, strict=True)),  # type: ignore[arg-type]
            u_slice=(int(a["u_slice"][0]), int(a["u_slice"][1])),
            x_slice=(int(a["x_slice"][0]), int(a["x_slice"][1])),
            n_u=int(a["n_u"]),
            n_x=int(a["n_x"]),
        )


def clarabel_cones(cones: Sequence[tuple[ConeName, int]]) -> list[Any]:
    """Clarabel cone objects for a ``(kind, dim)`` list."""
    make = {
        "zero": clarabel.ZeroConeT,
        "nonneg": clarabel.NonnegativeConeT,
        "soc": clarabel.SecondOrderConeT,
    }
    return [make[kind](dim) for kind, dim in cones]
