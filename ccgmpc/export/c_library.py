"""The whole tick of a robust build as a self-contained C99 library (``ccgmpc export --c``).

The library is the Python runtime's tick (:meth:`ccgmpc.runtime.Controller.step`) without
the interpreter and without Clarabel, on the build's data as ``static const`` arrays:

* ``PREFIX.h``: the API (``PREFIX_init``, ``PREFIX_step``, ``PREFIX_reset``,
  ``PREFIX_set_deadline``, ``PREFIX_set_iteration_budget``, ``PREFIX_build_id``), the
  result and the workspace (one per thread; no dynamic allocation, no mutable globals);
* ``PREFIX.c`` + ``PREFIX_data.h``: the handover, the ladder, the acceptance rule, the
  successor certificate, Π_U and the fallback;
* ``PREFIX_ipm.c`` + ``ipm.c`` and ``PREFIX_polish.c`` + ``polish.c``: the package's own
  solver sources, copied verbatim and compiled without ``CCG_PYTHON_MODULE``, with the
  exported problems in their form (their entry points renamed with the prefix);
* ``Makefile``, ``example.c`` (stdin → one line per tick) and ``bench.c`` (timing).

Every constant is read, through their public read-only views, from the objects the Python
runtime builds at load (:attr:`DenseIPM.compiled <ccgmpc.runtime.ipm.DenseIPM.compiled>`,
:attr:`Polisher.compiled <ccgmpc.runtime.polish.Polisher.compiled>`,
:meth:`SuccessorCertificate.constants <ccgmpc.runtime.checks.SuccessorCertificate.constants>`,
:meth:`InputProjector.constants <ccgmpc.runtime.checks.InputProjector.constants>`,
:meth:`Controller.handover_constants <ccgmpc.runtime.Controller.handover_constants>`, the
ladder's interval hulls and the generator hints), never through their private attributes,
so the C tick works on the same numbers; the semantics and where they differ are in
docs/export.md.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ccgmpc.data.codegen_layout import file_sha256
from ccgmpc.data.conic import ConeRows, ConicProblem
from ccgmpc.data.reader import read_artifacts
from ccgmpc.runtime import handover as handover_test
from ccgmpc.runtime import ipm, polish
from ccgmpc.runtime.checks import (
    DepthConstants,
    InputProjector,
    SuccessorCertificate,
    SuccessorConstants,
)
from ccgmpc.runtime.controller import Controller
from ccgmpc.runtime.native import CompiledProblem
from ccgmpc.sets import CCG

PREFIX_PATTERN = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,31}")
RUNTIME_SOURCES = ("ipm.c", "polish.c", "ccg_common.h")
"""The package's C files the library compiles as they are."""
TEMPLATES = {
    "controller.h": "{p}.h",
    "runtime.c": "{p}.c",
    "solvers.h": "{p}_solvers.h",
    "ipm_unit.c": "{p}_ipm.c",
    "polish_unit.c": "{p}_polish.c",
    "state_line.h": "{p}_state_line.h",
    "example.c": "example.c",
    "bench.c": "bench.c",
    "Makefile": "Makefile",
}
"""Template → file name in the output directory ({p}: the prefix)."""
LINE = 100


@dataclass(frozen=True)
class ExportReport:
    """What :func:`export_c` wrote: the directory, the files, the build's SHA-256, and the
    flash (text + rodata of the library's objects) and RAM (one workspace) in bytes, each
    with how it was obtained (``size`` on the compiled objects, or counted from the
    arrays)."""

    directory: Path
    prefix: str
    files: tuple[str, ...]
    build_id: str
    flash: int
    flash_source: str
    ram: int
    ram_source: str


def default_prefix(name: str) -> str:
    """A C identifier from a build name: non-identifier characters become ``_``."""
    text = re.sub(r"[^A-Za-z0-9_]", "_", name) or "ccgmpc"
    return ("c_" + text if text[0].isdigit() else text)[:32]


