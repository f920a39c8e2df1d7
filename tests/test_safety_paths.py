"""Paths that refuse or warn, run on purpose: a compiled problem that disagrees with cvxpy,
a certificate with failed claims, and the figures the CLI writes on request (their plotted
data read back from the matplotlib Figure and checked against the sets' support functions)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from test_configs import ccg_constraints
from typer.testing import CliRunner

from ccgmpc.cli import app
from ccgmpc.data.certificate import Certificate, Claim
from ccgmpc.offline import compile as cc
from ccgmpc.offline.pipeline import BuildError, build
from ccgmpc.runtime import Controller
from ccgmpc.sets import CCG
from ccgmpc.sim.linear import start_state

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
TOY = CONFIGS / "thesis_toy2d.yaml"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def toy_cache(built: Callable[[str, str], Path]) -> Path:
    """The thesis-mode build of the 2-D toy spec (fractions of a second)."""
    return built(TOY.stem, "thesis")


def _corrupt(field: str, change: float) -> Callable[..., object]:
    """compile_problem with ``change`` added to the first entries of the problem's ``field``."""
    original = cc.compile_problem

    def compile_problem(*args: object, **kwargs: object) -> object:
        conic = original(*args, **kwargs)
        value = getattr(conic, field)
        bumped = value.copy()
        bumped[: conic.n_u * 4] += change
        return dataclasses.replace(conic, **{field: bumped})

    return compile_problem


@pytest.mark.parametrize(
    ("field", "change", "why"),
    [("q", 50.0, r"\|du\(0\)\| = "), ("b0", -5.0, r"disagrees with cvxpy|no feasible state")],
)
def test_build_refuses_conic_data_that_disagrees_with_cvxpy(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, field: str, change: float, why: str
) -> None:
    monkeypatch.setattr(cc, "compile_problem", _corrupt(field, change))
    with pytest.raises(BuildError, match=why) as err:
        build(TOY, "thesis", tmp_path)
    assert "\n" not in str(err.value)
    assert not list(tmp_path.glob("*.h5")), "nothing is written after a failed verification"


def test_build_command_reports_the_parity_failure_in_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(cc, "compile_problem", _corrupt("q", 50.0))
    result = CliRunner().invoke(
        app, ["build", str(TOY), "--mode", "thesis", "--cache-dir", str(tmp_path)]
    )
    assert result.exit_code == 2
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "disagrees with cvxpy" in errors[0]
    assert "Traceback" not in result.output


def test_not_certified_rendering_names_every_failed_claim() -> None:
    claims = (
        Claim.from_margin("spec.drift", "D_a ⊆ Ts·U", "vertex enumeration", -0.26),
        Claim.from_margin("terminal.rpi", "A_cl F ⊕ D ⊆ F", "support functions", -1e-3),
        Claim.from_margin("terminal.in_X", "F ⊆ X", "support functions", 0.4),
        Claim.from_margin("terminal.K_in_U", "−K F ⊆ U", "norm bound", -0.8),
    )
    cert = Certificate("thesis", "none", claims, ("thesis mode: no disturbance",))
    assert not cert.valid and not cert.robust
    assert cert.summary() == (
        "NOT CERTIFIED (thesis mode): failed spec.drift, terminal.rpi, terminal.K_in_U"
    )
    lines = cert.lines()
    assert lines[0] == cert.summary()
    marks = [line.split("]")[0].strip() for line in lines[1:5]]
    assert marks == ["[FAIL", "[FAIL", "[PASS", "[FAIL"]
    assert "margin -2.600e-01" in lines[1] and lines[-1] == "  note: thesis mode: no disturbance"
    assert Certificate.from_json(cert.to_json()) == cert


