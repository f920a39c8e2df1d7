"""The offline pipeline behind ``ccgmpc build``.

Stages, each timed: ``spec`` (validate the YAML before anything is computed),
``model`` (matrices, LQR, X, U, D), ``design`` (terminal set, sequence,
certificate), ``compile`` (the problem family as conic data), ``verify`` (the
conic data solved by Clarabel directly against cvxpy's solve of the same
problem: first inputs must agree to ``PARITY_TOL``·max(1, r_U), r_U a sound upper
bound on ‖u‖ over U, and feasibility must agree), ``compact`` (each problem
rewritten in its exactly equivalent compact form, :mod:`ccgmpc.offline.compact`,
with a certificate claim per problem for the implied rows it removed) and
``write`` (the atomic HDF5 file).

Cache hit (unless ``force``): the file at :func:`cache_path` of the spec text
and mode passes every check of :func:`read_artifacts` (checksum and
validation), and its stored spec digest, mode and code fingerprint equal the
requested ones.  The fingerprint (:func:`code_fingerprint`) is SHA-256 over
the build-side sources (``ccgmpc/sets``, ``data``, ``design``, ``offline``, read
from the installed package) and :func:`build_constants`, so changed code or a
changed margin rebuilds; ``BuildReport.rebuilt_because`` says why.  The cache
directory is probed for writing before the model stage, and temporary files of
writers that died are removed then.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

import ccgmpc
from ccgmpc.data.artifacts import Artifacts, CacheError, spec_digest
from ccgmpc.data.conic import ConicProblem
from ccgmpc.data.design import Design, Mode
from ccgmpc.data.reader import read_artifacts
from ccgmpc.offline.cache_writer import cache_path, prepare_directory, write_artifacts
from ccgmpc.sets import CCG

if TYPE_CHECKING:
    from ccgmpc.design.model import Model
    from ccgmpc.design.spec import Spec
    from ccgmpc.offline.compile import FamilyMember

PARITY_TOL = 1e-6
"""Largest admitted ‖Δu(0)‖∞ between the conic data and cvxpy, relative to max(1, r_U)."""
SAMPLES_PER_PROBLEM = 2
"""Random states of the problem's region checked besides its central point."""

FINGERPRINT_PACKAGES = ("sets", "data", "design", "offline")
"""Subpackages of ccgmpc whose sources enter the code fingerprint."""

Progress = Callable[[str, "float | None"], None]
"""Called as ``progress(stage, None)`` when a stage starts and ``progress(stage, seconds)``
when it ends."""


class BuildError(ValueError):
    """The build cannot proceed; ``str(err)`` is one line."""


@dataclass(frozen=True)
class BuildReport:
    """Outcome of :func:`build`.

    ``cache_hit`` says the file existed and was read back; ``rebuilt_because``
    says why an existing file was not used (``force`` or the read error).
    ``parity`` holds (problem index, ‖Δu(0)‖∞, states compared) per problem.
    """

    path: Path
    artifacts: Artifacts
    cache_hit: bool
    rebuilt_because: str | None
    timings: dict[str, float]
    parity: tuple[tuple[int, float, int], ...] = ()
    codegen: str = ""
    """One line on the generated solvers (:mod:`ccgmpc.offline.codegen`); empty if not asked."""


def _ignore(stage: str, seconds: float | None) -> None:
    """The default progress callback."""