def export_c(
    cache_file: str | Path, directory: str | Path, prefix: str | None = None, build: bool = True
) -> ExportReport:
    """Write the C library of the robust build ``cache_file`` into ``directory`` and, with
    ``build`` and a C compiler and make on the PATH, compile it there (``make``) to measure
    its sizes.

    Raises ValueError (one line) for a thesis-mode build, an input set that is not a box,
    ball or ellipsoid, a prefix that is not a C identifier, or missing compiled
    extensions (their problem descriptions are what the library exports)."""
    path = Path(cache_file)
    artifacts = read_artifacts(path)
    name = default_prefix(artifacts.name) if prefix is None else prefix
    if not PREFIX_PATTERN.fullmatch(name):
        raise ValueError(f"--prefix must be a C identifier of at most 32 characters, got {name!r}")
    if artifacts.mode != "robust":
        raise ValueError(f"only robust builds export to C; {path} is a {artifacts.mode} build")
    ctrl = Controller.from_artifacts(
        artifacts, solver="ipm", time_budget=math.inf, source=str(path)
    )
    build_id = file_sha256(path)
    solvers = _SolverData(ctrl)
    data = _runtime_data(ctrl, build_id, solvers.residual_maps)
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    files = _write(out, name, path, build_id, (ctrl.n_x, ctrl.n_u), solvers, data)
    flash, flash_source = solvers.const_bytes + data.const_bytes, "the arrays only (no compiler)"
    ram, ram_source = solvers.workspace_bytes, "the workspace's solver arrays (no compiler)"
    if build and _compiled(out):
        flash, flash_source = _flash(out, name), "size: text (code and rodata) of the objects"
        ram, ram_source = _ram(out), "sizeof workspace (example --sizes)"
    return ExportReport(out, name, files, build_id, flash, flash_source, ram, ram_source)


# ---------------------------------------------------------------------- C text
def c_double(value: float) -> str:
    """A C literal that reads back as exactly ``value`` (repr round-trips; ±HUGE_VAL for ±∞)."""
    v = float(value)
    if math.isnan(v):
        raise ValueError("a NaN in the build's data cannot be exported")
    if math.isinf(v):
        return "HUGE_VAL" if v > 0 else "-HUGE_VAL"
    return repr(v)


class _Arrays:
    """The ``const`` arrays of one C file, and the bytes they take.

    Files built with one ``shared`` table define each distinct array once: an array that
    is already defined is not written again (its first name is returned), a later file
    that needs it declares it ``extern``, and the first file's definition loses its
    ``static`` (the solvers' two units share the elimination's N and A_E⁺).  Without the
    table every array is defined under its own name (C code refers to those names)."""

    def __init__(self, shared: dict[tuple[bool, bytes], tuple[_Arrays, str]] | None = None):
        self.lines: list[str] = []
        self.const_bytes = 0
        self._shared = shared
        self._definitions: dict[str, int] = {}

    def add(self, name: str, values: Iterable[float] | np.ndarray, integer: bool = False) -> str:
        flat = np.asarray(values, dtype=np.int64 if integer else float).ravel()
        if flat.size == 0:
            flat = np.zeros(1, dtype=flat.dtype)
        ctype = "int" if integer else "double"
        key = (integer, flat.tobytes())
        if self._shared is not None and key in self._shared:
            owner, existing = self._shared[key]
            if owner is not self:
                owner.publish(existing)
                self.lines.append(f"extern const {ctype} {existing}[{flat.size}];")
            return existing
        if self._shared is not None:
            self._shared[key] = (self, name)
        items = [str(int(v)) for v in flat] if integer else [c_double(v) for v in flat]
        self._definitions[name] = len(self.lines)
        self.lines.append(f"static const {ctype} {name}[{flat.size}] = {{")
        self.lines += _wrapped(items, "    ")
        self.lines.append("};")
        self.const_bytes += flat.size * (4 if integer else 8)
        return name

    def publish(self, name: str) -> None:
        """Give the definition of ``name`` external linkage."""
        at = self._definitions[name]
        self.lines[at] = self.lines[at].removeprefix("static ")

    def raw(self, text: str) -> None:
        self.lines.append(text)

    def text(self) -> str:
        return "\n".join(self.lines) + "\n"


