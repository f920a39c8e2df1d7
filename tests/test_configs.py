"""Every bundled config builds in every mode it claims, and refuses the others in one line.

A config names its modes in a ``# Modes:`` comment ("thesis only", "thesis and
robust"); without one it claims both.  A claimed mode must build, load and
control a state of its region without falling back; an unclaimed mode must be
refused by ``ccgmpc build`` with exit 2 and one line saying why.  The default
config's robust build is the session fixture; the other builds cost seconds
each and are marked slow, except the small toy.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ccgmpc.cli import app
from ccgmpc.design.designer import make_design
from ccgmpc.design.model import Model
from ccgmpc.runtime import Controller

CONFIGS = sorted((Path(__file__).resolve().parents[1] / "configs").glob("*.yaml"))
MODES = ("robust", "thesis")
FAST = {("phantom4pro", "robust"), ("thesis_toy2d", "thesis")}


def claimed_modes(path: Path) -> set[str]:
    """The modes named by the config's ``# Modes:`` comment (both if there is none)."""
    found = re.search(r"^#\s*Modes:\s*([^.;\n]*)", path.read_text(), flags=re.MULTILINE)
    if found is None:
        return set(MODES)
    return {m for m in MODES if re.search(rf"\b{m}\b", found.group(1))}


def _cases() -> list[object]:
    cases = []
    for path in CONFIGS:
        for mode in MODES:
            builds = mode in claimed_modes(path)
            fast = not builds or (path.stem, mode) in FAST
            marks = () if fast else (pytest.mark.slow,)
            cases.append(pytest.param(path, mode, builds, marks=marks, id=f"{path.stem}-{mode}"))
    return cases


def test_every_config_claims_a_mode() -> None:
    assert CONFIGS and all(claimed_modes(p) for p in CONFIGS)


@pytest.mark.parametrize(("path", "mode", "builds"), _cases())
def test_config_builds_or_refuses(
    path: Path, mode: str, builds: bool, cache_file: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    if (path.stem, mode) == ("phantom4pro", "robust"):
        built = cache_file
    else:
        cache = tmp_path_factory.mktemp(f"{path.stem}-{mode}")
        args = ["build", str(path), "--mode", mode, "--cache-dir", str(cache), "--no-codegen"]
        result = CliRunner().invoke(app, args)
        if not builds:
            lines = [ln for ln in result.output.strip().splitlines() if ln.startswith("error")]
            assert result.exit_code == 2, result.output
            assert len(lines) == 1 and "Traceback" not in result.output
            assert "no robust design" in lines[0] and "--mode thesis" in lines[0]
            return
        assert result.exit_code == 0, result.output
        built = Path(result.output.strip().splitlines()[-1])
    c = Controller.load(built, solver="clarabel", time_budget=np.inf)
    S = c.sequence[c.sequence_length]
    x = S.center_point() + 0.5 * (S.support_point(np.ones(c.n_x)) - S.center_point())
    res = c.step(x, 0)
    assert res.mode in ("mpc", "lqr"), res.status
    assert np.isfinite(res.u).all()
    # the default backend (the dense solver when built) applies the same certified KKT point
    default = Controller.load(built, time_budget=np.inf).step(x, 0)
    assert (default.mode, default.index) == (res.mode, res.index), default.status
    if res.mode == "mpc" and res.polished:
        assert default.polished and np.abs(default.u - res.u).max() <= 1e-8


def test_thesis_certificate_says_where_it_is_not_recursively_feasible(
    model_of: Callable[[str], Model],
) -> None:
    model = model_of("thesis_planar")
    design = make_design(model, "thesis")
    assert not design.handover.lqr_allowed
    notes = [n for n in design.certificate.notes if "not recursively feasible" in n]
    assert len(notes) == 1
    assert f"tick ≥ {(model.n_horizons - 1) * model.N}" in notes[0] and "fallback" in notes[0]
