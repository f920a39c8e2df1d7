"""Plotting: outlines are exact support points, figures are written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ccgmpc.design.model import build_model
from ccgmpc.design.spec import load_spec
from ccgmpc.plotting import (
    figure_sets,
    outline,
    plot_projection,
    plot_projection_3d,
    plot_trajectories,
    surface,
)
from ccgmpc.sets import CCG

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_ball_outline_lies_on_the_circle() -> None:
    centre = np.array([1.0, -2.0, 3.0, 0.5])
    Z = CCG.ball(2.5, 4, centre)
    pts = outline(Z, (1, 3), n_dirs=360)
    assert pts.shape == (360, 2)
    radii = np.linalg.norm(pts - centre[[1, 3]], axis=1)
    np.testing.assert_allclose(radii, 2.5, atol=1e-6)
    angles = np.unwrap(np.arctan2(*(pts - centre[[1, 3]]).T[::-1]))
    assert np.all(np.diff(angles) > 0), "points run counter-clockwise along the boundary"


def test_constrained_ball_outline_via_conic_support() -> None:
    """A ball written with an equality constraint goes through the conic path."""
    ball = CCG.ball(1.0, 2)
    Z = ball.intersect(CCG.ball(5.0, 2))
    assert Z.n_constraints > 0
    pts = outline(Z, (0, 1), n_dirs=24)
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), 1.0, atol=1e-6)


def test_box_outline_reaches_the_vertices() -> None:
    pts = outline(CCG.box([2.0, 1.0]), (0, 1), n_dirs=8)
    vertices = {tuple(p) for p in np.round(pts, 9)}
    assert {(2.0, 1.0), (-2.0, 1.0), (-2.0, -1.0), (2.0, -1.0)} <= vertices
    np.testing.assert_allclose(np.abs(pts / [2.0, 1.0]).max(axis=1), 1.0)


def test_acceleration_projection_is_round() -> None:
    m = build_model(load_spec(CONFIGS / "phantom4pro.yaml"))
    pts = outline(m.X, (6, 8), n_dirs=200)
    np.testing.assert_allclose(np.linalg.norm(pts - [0.0, 9.8], axis=1), 18 / 1.375, atol=1e-6)


def test_surface_on_sphere() -> None:
    pts = surface(CCG.ball(3.0, 3), (0, 1, 2), n_dirs=100)
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), 3.0, atol=1e-6)


def _drawn_figure(monkeypatch: pytest.MonkeyPatch) -> list[object]:
    """Collects every matplotlib Figure saved while the test runs."""
    from matplotlib.figure import Figure

    saved: list[object] = []
    original = Figure.savefig

    def keep(self: Figure, *args: object, **kwargs: object) -> None:
        saved.append(self)
        original(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    return saved


def assert_outline_is_the_boundary(xy: np.ndarray, Z: CCG, dims: tuple[int, int]) -> None:
    """Drawn points lie on the boundary of the projection: for l_k the direction that point k
    was computed for, l_kᵀp_k = h(l_k); and no point is outside: max_k lᵀp_k ≤ h(l) for all l."""
    from ccgmpc.sets import sphere_directions

    Zp = Z.project(dims)
    L = sphere_directions(2, len(xy))
    h = np.asarray(Zp.support(L))
    scale = 1.0 + np.abs(h).max()
    np.testing.assert_allclose(np.einsum("ij,ij->i", L, xy), h, atol=1e-6 * scale)
    assert np.all((xy @ L.T).max(axis=0) <= h + 1e-6 * scale)


@pytest.mark.parametrize("name", ["phantom4pro", "thesis_planar", "thesis_toy2d"])
def test_figure_sets_draws_the_sets(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, name: str
) -> None:
    from matplotlib.image import imread

    from ccgmpc.plotting import _panels

    saved = _drawn_figure(monkeypatch)
    m = build_model(load_spec(CONFIGS / f"{name}.yaml"))
    out = figure_sets(m, tmp_path / "sub" / f"{name}.png", n_dirs=60)
    assert out.read_bytes().startswith(PNG_MAGIC)
    (fig,) = saved
    panels = _panels(m)
    axes = fig.get_axes()
    assert len(axes) == len(panels)
    for ax, (title, Z, dims, names, _) in zip(axes, panels, strict=True):
        assert ax.get_title() == title and (ax.get_xlabel(), ax.get_ylabel()) == names
        xy = ax.get_lines()[0].get_xydata()[:-1]  # the closing point repeats the first
        assert xy.shape == (60, 2)
        assert_outline_is_the_boundary(xy, Z, dims)
    pixels = imread(out)
    width, height = fig.get_size_inches() * 110
    assert pixels.shape[:2] == (round(height), round(width))
    assert pixels[..., :3].std() > 0.05, "the image is not blank"


def test_projection_and_trajectories_on_one_axes(tmp_path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure()
    ax = fig.add_subplot(1, 2, 1)
    plot_projection(ax, [(CCG.box([2, 2]), "X", "C0"), (CCG.ball(1, 2), "U")], n_dirs=50)
    traj = np.column_stack([np.linspace(-1, 1, 20), np.sin(np.linspace(0, 3, 20))])
    plot_trajectories(ax, [traj, -traj], dims=(0, 1), label="runs", axis_labels=("x", "y"))
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["X", "U", "runs"]
    assert ax.get_xlabel() == "x"
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    plot_projection_3d(ax3, [(CCG.ball(1, 3, [0, 0, 1]), "A")], n_dirs=80)
    fig.savefig(tmp_path / "p.png")
    assert (tmp_path / "p.png").read_bytes().startswith(PNG_MAGIC)