def _wrapped(items: Sequence[str], indent: str) -> list[str]:
    lines, current = [], indent
    for item in items:
        piece = item + ","
        if len(current) + len(piece) + 1 > LINE and current.strip():
            lines.append(current.rstrip())
            current = indent
        current += piece + " "
    if current.strip():
        lines.append(current.rstrip())
    return lines


def _struct(fields: Sequence[tuple[str, str]]) -> str:
    """A designated initializer ``{.a = 1, .b = x}``, wrapped."""
    items = [f".{name} = {value}" for name, value in fields]
    return "{\n" + "\n".join(_wrapped(items, "        ")) + "\n    }"


# ---------------------------------------------------------------------- the solvers
class _SolverData:
    """The problems in the forms of ipm.c and polish.c, read from the ctypes descriptions
    the Python runtime builds (so a field added there is exported too), and the largest
    workspace each needs."""

    def __init__(self, ctrl: Controller) -> None:
        lib, why = ipm.compiled_library()
        plib, pwhy = polish.compiled_library()
        if lib is None or plib is None:
            raise ValueError(
                f"export needs the compiled extensions: {why if lib is None else pwhy}"
            )
        shared: dict[tuple[bool, bytes], tuple[_Arrays, str]] = {}
        self.ipm = _Arrays(shared)
        self.polish = _Arrays(shared)
        ipm_structs, polish_structs = [], []
        self.ipm_dwork = self.polish_dwork = self.polish_iwork = 1
        self.max_rows = self.max_vars = 1
        self.residual_maps: dict[int, np.ndarray | None] = {}
        for pos, (idx, problem) in enumerate(ctrl.problems.items()):
            dense = ipm.DenseIPM(problem)
            solver = dense.compiled
            ipm_structs.append(_described(self.ipm, f"ccgx_ipm{pos}", solver))
            self.ipm_dwork = max(self.ipm_dwork, solver.work[0])
            self.residual_maps[idx] = dense.residual_map
            polisher = ctrl.polisher(idx)
            engine = None if polisher is None else polisher.compiled
            if engine is None:
                raise ValueError("export needs the compiled polish (the C engine)")
            polish_structs.append(_described(self.polish, f"ccgx_pol{pos}", engine))
            self.polish_dwork = max(self.polish_dwork, engine.work[0])
            self.polish_iwork = max(self.polish_iwork, engine.work[1])
            self.max_rows = max(self.max_rows, problem.n_rows)
            self.max_vars = max(self.max_vars, problem.n_variables)
        for arrays, kind, structs in (
            (self.ipm, "ipm", ipm_structs),
            (self.polish, "polish", polish_structs),
        ):
            arrays.raw(f"static const ccg_{kind}_problem ccgx_{kind}_problems[{len(structs)}] = {{")
            arrays.raw(",\n".join("    " + s for s in structs))
            arrays.raw("};")

    @property
    def const_bytes(self) -> int:
        return self.ipm.const_bytes + self.polish.const_bytes

    @property
    def workspace_bytes(self) -> int:
        return 8 * (self.ipm_dwork + self.polish_dwork) + 4 * self.polish_iwork


def _described(arrays: _Arrays, stem: str, problem: CompiledProblem) -> str:
    """The C initializer of one compiled problem: its int and double fields as literals, its
    pointer fields as exported arrays of the data they point to."""
    fields = []
    for name, value in problem.fields:
        if isinstance(value, np.ndarray):
            integer = value.dtype.kind == "i"
            fields.append((name, arrays.add(f"{stem}_{name}", value, integer=integer)))
        elif isinstance(value, int):
            fields.append((name, str(value)))
        else:
            fields.append((name, c_double(value)))
    return _struct(fields)


# ---------------------------------------------------------------------- the runtime data
def _segments(blocks: Iterable[tuple[str, slice]]) -> tuple[list[int], list[int]]:
    """(start offsets, order) of the gauge's segments: an ℓ∞ block is one segment per
    entry, a non-empty ℓ2 block one segment (:class:`~ccgmpc.runtime.checks.BlockGauge`)."""
    start, order = [0], []
    for kind, sl in blocks:
        if sl.stop <= sl.start:
            continue
        if kind == "linf":
            for i in range(sl.start, sl.stop):
                order.append(i)
                start.append(len(order))
        else:
            order.extend(range(sl.start, sl.stop))
            start.append(len(order))
    return start, order


