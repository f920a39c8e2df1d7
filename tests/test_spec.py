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


# ---------------------------------------------------------------------------- issue 11, item 4
PHANTOM = (CONFIGS / "phantom4pro.yaml").read_text(encoding="utf-8")
TOY = (CONFIGS / "thesis_toy2d.yaml").read_text(encoding="utf-8")
Q9 = "Q: [1000, 1000, 1000, 100, 100, 100, 10, 10, 10]"


def _edit(base: str, old: str, new: str) -> bytes:
    assert old in base, old
    return base.replace(old, new).encode("utf-8")


# (id, file bytes, expected start of the message after "error: ", words in it); the file is
# named bad.yaml, so a problem with the whole document is reported under "bad".
HOSTILE: list[tuple[str, bytes, str, str]] = [
    # 19 inputs that gave tracebacks
    (
        "Ts-huge",
        _edit(PHANTOM, "Ts: 0.1", "Ts: 1e300"),
        "controller.Ts: 1e300 s is outside",
        "10 s",
    ),
    ("Ts-tiny", _edit(PHANTOM, "Ts: 0.1", "Ts: 1e-300"), "controller.Ts: 1e-300 s is", "10 kHz"),
    ("Q-zero", _edit(PHANTOM, Q9, "Q: 0"), "controller.Q: must be 9×9, got 1×1", "9 diagonal"),
    (
        "Q-all-zero",
        _edit(PHANTOM, Q9, "Q: [0, 0, 0, 0, 0, 0, 0, 0, 0]"),
        "controller.Q: the LQR u = −K x does not stabilise",
        "weight every unstable",
    ),
    (
        "velocity-zero",
        _edit(PHANTOM, "velocity_max: [10, 10, 6]", "velocity_max: [0, 10, 6]"),
        "vehicle.velocity_max[0]: 0 m/s is outside",
        "1 mm/s",
    ),
    (
        "position-zero",
        _edit(PHANTOM, "position_max: [20, 20, 20]", "position_max: 0"),
        "vehicle.position_max: 0 m is outside",
        "flight volume",
    ),
    (
        "X-zero",
        _edit(TOY, "X: {box: {half_widths: 20}}", "X: {box: {half_widths: 0}}"),
        "system.X.box.half_widths: 0 is below 1e-6",
        "interior",
    ),
    (
        "U-zero",
        _edit(TOY, "U: {ball: {radius: 2}}", "U: {ball: {radius: 0}}"),
        "system.U.ball.radius: 0 is below 1e-6",
        "interior",
    ),
    ("mass-tiny", _edit(PHANTOM, "mass: 1.375", "mass: 1e-9"), "vehicle.mass: 1e-9 kg is", "10 g"),
    (
        "max_rate-huge",
        _edit(PHANTOM, "max_rate: 2*pi", "max_rate: 1e12"),
        "vehicle.max_rate: 1e12 rad/s is outside",
        "not physical",
    ),
    (
        "thrust-to-weight",
        _edit(PHANTOM, "mass: 1.375", "mass: 0.05"),
        "vehicle.max_thrust: gives a thrust-to-weight ratio",
        "units",
    ),
    ("nesting-5000", ("a: " + "[" * 5000 + "]" * 5000).encode(), "bad: nested deeper than", "16"),
    (
        "Q-2-million",
        _edit(PHANTOM, Q9, "Q: [" + ", ".join(["1"] * 2_000_000) + "]"),
        "bad: larger than 65536 bytes",
        "right file",
    ),
    (
        "Q-list-too-long",
        _edit(PHANTOM, Q9, "Q: [" + ", ".join(["1"] * 5000) + "]"),
        "controller.Q: has 5000 entries, more than 20",
        "at most 20 states",
    ),
    (
        "name-5000",
        ("name: " + "x" * 5000 + "\n" + PHANTOM).encode(),
        "name: 'xxx",
        "1 to 100 characters",
    ),
    ("binary", bytes(range(256)) * 4, "bad: contains NUL bytes", "UTF-8"),
    ("latin-1", PHANTOM.encode("utf-8").replace(b"kg", b"kg \xb1"), "bad: is not UTF-8", "UTF-8"),
    ("utf-16", PHANTOM.encode("utf-16"), "bad: is UTF-16 text, not UTF-8", "save the file"),
    ("utf-16-le", PHANTOM.encode("utf-16-le"), "bad: contains NUL bytes", "UTF-8"),
    (
        "control-char",
        PHANTOM.replace("kg", "kg\x07").encode(),
        "bad: contains the non-print",
        "U+0007",
    ),
    # 3 that ran for minutes
    ("N-1000", _edit(PHANTOM, "N: 4", "N: 1000"), "controller.N: must be ≤ 50, got 1000", "≤ 50"),
    (
        "Nc-1000",
        _edit(PHANTOM, "n_horizons: 3", "Nc: 1000"),
        "controller.Nc: renamed to n_horizons",
        "write n_horizons",
    ),
    (
        "n_horizons-1000",
        _edit(PHANTOM, "n_horizons: 3", "n_horizons: 1000"),
        "controller.n_horizons: must be ≤ 50, got 1000",
        "≤ 50",
    ),
    (
        "sequence-too-long",
        _edit(PHANTOM, "n_horizons: 3", "n_horizons: 11"),
        "controller.n_horizons: N·n_horizons = 4·11 = 44 exceeds 40",
        "≤ 40",
    ),
    # 4 wrongly accepted
    (
        "mass-true",
        _edit(PHANTOM, "mass: 1.375", "mass: true"),
        "vehicle.mass: expected a number, got the boolean True",
        "write a number",
    ),
    (
        "Q-boolean",
        _edit(PHANTOM, Q9, "Q: [1000, 1000, 1000, true, 100, 100, 10, 10, 10]"),
        "controller.Q[3]: expected a number, got the boolean True",
        "write a number",
    ),
    (
        "Q-boolean-scalar",
        _edit(PHANTOM, Q9, "Q: false"),
        "controller.Q: expected a number, got the boolean False",
        "write a number",
    ),
    (
        "mass-duplicate",
        _edit(PHANTOM, "mass: 1.375", "mass: 1.375\n  mass: 2.0"),
        "bad: duplicate key 'mass' (first given at line 14) at line 15",
        "keep one",
    ),
    (
        "position-1e300",
        _edit(PHANTOM, "position_max: [20, 20, 20]", "position_max: [1e300, 20, 20]"),
        "vehicle.position_max[0]: 1e300 m is outside [0.001, 1e5] m",
        "100 km",
    ),
    # YAML 1.1 leftovers: yes is a string under YAML 1.2; aliases are refused
    ("g-yes", _edit(PHANTOM, "g: 9.8", "g: yes"), "vehicle.g: expected a number, got 'yes'", "a"),
    (
        "alias",
        _edit(PHANTOM, "velocity_max: [10, 10, 6]", "velocity_max: *v"),
        "bad: anchors and aliases (*name) are not supported at line 19",
        "write the values out",
    ),
    (
        "anchor-alias",
        _edit(PHANTOM, "position_max: [20, 20, 20]", "position_max: &p [20, 20, 20]\n  g: *p"),
        "bad: anchors and aliases (*name) are not supported",
        "write the values out",
    ),
    # a message never contradicts itself
    (
        "Q-ragged",
        _edit(PHANTOM, Q9, "Q: [" + ", ".join(["[1, 0, 0, 0, 0, 0, 0, 0, 0]"] * 8 + ["[1]"]) + "]"),
        "controller.Q: is ragged: its 9 rows have lengths [9, 9, 9, 9, 9, 9, 9, 9, 1]",
        "9 rows of 9",
    ),
    # more hostile values
    ("key-not-text", (PHANTOM + "\n1: 2\n").encode(), "bad: the key 1 is not text", "text"),
    (
        "number-as-text",
        _edit(PHANTOM, "Dmax: 0.2", "Dmax: '0.2'"),
        "disturbance.Dmax: expected a number or a list of numbers, got '0.2'",
        "write numbers",
    ),
    (
        "Q-nan",
        _edit(PHANTOM, Q9, "Q: [.nan, 1, 1, 1, 1, 1, 1, 1, 1]"),
        "controller.Q[0]: must be a",
        "finite",
    ),
    (
        "mass-inf",
        _edit(PHANTOM, "mass: 1.375", "mass: .inf"),
        "vehicle.mass: must be a finite",
        "finite",
    ),
    (
        "Ts-overflow",
        _edit(PHANTOM, "Ts: 0.1", "Ts: 1e400"),
        "controller.Ts: must be a finite",
        "finite",
    ),
    (
        "N-float",
        _edit(PHANTOM, "N: 4", "N: 1e2"),
        "controller.N: expected an integer, got 100.0",
        "integer",
    ),
    (
        "python-tag",
        _edit(PHANTOM, "mass: 1.375", "mass: !!python/object:os.system ls"),
        "bad: not valid YAML at line 14",
        "syntax",
    ),
    ("empty-file", b"", "bad: expected a mapping of sections, got None", "system:"),
    # the new fields
    (
        "disturbance-both",
        _edit(PHANTOM, "Dmax: 0.2", "Dmax: 0.2\n  box: {position: 0.01}"),
        "disturbance: give exactly one of Dmax or box",
        "box",
    ),
    (
        "disturbance-box-length",
        _edit(PHANTOM, "Dmax: 0.2", "box: {velocity: [0.1, 0.1]}"),
        "disturbance.box.velocity: has 2 entries for 3 axes",
        "one number or 3",
    ),
    (
        "terminal_terms-0",
        _edit(PHANTOM, "R: [0.1, 0.1, 0.1]", "R: [0.1, 0.1, 0.1]\n  terminal_terms: 0"),
        "controller.terminal_terms: must be ≥ 1, got 0",
        "≥ 1",
    ),
]


