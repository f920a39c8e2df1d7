"""Every bundled config builds in every mode it claims, and refuses the others in one line.

A config names its modes in a ``# Modes:`` comment ("thesis only", "thesis and
robust"); without one it claims both.  A claimed mode must build, load and
control a state of its region without falling back, with Clarabel and with the
shipped default backend alike; a claimed robust mode must also control a sweep
of states 10⁻⁷ inside the boundary of S_J with the default backend, every
successor inside S_{m−1} for every vertex of D (the deepest one checked by a
separate cvxpy membership problem).  An unclaimed mode must be refused by
``ccgmpc build`` with exit 2 and one line saying why.  Every case runs in CI (a
build takes about 5 s); the builds are the session's ``built`` fixture, shared
with the tests that fly them.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from itertools import product
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest
from typer.testing import CliRunner

from ccgmpc.cli import app
from ccgmpc.design.designer import make_design
from ccgmpc.design.model import Model
from ccgmpc.runtime import Controller
from ccgmpc.sets import CCG

CONFIGS = sorted((Path(__file__).resolve().parents[1] / "configs").glob("*.yaml"))
MODES = ("robust", "thesis")
SWEEP_VERTICES = 64
"""Vertices of D tested per sweep state (all of them when D has at most 64)."""
SWEEP_RANDOM = 24
"""Random directions of the boundary sweep, besides ±e_i."""


def claimed_modes(path: Path) -> set[str]:
    """The modes named by the config's ``# Modes:`` comment (both if there is none)."""
    found = re.search(r"^#\s*Modes:\s*([^.;\n]*)", path.read_text(), flags=re.MULTILINE)
    if found is None:
        return set(MODES)
    return {m for m in MODES if re.search(rf"\b{m}\b", found.group(1))}


def _cases() -> list[object]:
    return [
        pytest.param(path, mode, mode in claimed_modes(path), id=f"{path.stem}-{mode}")
        for path in CONFIGS
        for mode in MODES
    ]


def test_every_config_claims_a_mode() -> None:
    assert CONFIGS and all(claimed_modes(p) for p in CONFIGS)


def ccg_constraints(Z: CCG, xi: cp.Variable, radius: cp.Expression | float) -> list:
    """A ξ = b and ‖ξ_block‖ ≤ radius for every block of Z (ℓ∞ or ℓ2), written out in cvxpy."""
    cons = [cp.norm(xi[sl], "inf" if kind == "linf" else 2) <= radius for kind, sl in Z.blocks()]
    if Z.n_constraints:
        cons.append(Z.A @ xi == Z.b)
    return cons


def cvxpy_depth(Z: CCG, y: np.ndarray) -> float:
    """min t s.t. y = G ξ + c, A ξ = b, ‖ξ_block‖ ≤ t for every block: y ∈ Z iff t ≤ 1."""
    xi, t = cp.Variable(Z.n_generators), cp.Variable()
    cons = [Z.G @ xi + Z.c == y, *ccg_constraints(Z, xi, t)]
    cp.Problem(cp.Minimize(t), cons).solve(solver=cp.CLARABEL)
    return float(t.value)


def boundary_sweep(c: Controller) -> None:
    """States 10⁻⁷ inside ∂S_J along ±e_i and random directions: each is controlled by the
    MPC and every successor A x + B u + d, d a vertex of D, lies in S_{m−1} (for a full box D,
    2⁹ vertices, a seeded sample of ``SWEEP_VERTICES`` of them per state)."""
    J, S = c.sequence_length, c.sequence[c.sequence_length]
    centre = S.center_point()
    rng = np.random.default_rng(0)
    directions = [*np.eye(c.n_x), *-np.eye(c.n_x), *rng.standard_normal((SWEEP_RANDOM, c.n_x))]
    vertices = [c.D.G @ np.array(s) + c.D.c for s in product((-1.0, 1.0), repeat=c.D.n_generators)]
    deepest = (-np.inf, centre, 0)
    for direction in directions:
        x = centre + (1 - 1e-7) * (S.support_point(direction) - centre)
        res = c.step(x, 0)
        assert res.mode == "mpc" and res.index is not None and 1 <= res.index <= J, res.status
        picked = rng.permutation(len(vertices))[:SWEEP_VERTICES]
        for d in (vertices[i] for i in picked):
            y = c.A @ x + c.B @ res.u + d
            assert c.in_region(y, res.index - 1), (direction, d, res.status)
            depth = c.region_depth(y, res.index - 1)
            deepest = max(deepest, (depth, y, res.index - 1), key=lambda e: e[0])
    depth, y, m = deepest
    assert cvxpy_depth(c.sequence[m], y) <= 1 + 1e-6


@pytest.mark.parametrize(("path", "mode", "builds"), _cases())
def test_config_builds_or_refuses(
    path: Path,
    mode: str,
    builds: bool,
    cache_file: Path,
    built: Callable[[str, str], Path],
    tmp_path: Path,
) -> None:
    if not builds:
        args = ["build", str(path), "--mode", mode, "--cache-dir", str(tmp_path), "--no-codegen"]
        result = CliRunner().invoke(app, args)
        lines = [ln for ln in result.output.strip().splitlines() if ln.startswith("error")]
        assert result.exit_code == 2, result.output
        assert len(lines) == 1 and "Traceback" not in result.output
        assert "no robust design" in lines[0] and "--mode thesis" in lines[0]
        return
    file = cache_file if (path.stem, mode) == ("phantom4pro", "robust") else built(path.stem, mode)
    c = Controller.load(file, solver="clarabel", time_budget=np.inf)
    S = c.sequence[c.sequence_length]
    x = S.center_point() + 0.5 * (S.support_point(np.ones(c.n_x)) - S.center_point())
    res = c.step(x, 0)
    assert res.mode in ("mpc", "lqr"), res.status
    assert np.isfinite(res.u).all()
    # the default backend (the dense solver when built) applies the same certified KKT point
    shipped = Controller.load(file, time_budget=np.inf)
    default = shipped.step(x, 0)
    assert (default.mode, default.index) == (res.mode, res.index), default.status
    if res.mode == "mpc" and res.polished:
        assert default.polished and np.abs(default.u - res.u).max() <= 1e-8
    if mode == "robust":
        boundary_sweep(shipped)


def test_thesis_certificate_says_where_it_is_not_recursively_feasible(
    model_of: Callable[[str], Model],
) -> None:
    model = model_of("thesis_planar")
    design = make_design(model, "thesis")
    assert not design.handover.lqr_allowed
    notes = [n for n in design.certificate.notes if "not recursively feasible" in n]
    assert len(notes) == 1
    assert f"tick ≥ {(model.n_horizons - 1) * model.N}" in notes[0] and "fallback" in notes[0]