def _gauge(arrays: _Arrays, stem: str, blocks: Iterable[tuple[str, slice]]) -> str:
    start, order = _segments(blocks)
    s = arrays.add(f"{stem}_start", start, integer=True)
    o = arrays.add(f"{stem}_order", order or [0], integer=True)
    return f"{{{len(start) - 1}, {s}, {o}}}"


def _define(arrays: _Arrays, name: str, value: float | int) -> None:
    text = str(int(value)) if isinstance(value, int | bool | np.integer) else c_double(value)
    arrays.raw(f"#define {name} {text}")


def _certificate(arrays: _Arrays, stem: str, cert: SuccessorConstants, Z: CCG) -> str:
    """The initializer of one ``cert_t``: the constants the certificate computed at load."""
    if cert.y_round is None:
        raise ValueError("the successor certificate was built without the dynamics (A, B)")
    fields = [
        ("n", str(cert.n)), ("n_xi", str(cert.n_xi)), ("p", str(cert.p)),
        ("empty", str(int(cert.empty))), ("gauge", _gauge(arrays, f"{stem}_g", Z.blocks())),
        ("null_map", arrays.add(f"{stem}_null", _or_zero(cert.null_map))),
        ("shift", arrays.add(f"{stem}_shift", _or_zero(cert.shift))),
        ("stack", arrays.add(f"{stem}_stack", cert.stack)),
        ("offset", arrays.add(f"{stem}_offset", cert.offset)),
        ("xi_c", arrays.add(f"{stem}_xi_c", cert.xi_c)),
    ]  # fmt: skip
    scalars = {
        "beta": cert.beta, "rho": cert.rho, "g_norm": cert.g_norm, "r_scale": cert.r_scale,
        "rounding": cert.rounding, "target": cert.target, "mu_safe": cert.mu_safe,
        "size": cert.size, "mu_c": cert.mu_c, "gamma": cert.gamma, "y_gamma": cert.y_round[0],
        "y_a_norm": cert.y_round[1], "y_b_norm": cert.y_round[2],
    }  # fmt: skip
    fields += [(k, c_double(v)) for k, v in scalars.items()]
    return _struct(fields)


def _or_zero(values: np.ndarray | None) -> np.ndarray:
    """``values``, or the one-entry placeholder C reads for an absent array."""
    return np.zeros(1) if values is None else values


HINT_SAMPLES = 6
"""Sample states of S_m on which the generator hint of problem m is verified."""


def generator_hints(ctrl: Controller, seed: int = 0) -> dict[int, int]:
    """Per problem m, where its solution z holds a generator vector ξ of the successor in
    Ŝ_{m−1}: the start s of the first slice z[s : s + n_ξ] (the runtime's own hint tried
    first) from which the successor certificate certifies A x + B u(0) on every one of
    ``HINT_SAMPLES`` sample states x of S_m; −1 when none does.

    The C library has no distance solver behind its certificate, so an answer whose hint
    does not certify is refused there; a hint located at one state only (the runtime's,
    from the central point) may be a coincidence, hence the samples.  Which slice is used
    never matters for soundness: the certificate certifies whatever it is given."""
    rng = np.random.default_rng(seed)
    project = InputProjector(ctrl.U)
    hints = {}
    for m, problem in ctrl.problems.items():
        cert = SuccessorCertificate(ctrl.design.tightened[m - 1], (ctrl.A, ctrl.B))
        solver, polisher = ipm.DenseIPM(problem), polish.Polisher(problem)
        answers = []
        for x in ctrl.sequence[m].sample(HINT_SAMPLES, rng):
            b = problem.b(x)
            ok, _, z, _ = solver.solve(b)
            if not ok:
                continue
            exact = polisher.polish(z, b, solver.dual)
            z = exact.z if exact.certified else z
            answers.append((x, project(problem.first_input(z)), z))
        n = cert.constants().n_xi
        own = ctrl.generator_hint(m)
        starts = ([own.start] if own is not None else []) + list(range(problem.n_variables - n + 1))
        hints[m] = next(
            (s for s in starts if answers and all(
                cert.successor_miss(x, u, z[s : s + n]) <= ctrl.successor_tol
                for x, u, z in answers
            )),
            -1,
        )  # fmt: skip
    return hints


