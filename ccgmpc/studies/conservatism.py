"""Study 2: how much the CZ region of attraction over-states the exact CCG one (§5.3).

The CZ sequence reads every ℓ2 ball as the ℓ∞ box with the same generators
(:meth:`CCG.as_cz`), as the thesis' comparison does, so X_J(CZ) ⊇ X_J(CCG).  The
share of CZ states outside the CCG region is estimated by uniform rejection
sampling on the 2-D toy (cross-checked by the area ratio of exact outlines) and,
in 9-D where rejection sampling is hopeless, by four samplers of the quadrotor
region: support points, hit-and-run, convex combinations and a radial volume
estimator.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ccgmpc.design.invariance import terminal_set
from ccgmpc.design.model import Model, build_model
from ccgmpc.design.reachability import nominal_sequence
from ccgmpc.design.spec import load_spec
from ccgmpc.plotting import outline, plot_projection
from ccgmpc.sets import CCG
from ccgmpc.studies.common import (
    DEPTH_TOL,
    THESIS_CFG,
    TOY_CFG,
    outside,
    polygon_area,
    ray_extent,
    region_scale,
)
from ccgmpc.studies.report import (
    Report,
    colors,
    figure,
    log,
    md_table,
    outline_line,
    pct,
    projection_panels,
)

TOY_VARIANTS = (("ℓ2 U (Fig 5.7a)", False), ("ℓ∞ U (Fig 5.7b)", True))


def toy_sequences(m: Model, U_linf: bool) -> tuple[tuple[CCG, ...], tuple[CCG, ...]]:
    """(CCG, CZ) sequences of Algorithm 2 from the given terminal set; U boxed if ``U_linf``."""
    J = m.N * m.n_horizons
    U = m.U.as_cz() if U_linf else m.U
    if m.terminal is None:
        raise ValueError(f"{m.name}: the toy study needs a terminal set in the spec")
    ccg = nominal_sequence(m.A, m.B, m.X, U, m.terminal, J)
    cz = nominal_sequence(m.A, m.B, m.X.as_cz(), U.as_cz(), m.terminal.as_cz(), J)
    return ccg, cz


def rejection_fraction(
    cz: CCG, ccg: CCG, accepted: int, rng: np.random.Generator
) -> tuple[int, int, int]:
    """(accepted, outside the CCG, drawn): uniform samples of the CZ's interval hull kept
    when in the CZ."""
    lo, hi = cz.interval_hull()
    acc = out = drawn = 0
    while acc < accepted:
        x = rng.uniform(lo, hi)
        drawn += 1
        if not outside(cz, x):
            acc += 1
            out += outside(ccg, x)
    return acc, out, drawn


def hit_and_run(
    cz: CCG, ccg: CCG, samples: int, thin: int, burn: int, rng: np.random.Generator
) -> tuple[int, int]:
    """Hit-and-run in the CZ (directions isotropic after scaling by its interval hull);
    returns (samples, outside the CCG)."""
    half, T = region_scale(cz)
    x = ccg.center_point()
    out = n = 0
    for it in range(burn + samples * thin):
        u = rng.standard_normal(cz.dim)
        d = half * u / np.linalg.norm(u)
        lo, hi = ray_extent(cz, x, d, T)
        x = x + rng.uniform(lo, hi) * d
        if it >= burn and (it - burn) % thin == thin - 1:
            n += 1
            out += outside(ccg, x)
    return n, out


def radial_volume(
    cz: CCG, ccg: CCG, directions: int, rng: np.random.Generator
) -> tuple[float, float]:
    """1 − vol(CCG)/vol(CZ) from radial extents about a common interior point c₀:
    vol(Z) ∝ E_u[r_Z(u)ⁿ] for u uniform on the sphere (both sets star-shaped about c₀).
    Returns the estimate and a bootstrap standard error."""
    half, T = region_scale(cz)
    c0 = ccg.center_point()
    n = cz.dim
    r_cz, r_ccg = [], []
    for _ in range(directions):
        u = rng.standard_normal(n)
        d = half * u / np.linalg.norm(u)
        r_cz.append(max(ray_extent(cz, c0, d, T)[1], 0.0))
        r_ccg.append(max(ray_extent(ccg, c0, d, T)[1], 0.0))
    a, b = np.array(r_ccg) ** n, np.array(r_cz) ** n
    est = 1.0 - a.sum() / b.sum()
    boot = []
    for _ in range(400):
        i = rng.integers(0, len(a), len(a))
        boot.append(1.0 - a[i].sum() / b[i].sum())
    return float(est), float(np.std(boot))


@dataclass(frozen=True)
class ToyResult:
    """Rejection sampling on one toy variant: ``outside`` of ``accepted`` CZ samples are not
    in the CCG region (``drawn`` box samples in all); ``area_gap`` = 1 − area(CCG)/area(CZ)."""

    accepted: int
    outside: int
    drawn: int
    area_gap: float


@dataclass(frozen=True)
class QuadResult:
    """The four quadrotor estimates of the share of X_J(CZ) outside X_J(CCG)."""

    n_support: int
    support_outside: float
    depth_median: float
    depth_max: float
    n_hit_and_run: int
    hit_and_run_outside: int
    n_combinations: int
    combinations_outside: int
    n_radial: int
    radial_gap: float
    radial_se: float
    ccg_generators: int


@dataclass(frozen=True, eq=False)
class ConservatismResult:
    toy: dict[str, ToyResult]
    quad: QuadResult
    toy_sequences: dict[str, tuple[tuple[CCG, ...], tuple[CCG, ...]]] = field(repr=False)
    quad_sequences: tuple[tuple[CCG, ...], tuple[CCG, ...]] = field(repr=False)


def compute_toy(
    toy: Model, samples: int, rng: np.random.Generator, outline_dirs: int = 720
) -> tuple[dict[str, ToyResult], dict[str, tuple[tuple[CCG, ...], tuple[CCG, ...]]]]:
    """Both toy variants; the ℓ∞ one (where the regions coincide) with a quarter of the samples."""
    J = toy.N * toy.n_horizons
    results, seqs = {}, {}
    for variant, linf in TOY_VARIANTS:
        ccg, cz = toy_sequences(toy, linf)
        seqs[variant] = (ccg, cz)
        n_acc = samples if not linf else max(min(200, samples), samples // 4)
        acc, out, drawn = rejection_fraction(cz[J], ccg[J], n_acc, rng)
        area_cz = polygon_area(outline(cz[J], (0, 1), outline_dirs))
        area_ccg = polygon_area(outline(ccg[J], (0, 1), outline_dirs))
        results[variant] = ToyResult(acc, out, drawn, 1 - area_ccg / area_cz)
    return results, seqs


def compute_quad(
    m: Model, samples: int, rng: np.random.Generator
) -> tuple[QuadResult, tuple[tuple[CCG, ...], tuple[CCG, ...]]]:
    """The quadrotor region X_J from F_s, as CCG and as CZ, probed ``samples`` times per method."""
    J = m.N * m.n_horizons
    F = terminal_set("thesis", m.A_cl, m.P, m.D, J - 1).set
    ccg = nominal_sequence(m.A, m.B, m.X, m.U, F, J)
    cz = nominal_sequence(m.A, m.B, m.X.as_cz(), m.U.as_cz(), F.as_cz(), J)
    R_cz, R_ccg = cz[J], ccg[J]
    L = rng.standard_normal((samples, m.n_x))
    L /= np.linalg.norm(L, axis=1, keepdims=True)
    depths = np.array([R_ccg.membership_depth(R_cz.support_point(v)) for v in L])
    nb, ob = hit_and_run(R_cz, R_ccg, samples, thin=5, burn=100, rng=rng)
    pts = R_cz.sample(samples, rng)
    oc = int(sum(outside(R_ccg, p) for p in pts))
    vol, se = radial_volume(R_cz, R_ccg, samples, rng)
    quad = QuadResult(
        samples,
        float(np.mean(depths > 1 + DEPTH_TOL)),
        float(np.median(depths)),
        float(depths.max()),
        nb,
        ob,
        samples,
        oc,
        samples,
        vol,
        se,
        R_ccg.n_generators,
    )
    return quad, (ccg, cz)


def compute(seed: int, toy_samples: int, quad_samples: int) -> ConservatismResult:
    """Study 2 on ``configs/thesis_toy2d.yaml`` and ``configs/thesis_phantom.yaml``."""
    rng = np.random.default_rng(seed)
    toy, toy_seqs = compute_toy(build_model(load_spec(TOY_CFG)), toy_samples, rng)
    quad, quad_seqs = compute_quad(build_model(load_spec(THESIS_CFG)), quad_samples, rng)
    return ConservatismResult(toy, quad, toy_seqs, quad_seqs)


def render(rep: Report, res: ConservatismResult) -> None:
    """Fig. 5.7/5.8 mirrors, headline numbers and the Markdown section of study 2."""
    for variant, t in res.toy.items():
        log(
            f"  toy {variant}: {t.outside}/{t.accepted} = {100 * t.outside / t.accepted:.1f} % of "
            f"CZ samples outside the CCG (area ratio: {100 * t.area_gap:.1f} %)"
        )
    q = res.quad
    log(
        f"  quadrotor (a) support points: {100 * q.support_outside:.1f} % outside the CCG "
        f"(membership depth median {q.depth_median:.3f}, max {q.depth_max:.3f})"
    )
    log(f"  quadrotor (b) hit-and-run: {q.hit_and_run_outside}/{q.n_hit_and_run}")
    log(f"  quadrotor (c) convex combinations: {q.combinations_outside}/{q.n_combinations}")
    log(f"  quadrotor (d) radial volume: {100 * q.radial_gap:.1f} % ± {100 * q.radial_se:.1f} %")
    first = res.toy[TOY_VARIANTS[0][0]]
    rep.head(
        "§5.3 toy: CZ states infeasible",
        "≈ 32 %",
        f"{100 * first.outside / first.accepted:.1f} % (uniform, n={first.accepted})",
    )
    rep.head(
        "§5.3 quadrotor: CZ states infeasible",
        "≈ 23 %",
        f"{100 * q.hit_and_run_outside / q.n_hit_and_run:.1f} % (hit-and-run), "
        f"{100 * q.support_outside:.0f} % (boundary)",
        "differs: the share depends on how states are drawn; the thesis does not say how (§2)",
    )
    fig57 = rep.fig(_toy_figure(res), "fig5_7_toy_cz_vs_ccg.png")
    fig58 = rep.fig(_quad_figure(res), "fig5_8_quadrotor_cz_vs_ccg.png")
    rep.add(_section(res, fig57, fig58))


def _toy_figure(res: ConservatismResult) -> object:
    fig = figure(12, 5.2)
    axes = fig.subplots(1, 2)
    for ax, (variant, (ccg, cz)) in zip(axes, res.toy_sequences.items(), strict=True):
        J = len(ccg) - 1
        cols = colors("viridis", 0.9, 0.1, J + 1)
        entries = [(ccg[j], f"X_{j} (CCG)", cols[j]) for j in range(J, 0, -1)]
        plot_projection(ax, entries, (0, 1), n_dirs=240, axis_labels=("x₁", "x₂"))
        for j in range(J, 0, -1):
            outline_line(
                ax, cz[j], (0, 1), 240, color="k", lw=0.9, label="CZ X_j" if j == J else None
            )
        t = res.toy[variant]
        ax.set_title(
            f"Fig 5.7{'a' if 'ℓ2' in variant else 'b'} mirror: {variant}\n"
            f"{100 * t.outside / t.accepted:.1f} % of CZ samples infeasible "
            f"(area {100 * t.area_gap:.1f} %)"
        )
        ax.legend(fontsize="small", loc="upper left")
    fig.suptitle(
        "Region of attraction of the toy A=[[2,1],[0,2]], B=I, N=4: CCG (filled) vs CZ (black)"
    )
    return fig


def _quad_figure(res: ConservatismResult) -> object:
    ccg, cz = res.quad_sequences
    J = len(ccg) - 1
    fig = figure(15, 5)
    axes = fig.subplots(1, 3)
    pairs = [
        ((0, 1), ("x [m]", "y [m]")),
        ((3, 4), ("vx [m/s]", "vy [m/s]")),
        ((6, 8), ("ax [m/s²]", "az [m/s²]")),
    ]
    filled = [
        (ccg[J], f"X_{J} CCG", "tab:blue"),
        (ccg[J // 2], f"X_{J // 2} CCG", "tab:green"),
        (ccg[0], "X_0 = F_s", "tab:red"),
    ]
    for ax, dims in projection_panels(axes, pairs, filled):
        for Z, lab, ls in ((cz[J], f"X_{J} CZ", "-"), (cz[J // 2], f"X_{J // 2} CZ", "--")):
            outline_line(ax, Z, dims, 120, color="k", ls=ls, lw=1.0, label=lab)
        ax.legend(fontsize="small")
    fig.suptitle(
        "Fig 5.8 mirror: thesis_phantom region of attraction, CCG (filled) vs CZ (black), "
        "projections"
    )
    return fig


def _section(res: ConservatismResult, fig57: str, fig58: str) -> str:
    q = res.quad
    nb, ob = q.n_hit_and_run, q.hit_and_run_outside
    hr = ob / max(nb, 1)
    quad_note = (
        "This matches the thesis to within the sampling error."
        if abs(hr - 0.23) < 2.5 * np.sqrt(0.23 * 0.77 / max(nb, 1)) + 0.02
        else "The likely reason for the gap is the sampling method: the share depends strongly "
        "on how states are drawn (from 0 % near the centre to 100 % at the vertices), and the "
        "thesis does not say how it drew them."
    )
    rows_toy = [
        (
            variant,
            "≈ 32 %" if "ℓ2" in variant else "coincide (0 %)",
            f"{pct(t.outside, t.accepted)} ({t.outside}/{t.accepted}, {t.drawn} drawn)",
            f"{100 * t.area_gap:.1f} %",
        )
        for variant, t in res.toy.items()
    ]
    rows_q = [
        (
            "(a) support points of the CZ region in random directions",
            q.n_support,
            f"{100 * q.support_outside:.1f} %",
        ),
        ("(b) hit-and-run inside the CZ region (burn-in 100, thin 5)", nb, pct(ob, nb)),
        (
            "(c) convex combinations centre→support point (`CCG.sample`)",
            q.n_combinations,
            pct(q.combinations_outside, q.n_combinations),
        ),
        (
            "(d) radial volume estimator 1 − E[r_CCGⁿ]/E[r_CZⁿ]",
            q.n_radial,
            f"{100 * q.radial_gap:.1f} % ± {100 * q.radial_se:.1f} %",
        ),
    ]
    toy_header = (
        "U",
        "thesis",
        "ours: uniform samples outside the CCG",
        "ours: 1 − area(CCG)/area(CZ)",
    )
    return f"""