def _write(tmp_path: Path, content: bytes) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    return path


@pytest.mark.parametrize(
    ("content", "start", "words"), [r[1:] for r in HOSTILE], ids=[r[0] for r in HOSTILE]
)
def test_hostile_spec_through_load_spec(
    tmp_path: Path, content: bytes, start: str, words: str
) -> None:
    from ccgmpc.design.model import build_model

    with pytest.raises(SpecError) as info:
        build_model(load_spec(_write(tmp_path, content)))
    message = str(info.value)
    assert "\n" not in message and len(message) < 400
    assert message.startswith(start), message
    assert words in message.split("; ", 1)[1] or words in message, message


@pytest.mark.parametrize(
    ("content", "start"), [r[1:3] for r in HOSTILE], ids=[r[0] for r in HOSTILE]
)
def test_hostile_spec_through_build_cli(tmp_path: Path, content: bytes, start: str) -> None:
    spec = _write(tmp_path, content)
    result = CliRunner().invoke(app, ["build", str(spec), "--cache-dir", str(tmp_path / "c")])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {start}"), result.stderr
    assert "Traceback" not in result.output + result.stderr
    assert not (tmp_path / "c").exists() or not any((tmp_path / "c").iterdir())


def test_yaml_1_2_numbers_are_numbers() -> None:
    text = PHANTOM.replace("Dmax: 0.2", "Dmax: 2e-1").replace(
        Q9, "Q: [1e3, 1e3, 1e3, 1e2, 1e2, 1e2, 1E1, 10, +1e1]"
    )
    spec = parse_spec(text.replace("N: 4", "N: 0o4"), "yaml12")
    assert spec.disturbance is not None and spec.disturbance.Dmax == [0.2]
    assert np.diag(spec.controller.Q).tolist() == [1000.0] * 3 + [100.0] * 3 + [10.0] * 3
    assert spec.controller.N == 4
    assert parse_spec(PHANTOM.replace("N: 4", "N: 010"), "decimal").controller.N == 10
    reference = load_spec(CONFIGS / "phantom4pro.yaml")
    assert spec.model_dump(exclude={"name", "controller"}) == reference.model_dump(
        exclude={"name", "controller"}
    )