def _first_input(problem: ConicProblem) -> tuple[np.ndarray, np.ndarray]:
    """(U0, offset) with u(0) = U0 z + offset (:meth:`ConicProblem.first_input`)."""
    start, n_u = problem.u_slice[0], problem.n_u
    if problem.lift is None:
        U0 = np.zeros((n_u, problem.n_variables))
        U0[:, start : start + n_u] = np.eye(n_u)
        return U0, np.zeros(n_u)
    lift = problem.lift.toarray()
    return lift[start : start + n_u], np.asarray(problem.lift_0)[start : start + n_u]


class _RuntimeData(_Arrays):
    """The arrays and constants of ``PREFIX_data.h``, and the largest certificate buffers."""

    max_xi = 1
    max_w = 1


def _runtime_data(
    ctrl: Controller, build_id: str, residual_maps: dict[int, np.ndarray | None]
) -> _RuntimeData:
    d = _RuntimeData()
    d.raw(f'static const char BUILD_ID[] = "{build_id}";')
    for name, value in (
        ("J_SEQUENCE", ctrl.sequence_length), ("FIRST_INDEX", ctrl.indices[0]),
        ("IPM_TOL", ipm.IPM_TOL), ("REFINE_TOL", ipm.REFINE_TOL),
        ("EQUALITY_TOL", ipm.EQUALITY_TOL), ("SUCCESSOR_TOL", ctrl.successor_tol),
    ):  # fmt: skip
        _define(d, name, value)
    d.add("A_MODEL", ctrl.A)
    d.add("B_MODEL", ctrl.B)
    d.add("K_GAIN", ctrl.K)
    _input_set(d, ctrl.U)
    _handover(d, ctrl)
    certs, problems = [], []
    hints = generator_hints(ctrl)
    for pos, (idx, problem) in enumerate(ctrl.problems.items()):
        Z = ctrl.design.tightened[idx - 1]
        cert = SuccessorCertificate(Z, (ctrl.A, ctrl.B)).constants()
        certs.append(_certificate(d, f"c{pos}", cert, Z))
        d.max_xi = max(d.max_xi, cert.n_xi)
        d.max_w = max(d.max_w, cert.p + cert.n)
        problems.append(_problem(d, pos, idx, problem, ctrl, residual_maps, hints))
    d.raw(f"static const cert_t CERTS[{len(certs)}] = {{")
    d.raw(",\n".join("    " + c for c in certs))
    d.raw("};")
    d.raw(f"static const problem_t PROBLEMS[{len(problems)}] = {{")
    d.raw(",\n".join("    " + p for p in problems))
    d.raw("};")
    return d


def _problem(
    d: _RuntimeData,
    pos: int,
    idx: int,
    problem: ConicProblem,
    ctrl: Controller,
    residual_maps: dict[int, np.ndarray | None],
    hints: dict[int, int],
) -> str:
    lo, hi = ctrl.region_hull(idx)
    U0, offset = _first_input(problem)
    hint = hints[idx]
    residual = residual_maps[idx]
    eq = ConeRows.of(problem.cones).zero
    fields = [
        ("index", str(idx)), ("m", str(problem.n_rows)), ("n", str(problem.n_variables)),
        ("b0", d.add(f"p{pos}_b0", problem.b0)), ("Bx", d.add(f"p{pos}_Bx", problem.Bx)),
        ("lo", d.add(f"p{pos}_lo", lo)), ("hi", d.add(f"p{pos}_hi", hi)),
        ("U0", d.add(f"p{pos}_U0", U0)), ("u_off", d.add(f"p{pos}_uoff", offset)),
        ("hint", str(hint)), ("cert", f"&CERTS[{pos}]"),
        ("n_eq", str(len(eq) if residual is not None else 0)),
        ("eq", d.add(f"p{pos}_eq", eq if residual is not None else [0], integer=True)),
        ("eq_map", "NULL" if residual is None else d.add(f"p{pos}_eqmap", residual)),
    ]  # fmt: skip
    return _struct(fields)


