"""Reading u(0) and the plan out of a solution vector, with dense maps built once.

A compiled problem's solution vector z is either the compiled layout itself or,
for a compact problem, the reduced vector with the compiled layout
lift·z + lift_x·x + lift_0 (:meth:`ConicProblem.full`).  The rows of that affine map
that hold u(0), the inputs u(0..N−1) and the states x(0..N) are fixed, so they are
extracted once as dense matrices:

    u(0) = F z + f,    u(0..N−1) = U z + u,    x(0..N) = X z + X_x x + x̄,

and a tick costs one small dense product per quantity (a sparse row slice of the
lift costs tens of microseconds in scipy, these cost about one).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ccgmpc.data.conic import ConicProblem


@dataclass(frozen=True, eq=False)
class Readout:
    """The affine maps of the module docstring for one problem (arrays read-only)."""

    first: np.ndarray
    first_0: np.ndarray
    inputs_map: np.ndarray
    inputs_0: np.ndarray
    states_map: np.ndarray
    states_x: np.ndarray
    states_0: np.ndarray
    n_x: int
    n_u: int
    compact: bool

    @classmethod
    def of(cls, problem: ConicProblem) -> Readout:
        n_z = problem.n_variables
        u_rows = np.arange(*problem.u_slice)
        x_rows = np.arange(*problem.x_slice)
        if problem.lift is None:
            eye = np.eye(n_z)
            lift, lift_x, lift_0 = eye, np.zeros((n_z, problem.n_x)), np.zeros(n_z)
        else:
            lift = problem.lift.toarray()
            lift_x = np.asarray(problem.lift_x, dtype=float)
            lift_0 = np.asarray(problem.lift_0, dtype=float)
        first = u_rows[: problem.n_u]
        maps = (lift[first], lift_0[first], lift[u_rows], lift_0[u_rows])
        maps += (lift[x_rows], lift_x[x_rows], lift_0[x_rows])
        return cls(
            *(_frozen(a) for a in maps),
            n_x=problem.n_x,
            n_u=problem.n_u,
            compact=problem.lift is not None,
        )

    def first_input(self, z: np.ndarray) -> np.ndarray:
        """u(0)."""
        return self.first @ z + self.first_0

    def inputs(self, z: np.ndarray) -> np.ndarray:
        """u(0..N−1) as an (N, n_u) array."""
        return (self.inputs_map @ z + self.inputs_0).reshape(-1, self.n_u)

    def states(self, z: np.ndarray, x: np.ndarray) -> np.ndarray:
        """x(0..N) as an (N+1, n_x) array; x is the measured state (x(0) of a compact problem)."""
        out = self.states_map @ z + self.states_0
        if self.compact:
            out += self.states_x @ x
        return out.reshape(-1, self.n_x)


def _frozen(a: np.ndarray) -> np.ndarray:
    out = np.ascontiguousarray(a, dtype=float)
    out.setflags(write=False)
    return out
