"""scripts/anchor_cvxpygen.py: the CVXPYgen + QOCOGEN anchor against Clarabel, and its probe.

Generating and compiling an anchor takes minutes, so the solver tests use the anchors
``scripts/bench_anchor.py`` (or ``anchor_cvxpygen.py generate``) left in the default build
directory and skip, with the command to run, when there are none.
"""

from __future__ import annotations

import importlib.util
import shutil
import signal
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CACHES = sorted((ROOT / "cache").glob("phantom4pro-*.h5"), key=lambda p: p.stat().st_mtime)

pytest.importorskip("cvxpygen", reason="cvxpygen is not installed")
pytest.importorskip("qocogen", reason="qocogen is not installed")
if not CACHES:
    pytest.skip("no cache: ccgmpc build configs/phantom4pro.yaml", allow_module_level=True)
CACHE = CACHES[-1]


@pytest.fixture(scope="module")
def anchor_module() -> ModuleType:
    sys.path.insert(0, str(ROOT / "scripts"))
    spec = importlib.util.spec_from_file_location(
        "anchor_cvxpygen", ROOT / "scripts" / "anchor_cvxpygen.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["anchor_cvxpygen"] = module
    spec.loader.exec_module(module)
    return module


def _built(mod: ModuleType, index: int) -> None:
    if shutil.which("cc") is None:
        pytest.skip("no C compiler, so no generated anchor")
    if not mod.built(CACHE, index, mod.DEFAULT_ROOT):
        pytest.skip(
            f"anchor of index {index} not built (a few minutes): python "
            f"scripts/anchor_cvxpygen.py generate {CACHE.relative_to(ROOT)} --index {index}"
        )


def test_anchor_matches_the_kkt_certified_step(anchor_module: ModuleType) -> None:
    """u(0) of the generated solver against the step's u(0) where its polish certified
    u(0) by the KKT check (Clarabel, compact form: another solver and another form).

    The bounds are QOCOGEN's default tolerances (1e-7, or 1e-5 when it reports "solved
    inaccurately") carried through a cost that curves little in u, where a 1e-7 gap
    leaves u(0) determined to about 1e-3 only (issue 12)."""
    from ccgmpc.runtime import Controller
    from ccgmpc.sim.linear import start_state

    _built(anchor_module, 1)
    anchor = anchor_module.Anchor(CACHE, 1)
    c = Controller.load(CACHE, solver="clarabel", time_budget=float("inf"))
    rng = np.random.default_rng(3)
    for kind in ("boundary", "boundary", "interior", "interior"):
        x = start_state(c, kind, rng, index=1)
        u, status, iterations = anchor.solve(x)
        step = c.step(x, c.sequence_length - 1)
        assert step.mode == "mpc" and step.index == 1 and step.polished
        bound = {"solved": 1e-3, "solved inaccurately": 1e-2}[anchor_module.QOCO_STATUS[status]]
        assert iterations > 0 and np.abs(u - step.u).max() < bound


def test_two_anchors_in_one_process_keep_their_own_solvers(anchor_module: ModuleType) -> None:
    """With index 12 loaded after index 1, cvxpy's solve path on problem 1 still runs
    problem 1's generated code: it equals the direct call and differs from index 12's."""
    from ccgmpc.runtime import Controller
    from ccgmpc.sim.linear import start_state

    _built(anchor_module, 1)
    _built(anchor_module, 12)
    first = anchor_module.Anchor(CACHE, 1)
    last = anchor_module.Anchor(CACHE, 12)
    x = start_state(Controller.load(CACHE, solver="clarabel"), "boundary", 5, index=1)
    u1 = first.solve(x)[0]
    assert np.array_equal(first.solve_cvxpy(x), u1)
    assert np.array_equal(last.solve_cvxpy(x), last.solve(x)[0])
    assert np.abs(last.solve(x)[0] - u1).max() > 1e-6


def test_a_crash_in_generated_code_is_one_line(anchor_module: ModuleType, tmp_path: Path) -> None:
    """A wrapper that dies with SIGSEGV on import: probe names the signal, the caller lives."""
    where = anchor_module.build_root(CACHE, tmp_path) / anchor_module.module_name(CACHE, 1)
    where.mkdir(parents=True)
    (where / "__init__.py").write_text("")
    (where / "cpg_solver.py").write_text(
        "import os, signal\nos.kill(os.getpid(), signal.SIGSEGV)\n"
    )
    why = anchor_module.probe(CACHE, 1, tmp_path)
    assert why == f"the generated anchor of index 1 died with signal {int(signal.SIGSEGV)}"