def _input_set(d: _RuntimeData, U: CCG) -> None:
    """Π_U's data: U = {c + G ξ : g(ξ) ≤ 1} with G square and invertible, and the constants
    of the runtime's certified gauge bound (:class:`~ccgmpc.runtime.checks.InputProjector`)."""
    project = InputProjector(U).constants()
    if project is None:
        raise ValueError("export needs U to be a box, a ball, an ellipsoid or a product of them")
    d.add("U_C", project.center)
    d.add("U_GINV", project.G_inv)
    _define(d, "U_CENTRED", int(project.centred))
    for name in ("rho_scale", "abs", "c_norm", "inverse"):
        _define(d, f"U_{name.upper()}", getattr(project, name))
    d.raw(f"static const gauge_t U_GAUGE = {_gauge(d, 'U_GAUGE', U.blocks())};")


def _depth(d: _RuntimeData, stem: str, depth: DepthConstants, F: CCG) -> str:
    """The initializer of one ``depth_t``: the constants of the runtime's depth certificate."""
    q, n_g = depth.M.shape
    fields = [
        ("n", str(depth.n)), ("q", str(q)), ("n_g", str(n_g)),
        ("available", str(int(depth.available))), ("gauge", _gauge(d, f"{stem}_g", F.blocks())),
        ("M", d.add(f"{stem}_M", depth.M)), ("offset", d.add(f"{stem}_offset", depth.offset)),
    ]  # fmt: skip
    scalars = {
        "beta": depth.beta, "g_scale": depth.g_scale, "r_scale": depth.r_scale,
        "e_scale": depth.e_scale, "m_norm": depth.m_norm, "cb_norm": depth.cb_norm,
    }  # fmt: skip
    return _struct(fields + [(k, c_double(v)) for k, v in scalars.items()])


def _handover(d: _RuntimeData, ctrl: Controller) -> None:
    """The handover's stages but the exact conic test: the box, the inner map and the
    box-ellipsoid test, each certified by the depth bound at 1 + τ_c
    (:mod:`ccgmpc.runtime.handover_decision`)."""
    F = ctrl.terminal
    h = ctrl.handover_constants()
    _define(d, "HO_ALLOWED", int(ctrl.handover.lqr_allowed))
    _define(d, "HO_LIMIT", h.limit)
    _define(d, "HO_Q", h.depth.M.shape[0])
    d.add("HO_LO", h.box_lo)
    d.add("HO_HI", h.box_hi)
    d.add("HO_C", h.c)
    _define(d, "HO_INNER", int(h.inner_map is not None))
    _define(d, "HO_NG", F.n_generators)
    d.add("HO_INNER_MAP", _or_zero(h.inner_map))
    d.raw(f"static const depth_t HO_DEPTH = {_depth(d, 'HO_DEPTH', h.depth, F)};")
    test = h.box_ellipsoid
    _define(d, "BE_PRESENT", int(test is not None))
    _define(d, "BE_NL", test.H.shape[1] if test is not None else 1)
    _define(d, "BE_E", test.e.start if test is not None else 0)
    _define(d, "BE_STEPS", handover_test.GRADIENT_STEPS)
    _define(d, "BE_NEWTON", handover_test.NEWTON_STEPS)
    _define(d, "BE_MARGIN", handover_test.EXCLUSION_MARGIN)
    _define(d, "BE_SHAVE", handover_test.SHAVE)
    _define(d, "BE_STEP", test.step if test is not None else 0.0)
    for name, attr in (("BE_C", "c"), ("BE_GE_INV", "G_e_inv"), ("BE_H", "H"),
                       ("BE_H_PINV", "H_pinv"), ("BE_GL", "G_l")):  # fmt: skip
        d.add(name, _or_zero(None if test is None else getattr(test, attr)))
    d.add("BE_LIN", test.lin if test is not None else [0], integer=True)