def build(
    spec_path: str | Path,
    mode: Mode = "robust",
    cache_dir: str | Path = "cache",
    force: bool = False,
    progress: Progress = _ignore,
    compare_finf: bool = False,
    codegen: bool | None = False,
) -> BuildReport:
    """Run the pipeline of the module docstring for the spec at ``spec_path``.

    Raises :class:`~ccgmpc.design.spec.SpecError` for an invalid spec and
    :class:`BuildError` for an unreadable path, an unknown mode or failed
    verification.  ``compare_finf`` adds the terminal set's distance to F_∞ as a
    certificate note (seconds more; see :func:`~ccgmpc.design.designer.make_design`).
    ``codegen``: after the cache file is written (or hit), generate and compile the
    fast solvers (True), do so when qocogen and a C compiler are found (None), or
    not (False); a failure there is one line in ``BuildReport.codegen``, never an error.
    """
    from ccgmpc.design.designer import make_design
    from ccgmpc.design.model import build_model
    from ccgmpc.design.spec import load_spec
    from ccgmpc.offline import compile as cc

    if mode not in ("robust", "thesis"):
        raise BuildError(f"unknown mode {mode!r}; use robust or thesis")
    source = Path(spec_path)
    if not source.is_file():
        raise BuildError(f"{source}: no such spec file")
    timings: dict[str, float] = {}
    stage = _stages(timings, progress)

    started = time.time()
    with stage("spec"):
        spec = load_spec(source)
        spec_text = source.read_text(encoding="utf-8")
    path = cache_path(spec.name, spec_text, mode, cache_dir)
    fingerprint = code_fingerprint()
    rebuilt_because = "--force" if force and path.exists() else None
    if path.exists() and not force:
        try:
            artifacts = read_artifacts(path)
        except CacheError as err:
            rebuilt_because = str(err)
        else:
            rebuilt_because = _mismatch(artifacts, spec_digest(spec_text, mode), mode, fingerprint)
            if rebuilt_because is None:
                return _with_codegen(
                    BuildReport(path, artifacts, True, None, timings), codegen, progress
                )
    prepare_directory(path.parent, started)

    with stage("model"):
        model = build_model(spec)
    with stage("design"):
        design = make_design(model, mode=mode, compare_finf=compare_finf)
    with stage("compile"):
        members = cc.family(model, design)
        compiled = [(cc.mpc_problem(model, m.stage_sets), m) for m in members]
        problems = tuple(cc.compile_problem(mpc, m.index, m.role) for mpc, m in compiled)
    with stage("verify"):
        u_scale = max(model.U.norm_bound(), 1.0)  # r_U for the jerk ball of eq. 4.9
        parity = []
        for conic, (mpc, member) in zip(problems, compiled, strict=True):
            states = _check_states(member.region, member.index)
            result = cc.verify_against_cvxpy(conic, mpc, states)
            if result.disagreements or result.du0 > PARITY_TOL * u_scale:
                raise BuildError(
                    f"compiled problem {member.role}={member.index} disagrees with cvxpy: "
                    f"|du(0)| = {result.du0:.2e} (tolerance {PARITY_TOL * u_scale:.2e}), "
                    f"{result.disagreements} feasibility disagreements"
                )
            parity.append((member.index, result.du0, result.compared))
        if problems and not any(n for _, _, n in parity):
            raise BuildError("verification found no feasible state in any problem's region")
    with stage("compact"):
        problems, design = compact_family(model, design, problems, [m for _, m in compiled])

    artifacts = assemble_artifacts(
        model, spec_text, design, problems, dict(timings), fingerprint, spec=spec
    )
    with stage("write"):
        write_artifacts(path, artifacts)
    report = BuildReport(path, artifacts, False, rebuilt_because, timings, tuple(parity))
    return _with_codegen(report, codegen, progress)


def _with_codegen(report: BuildReport, codegen: bool | None, progress: Progress) -> BuildReport:
    """``report`` with the outcome of :func:`ccgmpc.offline.codegen.run_codegen`."""
    if codegen is False:
        return report
    from ccgmpc.offline.codegen import run_codegen

    start = time.perf_counter()
    progress("codegen", None)
    note = run_codegen(report.path, report.artifacts.problems, required=codegen is True)
    report.timings["codegen"] = time.perf_counter() - start
    progress("codegen", report.timings["codegen"])
    return replace(report, codegen=note)


def compact_family(
    model: Model,
    design: Design,
    problems: Sequence[ConicProblem],
    members: Sequence[FamilyMember],
) -> tuple[tuple[ConicProblem, ...], Design]:
    """The compact form of every problem (:mod:`ccgmpc.offline.compact`) and the design with
    one certificate claim per problem that had implied rows removed; a problem whose rows
    do not have the expected structure stays as compiled (a certificate note says so)."""
    from ccgmpc.offline.compact import CompactError, compact

    out, claims, notes = [], [], []
    for problem, member in zip(problems, members, strict=True):
        try:
            result = compact(problem, model.A, model.B, model.U, member.stage_sets)
        except CompactError as err:
            out.append(problem)
            notes.append(f"problem {problem.index} kept in compiled form: {err}")
            continue
        out.append(result.problem)
        claims += [result.claim] if result.claim is not None else []
    cert = design.certificate
    cert = replace(cert, claims=cert.claims + tuple(claims), notes=cert.notes + tuple(notes))
    return tuple(out), replace(design, certificate=cert)


def assemble_artifacts(
    model: Model,
    spec_text: str,
    design: Design,
    problems: Sequence[ConicProblem],
    timings: dict[str, float],
    fingerprint: str | None = None,
    spec: Spec | None = None,
) -> Artifacts:
    """The :class:`~ccgmpc.data.artifacts.Artifacts` of one build (mode from the design).

    ``fingerprint`` defaults to :func:`code_fingerprint` of the running code; ``spec`` is
    ``spec_text`` already parsed (when None, :func:`spec_facts` parses the text).
    """
    return Artifacts(
        name=model.name,
        spec_text=spec_text,
        spec_hash=spec_digest(spec_text, design.mode),
        mode=design.mode,
        A=model.A,
        B=model.B,
        K=model.K,
        P=model.P,
        Q=model.Q,
        R=model.R,
        A_cl=model.A_cl,
        Ts=model.Ts,
        N=model.N,
        n_horizons=model.n_horizons,
        X=model.X,
        U=model.U,
        D=model.D,
        design=design,
        problems=tuple(problems),
        groups=model.groups,
        state_labels=model.state_labels,
        input_labels=model.input_labels,
        timings=timings,
        code_fingerprint=code_fingerprint() if fingerprint is None else fingerprint,
        build_constants=build_constants(),
        spec_facts=spec_facts(spec_text, model.name) if spec is None else _facts_of(spec),
    )