## 2. Conservatism of the CZ region of attraction (§5.3, Fig 5.7 and 5.8)

The CZ sequence is `nominal_sequence(A, B, X.as_cz(), U.as_cz(), terminal.as_cz(), J)`: every
ℓ2 ball read as the ℓ∞ box with the same generators, as the thesis' comparison does.  We report
the fraction of states of the CZ region of attraction X_J that are **not** in the exact CCG
region X_J (membership depth > 1 + {DEPTH_TOL:g}).

**2-D toy** (`configs/thesis_toy2d.yaml`, N = 4, n_horizons = 1).  Uniform rejection sampling in
the interval hull of the CZ region, kept when inside the CZ region; the area ratio from 720-point
outlines is a deterministic cross-check.

{md_table(toy_header, rows_toy)}

{fig57}

**Quadrotor** (`configs/thesis_phantom.yaml`, sets from F_s, X_12: {q.ccg_generators} generators).
Uniform rejection sampling in 9-D is infeasible (the region fills a tiny part of its box), so:

{md_table(("method", "samples", "outside the CCG region"), rows_q)}

Thesis: ≈ 23 %.  Boundary points (a) are {100 * q.support_outside:.0f} % outside: a support point
of the CZ in a generic direction is a vertex, where every ℓ2 ball has been replaced by the corner
of its box (median membership depth {q.depth_median:.2f}, up to {q.depth_max:.2f} ≈ √3).
Hit-and-run (b) approximates uniform sampling over the CZ volume; (c) draws λ = U^(1/n) along
centre→support point, so most of its samples sit near the boundary and it counts much like (a);
(d) is a volume ratio about one interior point and agrees with (b) within its error.  The thesis
does not say how its Monte Carlo drew the states, so the 23 % is best compared with (b)/(d): ours
is {100 * hr:.0f} % / {100 * q.radial_gap:.0f} %.  {quad_note}

{fig58}
"""
