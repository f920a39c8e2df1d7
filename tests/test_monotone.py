"""The verdict "a robust design exists" along a ray of disturbance boxes t·D₀.

If a design exists for t·D₀ it must exist for every smaller t: the bisection of
the largest admissible disturbance relies on it.  The ray below is the
regression case of the Γ program's feasibility error (docs/design.md, "Robust
backward step"): before the margin μ, t = 1.0 was refused ("a generator would
shrink by 1.000 > 1") while t = 1.1 was accepted.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from ccgmpc.design.designer import NoRobustDesign, make_design
from ccgmpc.design.model import build_model
from ccgmpc.design.spec import spec_from_dict

RAY = {"position": 0.01, "velocity": 0.02, "acceleration": 0.2}
GRID = (0.9, 1.0, 1.1, 1.2, 1.4)


def _spec(configs: Path, t: float) -> dict[str, Any]:
    data = yaml.safe_load((configs / "phantom4pro.yaml").read_text())
    data["name"] = f"ray-{t:g}"
    data["disturbance"] = {"box": {q: [t * h] for q, h in RAY.items()}}
    return data


def _design_exists(configs: Path, t: float) -> bool:
    try:
        make_design(build_model(spec_from_dict(_spec(configs, t))), "robust")
    except NoRobustDesign:
        return False
    return True


@pytest.fixture(scope="module")
def verdicts(configs: Path) -> list[bool]:
    return [_design_exists(configs, t) for t in GRID]


def test_verdict_is_monotone_along_the_ray(verdicts: list[bool]) -> None:
    """Once refused, refused for every larger box on the grid."""
    first_refusal = verdicts.index(False) if False in verdicts else len(verdicts)
    assert verdicts == [True] * first_refusal + [False] * (len(verdicts) - first_refusal)


def test_the_ray_crosses_the_boundary(verdicts: list[bool]) -> None:
    """The grid is not vacuous: accepted at the regression point t = 1.0, refused at 1.4."""
    assert verdicts[GRID.index(1.0)]
    assert not verdicts[GRID.index(1.4)]