def spec_facts(spec_text: str, name: str) -> dict[str, object]:
    """What the model must match, read from the spec text by the spec parser (stored in the
    file so the runtime can check A, B and Ts without a YAML parser)."""
    from ccgmpc.design.spec import parse_spec

    return _facts_of(parse_spec(spec_text, name))


def _facts_of(spec: Spec) -> dict[str, object]:
    """The :func:`spec_facts` of an already parsed spec."""
    from ccgmpc.design.spec import LinearSystem

    facts: dict[str, object] = {"kind": spec.system.kind, "Ts": float(spec.controller.Ts)}
    if isinstance(spec.system, LinearSystem):
        facts["A"] = [[float(v) for v in row] for row in spec.system.A]
        facts["B"] = [[float(v) for v in row] for row in spec.system.B]
    else:
        facts["axes"] = int(spec.system.axes)
        facts["drag"] = [float(k) for k in spec.drag_rates()]
        estimate = spec.disturbance.estimate if spec.disturbance is not None else None
        if estimate is not None:
            facts["estimate_bound"] = float(estimate.bound)
            facts["estimate_rate"] = float(estimate.rate)
            if estimate.gain is not None:
                facts["estimate_gain"] = float(estimate.gain)
        if spec.reference is not None:
            limits = spec.reference.budget().limits(spec.drag_rates())
            facts["reference_speed"] = [float(v) for v in limits.speed]
            facts["reference_acceleration"] = [float(v) for v in limits.acceleration]
            facts["reference_jerk"] = float(limits.jerk)
    if spec.vehicle is not None:
        v = spec.vehicle
        facts["vehicle"] = {
            "g": float(v.g),
            **{
                name: None if getattr(v, name) is None else float(getattr(v, name))
                for name in ("mass", "max_thrust", "rate_thrust", "max_rate")
            },
        }
    return facts


def build_constants() -> dict[str, float]:
    """The margins and tolerances of the build, by name; stored in every cache file.

    ``solver_margin`` ε of the robust tightening, ``admissibility_margin`` the X
    and U margin the certified terminal set must leave, ``parity_tol`` of the
    verify stage, ``samples_per_problem`` of the verify stage, ``empty_tol`` and
    ``inflate`` of the set queries.
    """
    from ccgmpc.design.designer import SOLVER_MARGIN
    from ccgmpc.design.invariance import ADMISSIBILITY_MARGIN
    from ccgmpc.sets._conic import EMPTY_TOL, INFLATE

    return {
        "solver_margin": float(SOLVER_MARGIN),
        "admissibility_margin": float(ADMISSIBILITY_MARGIN),
        "parity_tol": float(PARITY_TOL),
        "samples_per_problem": float(SAMPLES_PER_PROBLEM),
        "empty_tol": float(EMPTY_TOL),
        "inflate": float(INFLATE),
    }


@cache
def code_fingerprint() -> str:
    """SHA-256 over the sources of :data:`FINGERPRINT_PACKAGES` (path and bytes of every
    ``.py`` file, sorted) and :func:`build_constants`; computed once per process."""
    root = Path(ccgmpc.__file__).resolve().parent
    h = hashlib.sha256()
    for package in FINGERPRINT_PACKAGES:
        for source in sorted((root / package).rglob("*.py")):
            h.update(source.relative_to(root).as_posix().encode() + b"\0")
            h.update(hashlib.sha256(source.read_bytes()).digest())
    h.update(json.dumps(build_constants(), sort_keys=True).encode())
    return h.hexdigest()


def _mismatch(artifacts: Artifacts, digest: str, mode: Mode, fingerprint: str) -> str | None:
    """Why a readable file at the cache path is not this build, or None for a hit."""
    if artifacts.mode != mode:
        return f"the file holds a {artifacts.mode}-mode build, {mode} was asked for"
    if artifacts.spec_hash != digest:
        return f"the file was built from another spec ({artifacts.name!r})"
    if artifacts.code_fingerprint != fingerprint:
        return "the file was built by other code or build constants (fingerprint differs)"
    return None


def _check_states(region: CCG, index: int) -> np.ndarray:
    """The central point of ``region`` and ``SAMPLES_PER_PROBLEM`` seeded samples of it
    (none if the region is empty)."""
    try:
        centre = region.center_point()
    except ValueError:
        return np.zeros((0, region.dim))
    return np.vstack([centre, region.sample(SAMPLES_PER_PROBLEM, rng=index)])


def _stages(
    timings: dict[str, float], progress: Progress
) -> Callable[[str], AbstractContextManager[None]]:
    """A context-manager factory that times a stage into ``timings`` and reports it."""

    @contextmanager
    def stage(name: str) -> Iterator[None]:
        progress(name, None)
        start = time.perf_counter()
        yield
        timings[name] = time.perf_counter() - start
        progress(name, timings[name])

    return stage