@pytest.fixture
def saved_figures(monkeypatch: pytest.MonkeyPatch) -> list[Figure]:
    """Every matplotlib Figure saved during the test (the file is still written)."""
    saved: list[Figure] = []
    original = Figure.savefig

    def savefig(self: Figure, *args: object, **kwargs: object) -> None:
        saved.append(self)
        original(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", savefig)
    return saved


def cvxpy_support(Z: CCG, dims: tuple[int, int]) -> Callable[[np.ndarray], float]:
    """l ↦ max lᵀ(G_P ξ + c_P) s.t. A ξ = b, ‖ξ_block‖ ≤ 1: the support function of the
    projection of Z on ``dims``, by cvxpy (one parametric problem for all directions)."""
    xi, direction = cp.Variable(Z.n_generators), cp.Parameter(2)
    G, c = Z.G[list(dims)], Z.c[list(dims)]
    problem = cp.Problem(cp.Maximize(direction @ (G @ xi + c)), ccg_constraints(Z, xi, 1.0))

    def h(value: np.ndarray) -> float:
        direction.value = value
        problem.solve(solver=cp.CLARABEL)
        return float(problem.value)

    return h


def assert_outline_of(line: Line2D, h: Callable[[np.ndarray], float]) -> None:
    """The plotted closed polygon is the outline of the convex set with support function h:
    in the eight directions at multiples of 45° (directions the outline samples) its extent
    is h, and in eight others it does not reach beyond h."""
    xy = np.asarray(line.get_xydata())
    assert len(xy) > 8 and np.array_equal(xy[0], xy[-1])
    for offset, exact in ((0.0, True), (0.37, False)):
        for t in (np.arange(8) + offset) * np.pi / 4:
            direction = np.array([np.cos(t), np.sin(t)])
            extent, bound = float((xy @ direction).max()), h(direction)
            tol = 1e-6 * max(1.0, abs(bound))
            assert extent <= bound + tol and (not exact or extent >= bound - tol), (t, extent)


POSITION_MAX, VELOCITY_MAX = (20.0, 15.0, 10.0), (10.0, 8.0, 6.0)
BOX = dict(zip(("x", "y", "z", "vx", "vy", "vz"), POSITION_MAX + VELOCITY_MAX, strict=True))
THRUST_CENTRE = {"ax": 0.0, "ay": 0.0, "az": 9.8}


def _box(half: np.ndarray) -> Callable[[np.ndarray], float]:
    return lambda d: float(half @ np.abs(d))


def _ball(radius: float, centre: np.ndarray) -> Callable[[np.ndarray], float]:
    return lambda d: float(radius * np.linalg.norm(d) + centre @ d)


def spec_support(title: str, names: tuple[str, str]) -> Callable[[np.ndarray], float]:
    """The support function of a panel's set in closed form from the spec's numbers."""
    if title == "U":
        return _ball(3 * 2 * np.pi / 1.375, np.zeros(2))
    if title == "D":
        return _box(np.array([0.2, 0.2]))
    if title == "X, acceleration":
        return _ball(18.0 / 1.375, np.array([THRUST_CENTRE[n] for n in names]))
    return _box(np.array([BOX[n] for n in names]))


def test_sets_command_plots_the_projections_of_X_U_D(
    tmp_path: Path, saved_figures: list[Figure]
) -> None:
    """Every panel of ``ccgmpc sets --plot`` is the outline of X, U or D projected on the
    coordinates its axis labels name, against support functions in closed form: boxes
    Σ wᵢ|lᵢ| (position, velocity, D = 0.2 box), the thrust ball r‖l‖ + cᵀl with
    r = Tmax/m = 18/1.375 and c = (0, 0, g = 9.8) (eq. 4.5), U the ball of r_U = T̃Ω/m =
    3·2π/1.375 (eq. 4.9).  The boxes differ per axis, so swapped axes would show."""
    text = (CONFIGS / "phantom4pro.yaml").read_text()
    for old, new in (("[20, 20, 20]", POSITION_MAX), ("[10, 10, 6]", VELOCITY_MAX)):
        assert old in text
        text = text.replace(old, str(list(new)))
    spec = tmp_path / "p4.yaml"
    spec.write_text(text)
    out = tmp_path / "figs" / "sets.png"
    result = CliRunner().invoke(app, ["sets", str(spec), "--plot", str(out)])
    assert result.exit_code == 0, result.output
    assert f"wrote {out}" in " ".join(result.output.split())
    assert "ρ(A_cl)" in result.output
    assert out.read_bytes().startswith(PNG_MAGIC)
    (fig,) = saved_figures
    titles = [ax.get_title() for ax in fig.axes]
    assert sorted(titles) == sorted(
        ["X, position"] * 2 + ["X, velocity"] * 2 + ["X, acceleration"] * 2 + ["U"] * 2 + ["D"]
    )
    for ax, title in zip(fig.axes, titles, strict=True):
        names = (ax.get_xlabel(), ax.get_ylabel())
        if title == "U":
            assert names[0] == "ux" and names[1] in ("uy", "uz")
        assert_outline_of(ax.lines[0], spec_support(title, names))


def test_run_command_plots_the_sequence_and_the_trajectory(
    tmp_path: Path, toy_cache: Path, saved_figures: list[Figure]
) -> None:
    """``ccgmpc run --plot``: the outlines of X_4 and X_0 against cvxpy's support function, and
    the plotted trajectory is the run's 7 states, which obey the toy's dynamics
    x⁺ = [[2, 1], [0, 2]] x + u with ‖u‖ ≤ 2 (configs/thesis_toy2d.yaml)."""
    out = tmp_path / "run.png"
    result = CliRunner().invoke(
        app, ["run", str(toy_cache), "--start", "interior", "--steps", "6", "--plot", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert f"wrote {out}" in " ".join(result.output.split())
    assert "constraint violations: 0" in result.output
    assert out.read_bytes().startswith(PNG_MAGIC)
    c = Controller.load(toy_cache)
    ((ax,),) = [fig.axes for fig in saved_figures]
    lines = {line.get_label(): line for line in ax.lines}
    assert {"X_4", "X_0", "trajectory"} <= set(lines)
    for j in (4, 0):
        assert_outline_of(lines[f"X_{j}"], cvxpy_support(c.sequence[j], (0, 1)))
    states = np.asarray(lines["trajectory"].get_xydata())
    assert states.shape == (7, 2)
    assert np.array_equal(states[0], start_state(c, "interior", 0))
    inputs = states[1:] - states[:-1] @ np.array([[2.0, 1.0], [0.0, 2.0]]).T
    assert (np.linalg.norm(inputs, axis=1) <= 2 + 1e-6).all()
    assert np.linalg.norm(states[-1]) < 1e-2 * np.linalg.norm(states[0])  # regulated