def test_every_bound_is_reachable_and_reasoned() -> None:
    """Just inside each bound is accepted, just outside is refused with a reason in brackets."""
    cases = [
        ("controller.Ts", 1e-4, 10.0),
        ("vehicle.mass", 0.9, 1.8),  # the hover and thrust-to-weight checks bind first
        ("vehicle.max_rate", 1e-3, 100.0),
        ("vehicle.g", 0.1, 30.0),
    ]
    boxed = _with(GOOD, "vehicle.acceleration_box", [5.0, 5.0, 5.0])  # no thrust-to-weight check
    for path, low, high in cases:
        for value in (low, high):
            spec_from_dict({"name": "ok", **_with(boxed, path, value)})
    for path, value in (
        ("controller.Ts", 10.01),
        ("vehicle.max_rate", 100.5),
        ("vehicle.g", 30.5),
        ("vehicle.mass", 1000.5),
        ("controller.N", 51),
    ):
        with pytest.raises(SpecError) as info:
            spec_from_dict({"name": "x", **_with(GOOD, path, value)})
        assert str(info.value).startswith(f"{path}: "), info.value
    with pytest.raises(SpecError, match=r"^controller\.n_horizons: N·n_horizons = 20·3 = 60"):
        spec_from_dict({"name": "x", **_with(GOOD, "controller.N", 20)})
    spec_from_dict(
        {"name": "x", **_with(_with(GOOD, "controller.N", 20), "controller.n_horizons", 2)}
    )


