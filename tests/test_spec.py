"""Spec validation: every bad spec gives one line naming the field and the fix."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from ccgmpc.cli import app
from ccgmpc.design.spec import SpecError, load_spec, parse_spec, spec_from_dict

CONFIGS = Path(__file__).resolve().parents[1] / "configs"

GOOD: dict[str, Any] = {
    "system": {"kind": "triple_integrator", "axes": 3},
    "vehicle": {
        "mass": 1.375,
        "max_thrust": 18.0,
        "rate_thrust": 3.0,
        "max_rate": "2*pi",
        "position_max": [20, 20, 20],
        "velocity_max": [10, 10, 6],
    },
    "controller": {
        "Ts": 0.1,
        "N": 4,
        "n_horizons": 3,
        "Q": [1000, 1000, 1000, 100, 100, 100, 10, 10, 10],
        "R": [0.1, 0.1, 0.1],
    },
    "disturbance": {"Dmax": 0.2},
}

LINEAR: dict[str, Any] = {
    "system": {
        "kind": "linear",
        "A": [[2, 1], [0, 2]],
        "B": [[1, 0], [0, 1]],
        "X": {"box": {"half_widths": 20}},
        "U": {"ball": {"radius": 2}},
        "D": "none",
        "terminal": {"ball": {"radius": 0.001}},
    },
    "controller": {"Ts": 1.0, "N": 4, "n_horizons": 1, "Q": [1, 1], "R": [1, 1]},
}


def _with(base: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    """Copy of ``base`` with the dotted ``path`` set to ``value`` (``...`` deletes it)."""
    data = copy.deepcopy(base)
    *parents, last = path.split(".")
    node = data
    for key in parents:
        node = node[key]
    if value is ...:
        del node[last]
    else:
        node[last] = value
    return data


# (base, dotted path, new value, expected start of the message, expected words in it)
BAD = [
    (GOOD, "vehicle.mass", ..., "vehicle.mass: missing", "add mass"),
    (GOOD, "controller.Ts", ..., "controller.Ts: missing", "add Ts"),
    (GOOD, "controller.foo", 1, "controller.foo: unknown field", "remove it"),
    (GOOD, "vehicle.colour", "red", "vehicle.colour: unknown field", "max_thrust"),
    (GOOD, "extra", 1, "extra: unknown field", "allowed: controller, disturbance"),
    (GOOD, "system.kind", "quadcopter", "system.kind: unknown kind 'quadcopter'", "linear"),
    (GOOD, "system.kind", ..., "system.kind: missing", "triple_integrator"),
    (GOOD, "system.axes", 4, "system.axes: must be 2 or 3, got 4", "use 2 or 3"),
    (GOOD, "vehicle.mass", 0.0, "vehicle.mass: 0 kg is outside [0.01, 1000] kg", "10 g"),
    (GOOD, "vehicle.mass", -1.0, "vehicle.mass: -1 kg is outside", "use a value in"),
    (GOOD, "controller.Ts", 0, "controller.Ts: 0 s is outside [0.0001, 10] s", "sampling"),
    (GOOD, "controller.Ts", float("inf"), "controller.Ts: must be a finite number", "inf"),
    (GOOD, "controller.Ts", "fast", "controller.Ts: expected a number, got 'fast'", "number"),
    (
        GOOD,
        "vehicle.max_thrust",
        12.0,
        "vehicle.max_thrust: 12.0 N cannot hover a 1.375 kg vehicle "
        "(needs > m·g = 13.48 N); raise max_thrust",
        "raise max_thrust",
    ),
    (GOOD, "vehicle.max_thrust", 13.475, "vehicle.max_thrust:", "cannot hover"),
    (GOOD, "controller.N", 0, "controller.N: must be ≥ 1, got 0", "≥ 1"),
    (GOOD, "controller.n_horizons", -2, "controller.n_horizons: must be ≥ 1, got -2", "≥ 1"),
    (GOOD, "controller.N", 2.5, "controller.N: expected an integer, got 2.5", "integer"),
    (
        GOOD,
        "controller.Q",
        [1000, 1000, 1000, 100, -100, 100, 10, 10, 10],
        "controller.Q: is not positive semidefinite",
        "positive semidefinite",
    ),
    (GOOD, "controller.R", [0.1, 0.0, 0.1], "controller.R: is not positive definite", "definite"),
    (
        GOOD,
        "controller.R",
        [[1, 2, 0], [0, 1, 0], [0, 0, 1]],
        "controller.R: is not symmetric",
        "symmetric",
    ),
    (GOOD, "controller.Q", [1, 1, 1], "controller.Q: must be 9×9, got 3×3", "9 diagonal"),
    (GOOD, "controller.R", [[1, 0], [0, 1]], "controller.R: must be 3×3, got 2×2", "3×3"),
    (GOOD, "controller.Q", [[1, "a"]], "controller.Q[0][1]: expected a number", "number"),
    (GOOD, "vehicle.rate_thrust", 20.0, "vehicle.rate_thrust: 20.0 N exceeds max_thrust", "lower"),
    (GOOD, "disturbance.Dmax", -1.0, "disturbance.Dmax: -1 is outside [0, 1000]", "value in"),
    (
        GOOD,
        "disturbance.Dmax",
        [0.1, -0.2, 0.1],
        "disturbance.Dmax[1]: -0.2 is outside [0, 1000]",
        "use a value in",
    ),
    (GOOD, "disturbance.Dmax", [0.1, 0.2], "disturbance.Dmax: has 2 entries for 3 axes", "give"),
    (GOOD, "disturbance", ..., "disturbance: missing", "Dmax"),
    (GOOD, "vehicle", ..., "vehicle: missing", "add a vehicle section"),
    (GOOD, "vehicle.position_max", [20, 20], "vehicle.position_max: has 2 entries", "give 3"),
    (GOOD, "vehicle.max_rate", "fast", "vehicle.max_rate: expected a number", "number"),
    (GOOD, "controller", "fast", "controller: expected a mapping, got 'fast'", "mapping"),
    (LINEAR, "system.A", [[2, 1], [0]], "system.A: must be a non-empty square matrix", "n rows"),
    (LINEAR, "system.B", [[1, 0]], "system.B: must be a 2×m matrix", "give 2 rows"),
    (
        LINEAR,
        "system.U",
        {"box": {"half_widths": [1, 1, 1]}},
        "system.U.box.half_widths: has 3 entries but B has 2 columns",
        "give 2 entries",
    ),
    (
        LINEAR,
        "system.X",
        {"ball": {"radius": 1, "center": [0, 0, 0]}},
        "system.X.ball.center: has 3 entries but A has 2 rows",
        "give 2",
    ),
    (
        LINEAR,
        "system.X",
        {"box": {"half_widths": 1}, "ball": {"radius": 1}},
        "system.X: give exactly one",
        "box",
    ),
    (
        LINEAR,
        "system.U",
        {"ball": {"radius": -1}},
        "system.U.ball.radius: -1 is outside [0, 1e6]",
        "ill-conditioned",
    ),
    (LINEAR, "system.foo", 1, "system.foo: unknown field", "terminal"),
    (LINEAR, "system.X", ..., "system.X: missing", "add X"),
    (
        LINEAR,
        "disturbance",
        {"Dmax": 1.0},
        "disturbance: only used by system.kind triple",
        "remove",
    ),
    (LINEAR, "controller.Q", [1, 1, 1], "controller.Q: must be 2×2, got 3×3", "2 diagonal"),
]


@pytest.mark.parametrize(("base", "path", "value", "start", "words"), BAD)
def test_bad_spec_one_line_message(
    base: dict[str, Any], path: str, value: Any, start: str, words: str
) -> None:
    with pytest.raises(SpecError) as info:
        parse_spec(yaml.safe_dump(_with(base, path, value), allow_unicode=True), "bad")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(start), message
    assert words in message, message
    assert "; " in message, "a fix hint follows the problem"


@pytest.mark.parametrize(("base", "path", "value", "start", "words"), BAD[::4])
def test_bad_spec_through_cli(
    tmp_path: Path, base: dict[str, Any], path: str, value: Any, start: str, words: str
) -> None:
    spec = tmp_path / "bad.yaml"
    spec.write_text(yaml.safe_dump(_with(base, path, value), allow_unicode=True), encoding="utf-8")
    result = CliRunner().invoke(app, ["sets", str(spec)])
    assert result.exit_code == 2
    assert result.stderr.strip().startswith(f"error: {start}")
    assert len(result.stderr.strip().splitlines()) == 1
    assert "Traceback" not in result.output + result.stderr


def test_missing_file_and_bad_yaml(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match="cannot read the file"):
        load_spec(tmp_path / "nope.yaml")
    with pytest.raises(SpecError, match=r"^broken: not valid YAML at line 1"):
        parse_spec("system: {kind: [", "broken")
    with pytest.raises(SpecError, match="expected a mapping of sections"):
        parse_spec("- 1\n- 2\n", "list")
    result = CliRunner().invoke(app, ["sets", str(tmp_path / "nope.yaml")])
    assert result.exit_code == 2
    assert result.stderr.startswith("error: ")
    assert "Traceback" not in result.output


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.yaml")), ids=lambda p: p.stem)
def test_bundled_configs_load(path: Path) -> None:
    spec = load_spec(path)
    assert spec.name == path.stem


def test_expected_config_set() -> None:
    names = {p.stem for p in CONFIGS.glob("*.yaml")}
    assert {"phantom4pro", "thesis_phantom", "thesis_planar", "thesis_toy2d"} <= names


def test_values_are_read() -> None:
    spec = spec_from_dict({"name": "good", **GOOD})
    assert spec.vehicle is not None and spec.disturbance is not None
    assert spec.vehicle.max_rate == pytest.approx(2 * np.pi)
    assert spec.vehicle.g == 9.8
    assert spec.disturbance.Dmax == [0.2]
    assert np.allclose(spec.controller.Q, np.diag(GOOD["controller"]["Q"]))
    full = _with(GOOD, "controller.R", np.diag([0.1, 0.2, 0.3]).tolist())
    assert np.allclose(spec_from_dict({"name": "f", **full}).controller.R, np.diag([0.1, 0.2, 0.3]))


def test_name_defaults_to_file_stem_unless_given() -> None:
    assert parse_spec(yaml.safe_dump(GOOD), "stem").name == "stem"
    assert parse_spec(yaml.safe_dump({**GOOD, "name": "mine"}), "stem").name == "mine"


def test_angle_text_forms() -> None:
    for text, value in (("pi", np.pi), ("2pi", 2 * np.pi), ("0.5*pi", np.pi / 2), (3.0, 3.0)):
        data = _with(GOOD, "vehicle.max_rate", text)
        vehicle = spec_from_dict({"name": "a", **data}).vehicle
        assert vehicle is not None and vehicle.max_rate == pytest.approx(value)
