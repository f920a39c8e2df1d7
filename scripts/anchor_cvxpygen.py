"""The CVXPYgen + QOCOGEN anchor: one generated C solver per problem, on the original cvxpy form.

Usage (normally driven by ``scripts/bench_anchor.py``)::

    python scripts/anchor_cvxpygen.py generate CACHE --index 12 [--root DIR]
    python scripts/anchor_cvxpygen.py probe CACHE --index 12 [--root DIR]

The problem of index m is the DPP problem of eq. 4.22 as ``ccgmpc.offline.compile``
writes it (``mpc_problem(c, m.stage_sets)``, parameter ``x0`` = x̂), before any compact
form.  ``generate`` hands it to ``cvxpygen.cpg.generate_code(solver="QOCOGEN")``, which
canonicalises it, has QOCOGEN write a custom QOCO solver for its sparsity and cone
sizes and builds the pybind11 wrapper (CMake, ``-O3``, as CVXPYgen ships it).  The
build lives in ``ROOT/<cache stem>/anchor_<stem>_mNNN`` and is reused when present.

Five things make it work here:

* ``solver="QOCOGEN"``.  CVXPYgen's other QOCO route, ``solver="QOCO"`` (the QOCO library),
  segfaults on the first solve of every index: cvxpy's canonical P reaches ``qoco_setup``
  with both triangles (index 12: 75 entries, 9 below the diagonal) while QOCO takes the
  upper triangle only; its KKT pattern is then invalid, ``amd_order`` returns
  ``AMD_INVALID``, ``qoco_setup`` returns ``QOCO_SETUP_ERROR`` before setting
  ``solver->sol``, the generated ``cpg_solve`` ignores that return value and calls
  ``update_vector_data`` on the half-initialised solver, which writes through the
  uninitialised ``sol`` pointer.  QOCOGEN builds its own KKT from P and is not affected.
* A ``prefix`` per index (``m<index>``).  Every wrapper declares the same C++ structs
  (``CPG_Params_cpp_t`` …) and Python classes (``cpg_params`` …); pybind11 shares its
  type registry between extension modules of one ABI, so without a prefix the second
  wrapper imported in a process fails with ``generic_type: type "cpg_params" is already
  registered!``.
* One solve method name per index (``CPG_m<index>``): cvxpy's ``register_solve`` stores
  the method on the ``Problem`` class, so a second ``register_solve("CPG", …)`` replaces
  the first problem's solver too, and ``solve(method="CPG")`` on it feeds its data to
  the other index's generated code.
* Fixed names for the unnamed variables (:func:`original_problem`): the generated
  ``cpg_solve`` stores the solution by variable name, and cvxpy's default names
  (``var<id>``) differ between the generating process and any other.
* ``set_solver_default_settings()`` before the first direct call.  The workspace's
  settings start at zero (``max_iters = 0``), so a bare ``cpg_module.solve`` returns
  "max iterations" after 0 iterations; CVXPYgen's ``cpg_solve`` sets the defaults on
  every call.

:class:`Anchor` calls the generated module directly: set the parameter and its update
flag, ``solve``, read u(0) — the fastest way CVXPYgen offers from Python;
:meth:`Anchor.solve_cvxpy` goes through ``problem.solve(method=...)`` as CVXPYgen's
README shows, which adds cvxpy's bookkeeping.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import cvxpy as cp
import numpy as np

SOLVER = "QOCOGEN"
QOCO_STATUS = {0: "unsolved", 1: "solved", 2: "solved inaccurately", 3: "numerical error",
               4: "max iterations"}  # fmt: skip
"""QOCOGEN's ``qoco_custom_solve_status`` (``utils.h`` of the generated solver)."""
DEFAULT_ROOT = Path(tempfile.gettempdir()) / "ccgmpc-anchor"


def module_name(cache: Path, index: int) -> str:
    """The generated package's import name: unique per cache file and problem index."""
    stem = re.sub(r"\W", "_", cache.stem)
    return f"anchor_{stem}_m{index:03d}"


def prefix(index: int) -> str:
    """CVXPYgen's ``prefix`` for index m; it renames every C symbol and C++ struct."""
    return f"m{index}"


def build_root(cache: Path, root: Path) -> Path:
    return root / re.sub(r"\W", "_", cache.stem)


def original_problem(cache: Path, index: int) -> Any:
    """``MPCProblem`` of index m as compiled from the cache's controller (original form).

    Variables without a name (the generator vectors ξ of ``in_ccg``) are named ``aux<k>``
    in traversal order: cvxpy names them after a process-wide id counter, and the
    wrapper CVXPYgen writes looks them up by that name.
    """
    from ccgmpc.offline import compile as cc
    from ccgmpc.runtime import Controller

    c = Controller.load(cache, solver="clarabel")
    members = {m.index: m for m in cc.family(c, c.design)}
    if index not in members:
        raise SystemExit(f"no problem of index {index}; the family has {sorted(members)}")
    mpc = cc.mpc_problem(c, members[index].stage_sets)
    unnamed = [v for v in mpc.problem.variables() if v.name() == f"{cp.settings.VAR_PREFIX}{v.id}"]
    for k, v in enumerate(unnamed):
        v._name = f"aux{k}"
    return mpc