# ---------------------------------------------------------------------- files and sizes
def _write(
    out: Path,
    prefix: str,
    source: Path,
    build_id: str,
    dims: tuple[int, int],
    solvers: _SolverData,
    data: _RuntimeData,
) -> tuple[str, ...]:
    package = resources.files("ccgmpc.runtime")
    for name in RUNTIME_SOURCES:
        (out / name).write_text(package.joinpath(name).read_text())
    sizes = {
        "@SOURCE@": source.name, "@BUILD_ID@": build_id,
        "@NX@": str(dims[0]), "@NU@": str(dims[1]),
        "@N_PROBLEMS@": str(len(solvers.residual_maps)),
        "@IPM_DWORK@": str(solvers.ipm_dwork), "@POLISH_DWORK@": str(solvers.polish_dwork),
        "@POLISH_IWORK@": str(solvers.polish_iwork), "@MAX_ROWS@": str(solvers.max_rows),
        "@MAX_VARS@": str(solvers.max_vars), "@MAX_XI@": str(data.max_xi),
        "@MAX_W@": str(data.max_w),
    }  # fmt: skip
    templates = resources.files("ccgmpc.export").joinpath("templates")
    written = [*RUNTIME_SOURCES]
    for template, target in TEMPLATES.items():
        text = templates.joinpath(template).read_text()
        if template in ("ipm_unit.c", "polish_unit.c"):
            unit = solvers.ipm if template == "ipm_unit.c" else solvers.polish
            solver = package.joinpath(template.replace("_unit", "")).read_text()
            text = text.replace("@DATA@", unit.text()).replace("@RENAMES@", _renames(solver))
        for key, value in sizes.items():
            text = text.replace(key, value)
        name = target.format(p=prefix)
        (out / name).write_text(_prefixed(text, prefix))
        written.append(name)
    data_name = f"{prefix}_data.h"
    header = f"/* {prefix}: the build's data ({source.name}), generated by `ccgmpc export`. */\n"
    (out / data_name).write_text(header + data.text())
    written.append(data_name)
    return tuple(sorted(written))


EXTERNAL = re.compile(r"^(?!static\b)(?:[A-Za-z_]\w*[\s*]+)+(ccg_\w+)\s*\(", re.MULTILINE)
"""A definition or declaration, at the start of a line, of a function of external linkage."""


def _renames(source: str) -> str:
    """``#define name ccgx_name`` for every external function of a solver source, so that
    two exported libraries link into one program."""
    names = sorted(set(EXTERNAL.findall(source)))
    return "\n".join(f"#define {name} ccgx_{name}" for name in names)


def _prefixed(text: str, prefix: str) -> str:
    """The template's placeholder names ccgx / CCGX replaced by the prefix."""
    return text.replace("CCGX", prefix.upper()).replace("ccgx", prefix)


def compiler() -> str | None:
    """The C compiler ``make`` will use (``cc``, else ``gcc``, else ``clang``), or None."""
    return next((c for c in ("cc", "gcc", "clang") if shutil.which(c)), None)


def _compiled(out: Path) -> bool:
    """``make`` in ``out`` with the first compiler found; False without compiler or make.
    A failing build raises ValueError with the compiler's first error line."""
    cc = compiler()
    if cc is None or shutil.which("make") is None:
        return False
    run = subprocess.run(["make", "-s", "-C", str(out), f"CC={cc}"], capture_output=True, text=True)
    if run.returncode:
        first = next((line for line in run.stderr.splitlines() if "error" in line), run.stderr)
        raise ValueError(f"the exported library does not compile: {first.strip()}")
    return True


def _flash(out: Path, prefix: str) -> int:
    """The text column of ``size`` (code and read-only data) summed over the objects."""
    objects = [str(out / f"{prefix}{part}.o") for part in ("", "_ipm", "_polish")]
    run = subprocess.run(["size", *objects], capture_output=True, text=True, check=True)
    return sum(int(line.split()[0]) for line in run.stdout.splitlines()[1:])


def _ram(out: Path) -> int:
    """sizeof the workspace, as the compiled example reports it."""
    run = subprocess.run([str(out / "example"), "--sizes"], capture_output=True, text=True)
    return int(run.stdout.split()[1])
