"""The verdict "a robust design exists" along rays of disturbance boxes t·D₀.

If a design exists for t·D₀ it must exist for every smaller t: the bisection of
the largest admissible disturbance relies on it.  Two regression rays
(docs/design.md, "Robust backward step"):

* ``shrink``: before the margin μ of the Γ program (and the retry of k) its
  feasibility error refused t = 1.0 ("a generator would shrink by 1.000 > 1") while
  t = 1.1 was accepted; the retry alone now hides this, so the last test checks μ on
  the sequence itself;
* ``terminal k``: the smallest admissible k of Ω_k (7 at t = 0.5, 8 at 0.55) gave no
  sequence at t = 0.5 while k = 8 did, so t = 0.5 was refused between two accepted
  boxes until the designer tried the next admissible k.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from ccgmpc.design import invariance
from ccgmpc.design.designer import SOLVER_MARGIN, NoRobustDesign, make_design
from ccgmpc.design.model import build_model
from ccgmpc.design.reachability import robust_sequence
from ccgmpc.design.spec import spec_from_dict
from ccgmpc.design.thrust import thrust_floor

RAYS = {
    "shrink": (
        {"position": 0.01, "velocity": 0.02, "acceleration": 0.2},
        (0.9, 1.0, 1.1, 1.4),
    ),
    "terminal k": ({"position": 0.03, "velocity": 0.04, "acceleration": 0.3}, (0.45, 0.5, 0.55)),
}


def _spec(configs: Path, ray: dict[str, float], t: float) -> dict[str, Any]:
    data = yaml.safe_load((configs / "phantom4pro.yaml").read_text())
    data["name"] = f"ray-{t:g}"
    data["disturbance"] = {"box": {q: [t * h] for q, h in ray.items()}}
    return data


def _design_exists(configs: Path, ray: dict[str, float], t: float) -> bool:
    try:
        make_design(build_model(spec_from_dict(_spec(configs, ray, t))), "robust")
    except NoRobustDesign:
        return False
    return True


@pytest.fixture(scope="module", params=sorted(RAYS))
def verdicts(request: pytest.FixtureRequest, configs: Path) -> tuple[str, dict[float, bool]]:
    ray, grid = RAYS[request.param]
    return request.param, {t: _design_exists(configs, ray, t) for t in grid}


def test_verdict_is_monotone_along_the_ray(verdicts: tuple[str, dict[float, bool]]) -> None:
    """Once refused, refused for every larger box on the grid."""
    values = list(verdicts[1].values())
    first_refusal = values.index(False) if False in values else len(values)
    assert values == [True] * first_refusal + [False] * (len(values) - first_refusal)


def test_the_regression_boxes_are_accepted_and_the_grid_is_not_vacuous(
    verdicts: tuple[str, dict[float, bool]],
) -> None:
    """Accepted at the regression point; on the shrink ray refused at 1.4 as well."""
    name, by_t = verdicts
    if name == "shrink":
        assert by_t[1.0] and not by_t[1.4]
    else:
        assert by_t[0.5]


def test_a_shrink_filled_to_the_limit_is_not_refused(configs: Path) -> None:
    """The sequence itself, without the designer's retry of k: on the terminal-k ray at
    t = 0.3 the Γ program fills a shrink to the limit (max shrink within 1e-6 of 1), which
    its ~1e-9 feasibility error pushed past 1 ("1.000 > 1") before the margin μ."""
    model = build_model(spec_from_dict(_spec(configs, RAYS["terminal k"][0], 0.3)))
    term = invariance.admissible_certified_rpi(
        model.A_cl, model.P, model.K, model.X, model.U, model.D
    )
    steps = model.N * model.n_horizons
    floors = thrust_floor(model)
    rs = robust_sequence(
        model.A, model.B, model.X, model.U, model.D, term.set, steps, SOLVER_MARGIN, floors
    )
    assert 1 - 1e-6 <= max(rs.max_shrink) <= 1