def generate(cache: Path, index: int, root: Path) -> Path:
    """Generate and compile the anchor of index m under ``root``; its directory."""
    from cvxpygen import cpg

    mpc = original_problem(cache, index)
    where = build_root(cache, root)
    where.mkdir(parents=True, exist_ok=True)
    name = module_name(cache, index)
    cwd = os.getcwd()
    os.chdir(where)
    try:
        cpg.generate_code(mpc.problem, code_dir=name, solver=SOLVER, prefix=prefix(index))
    finally:
        os.chdir(cwd)
    return where / name


def built(cache: Path, index: int, root: Path) -> bool:
    """Whether the anchor's compiled wrapper exists (a finished earlier ``generate``)."""
    d = build_root(cache, root) / module_name(cache, index)
    return (d / "cpg_solver.py").exists() and any(d.glob("cpg_module*.so"))


def ensure_built(cache: Path, index: int, root: Path) -> str | None:
    """Build the anchor in a ``nice -n 19`` subprocess unless built; None, or why it failed."""
    if built(cache, index, root):
        return None
    cmd = ["nice", "-n", "19", sys.executable, __file__, "generate", str(cache),
           "--index", str(index), "--root", str(root)]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0 or not built(cache, index, root):
        tail = (out.stderr or out.stdout).strip().splitlines()[-1:] or ["no output"]
        return f"cvxpygen generation of index {index} failed (rc {out.returncode}): {tail[0]}"
    return None


def probe(cache: Path, index: int, root: Path) -> str | None:
    """Load the anchor and solve once in a subprocess; None, or a one-line diagnosis.

    A crash of the generated code (a signal) is reported instead of killing the caller.
    """
    cmd = [sys.executable, __file__, "probe", str(cache), "--index", str(index),
           "--root", str(root)]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode < 0:
        return f"the generated anchor of index {index} died with signal {-out.returncode}"
    if out.returncode != 0:
        tail = (out.stderr or out.stdout).strip().splitlines()[-1:] or ["no output"]
        return f"the generated anchor of index {index} failed: {tail[0]}"
    return None


class Anchor:
    """The compiled CVXPYgen + QOCOGEN solver of one problem index, loaded in-process."""

    def __init__(
        self, cache: Path, index: int, root: Path = DEFAULT_ROOT, tol: float | None = None
    ) -> None:
        """``tol`` sets QOCOGEN's ``abstol`` and ``reltol`` (default: CVXPYgen's, 1e-7)."""
        where = str(build_root(cache, root))
        if where not in sys.path:
            sys.path.insert(0, where)
        name = module_name(cache, index)
        self.index = index
        self.mpc = original_problem(cache, index)
        self._solver_module = importlib.import_module(f"{name}.cpg_solver")
        self._module = importlib.import_module(f"{name}.cpg_module")
        self._params = getattr(self._module, f"{prefix(index)}_cpg_params")
        self._updated = getattr(self._module, f"{prefix(index)}_cpg_updated")
        self.method = f"CPG_{prefix(index)}"
        self.mpc.problem.register_solve(self.method, self._solver_module.cpg_solve)
        self.settings = {} if tol is None else {"abstol": tol, "reltol": tol}
        self._module.set_solver_default_settings()
        for key, value in self.settings.items():
            getattr(self._module, f"set_solver_{key}")(value)
        self.n_u = self.mpc.u_var.shape[0]

    def solve(self, x: np.ndarray) -> tuple[np.ndarray, int, int]:
        """(u(0), QOCOGEN status, iterations) at x̂ = x: parameter and flag set, then solve."""
        upd = self._updated()
        upd.x0 = True
        par = self._params()
        par.x0 = x.tolist()
        res = self._module.solve(upd, par)
        u = res.cpg_prim.u
        info = res.cpg_info
        return np.array(u[: self.n_u]), int(info.status), int(info.iter)

    def solve_cvxpy(self, x: np.ndarray) -> np.ndarray:
        """u(0) at x̂ = x through ``problem.solve(method=...)`` (:attr:`method`).

        CVXPYgen's ``cpg_solve`` resets the settings to its defaults and then applies
        the keyword arguments, so passing :attr:`settings` leaves the direct path's
        settings as they were."""
        self.mpc.x_param.value = x
        self.mpc.problem.solve(method=self.method, **self.settings)
        return np.asarray(self.mpc.u_var.value[:, 0])


def _probe_main(cache: Path, index: int, root: Path) -> None:
    from ccgmpc.runtime import Controller
    from ccgmpc.sim.linear import start_state

    anchor = Anchor(cache, index, root)
    c = Controller.load(cache, solver="clarabel")
    u, status, iters = anchor.solve(start_state(c, "interior", 0, index=index))
    print(f"index {index}: u(0) = {u}, status {QOCO_STATUS.get(status, status)}, {iters} iters")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("action", choices=("generate", "probe"))
    parser.add_argument("cache", type=Path)
    parser.add_argument("--index", type=int, required=True)
    parser.add_argument("--root", type=Path, default=DEFAULT_ROOT)
    args = parser.parse_args()
    cache = args.cache.resolve()
    if args.action == "generate":
        print(generate(cache, args.index, args.root))
    else:
        _probe_main(cache, args.index, args.root)


if __name__ == "__main__":
    main()