def test_disturbance_box_and_terminal_terms_are_read() -> None:
    data = _with(GOOD, "disturbance", {"box": {"position": 0.01, "velocity": [0.02, 0.02, 0.03]}})
    spec = spec_from_dict({"name": "box", **_with(data, "controller.terminal_terms", 3)})
    assert spec.disturbance is not None and spec.disturbance.Dmax is None
    np.testing.assert_array_equal(
        spec.disturbance.half_widths(3), [0.01] * 3 + [0.02, 0.02, 0.03] + [0.0] * 3
    )
    assert spec.controller.terminal_terms == 3
    assert spec_from_dict({"name": "g", **GOOD}).controller.terminal_terms is None


def test_spec_errors_serve_any_schema() -> None:
    """The loader and translator know nothing of vehicles: a small mission-like schema."""
    from typing import Annotated, Literal

    from pydantic import BaseModel, ConfigDict, Field

    from ccgmpc.data.documents import (
        FieldError,
        bounded,
        load_yaml_document,
        validate_document,
    )

    class Strict(BaseModel):
        model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

    class Hover(Strict):
        kind: Literal["hover"]
        seconds: Annotated[float, bounded(0.0, 600.0, "s", "a battery lasts minutes")]

    class Goto(Strict):
        kind: Literal["goto"]
        at: list[float]

    class Mission(Strict):
        name: str
        legs: list[Annotated[Hover | Goto, Field(discriminator="kind")]]

    class MissionError(FieldError):
        pass

    def check(text: str) -> str:
        with pytest.raises(MissionError) as info:
            data = load_yaml_document(text, name="m", error_cls=MissionError)
            validate_document(
                Mission, data, MissionError, name="m", sections="write legs:",
                renamed={"steps": "legs"},
            )  # fmt: skip
        return str(info.value)

    assert check("legs: [{kind: hover, seconds: 1e4}]").startswith(
        "legs[0].seconds: 1e4 s is outside [0, 600] s (a battery lasts minutes)"
    )
    assert check("legs: [{kind: jump}]") == (
        "legs[0].kind: unknown kind 'jump'; use one of hover, goto"
    )
    assert check("legs: [{kind: goto, at: [1, true]}]").startswith(
        "legs[0].at[1]: expected a number, got the boolean True"
    )
    assert check("steps: []") == "steps: renamed to legs; write legs: instead"
    assert check("- 1") == "m: expected a mapping of sections, got [1]; write legs:"
    assert check("legs: []\nlegs: []").startswith("m: duplicate key 'legs'")
    data = load_yaml_document("legs: [{kind: hover, seconds: 2e1}]", name="m")
    mission = validate_document(Mission, data, MissionError, name="m", sections="")
    assert mission.name == "m" and mission.legs[0].seconds == 20.0  # type: ignore[union-attr]
