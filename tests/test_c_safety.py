"""The compiled core cannot be driven out of bounds (ipm.c, polish.c).

* Every invariant the C code relies on is checked by the ``ConicProblem`` constructor, the
  one place a problem enters the runtime: each entry point (DenseIPM, Polisher,
  Controller(...), Controller.from_artifacts, Controller.load) meets a violating problem
  as one clear ValueError.
* The ctypes mirrors of the C structs are checked against the layout each library reports;
  a wrong mirror is refused in one line and the portable path runs.
* Buffers C writes into are private and exposed read-only; rebinding raises AttributeError.
* The zero padding ipm.c's kernels read is zero, and its check sees a non-zero pad.
* Both files compile warning-free as C99 with gcc and clang, with and without the vector
  extension, and a failed compilation leaves a working install that says so.
* Under AddressSanitizer and UBSan, the libraries are driven through the Python API over
  every problem of the default build, the bad problems and hostile right-hand sides.
"""

from __future__ import annotations

import ctypes
import dataclasses
import json
import os
import pickle
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import clarabel
import h5py
import numpy as np
import pytest
import scipy.sparse as sp

import ccgmpc.runtime.ipm as ipm
import ccgmpc.runtime.polish as polish
from ccgmpc.data import hdf5
from ccgmpc.data.conic import ConeRows, ConicProblem, clarabel_cones, clarabel_settings
from ccgmpc.data.reader import read_artifacts
from ccgmpc.runtime import Controller
from ccgmpc.runtime.ipm import DenseIPM
from ccgmpc.runtime.native import LIBRARY_DIR_VARIABLE, load_extension
from ccgmpc.runtime.polish import KKTTolerances, Polisher

ROOT = Path(__file__).resolve().parents[1]
RUNTIME = ROOT / "ccgmpc" / "runtime"
_IPM, _WHY_IPM = ipm.compiled_library()
_POLISH, _WHY_POLISH = polish.compiled_library()
needs_c = pytest.mark.skipif(
    _IPM is None or _POLISH is None, reason=f"no compiled core: {_WHY_IPM}; {_WHY_POLISH}"
)


# ---------------------------------------------------------------------- problems
def _fields(seed: int = 0, cones: tuple[tuple[str, int], ...] | None = None) -> dict[str, Any]:
    """A feasible problem with every kind of cone, SOC blocks of size 1 and 2 among them, and
    sizes that are not multiples of 4 (ipm.c pads to 4): min ½‖z‖² + qᵀz over the cones."""
    cones = cones or (("zero", 2), ("nonneg", 3), ("soc", 1), ("soc", 2), ("soc", 5))
    rng = np.random.default_rng(seed)
    m, n = sum(d for _, d in cones), 7
    A = rng.standard_normal((m, n))
    z0 = rng.standard_normal(n)
    s0 = np.zeros(m)
    row = 0
    for kind, d in cones:
        if kind == "nonneg":
            s0[row : row + d] = 1.0
        elif kind == "soc":
            s0[row] = 2.0 + np.linalg.norm(s0[row + 1 : row + d])
        row += d
    return {
        "index": 1, "role": "state_index", "P": sp.csc_matrix(np.eye(n)),
        "q": rng.standard_normal(n), "A": sp.csc_matrix(A), "b0": A @ z0 + s0,
        "Bx": np.zeros((m, 1)), "cones": cones, "u_slice": (0, 1), "x_slice": (1, 2),
        "n_u": 1, "n_x": 1,
    }  # fmt: skip


HAND_CONES = [
    (("zero", 2), ("nonneg", 3), ("soc", 1), ("soc", 2), ("soc", 5)),
    (("soc", 1),) * 3 + (("nonneg", 1),),
    (("soc", 9), ("zero", 1), ("soc", 3)),
    (("nonneg", 4),),
]


def _clarabel(p: ConicProblem) -> Any:
    """Clarabel's solution at b₀ to 1e-8 (the independent reference)."""
    tight = {"tol_gap_abs": 1e-8, "tol_gap_rel": 1e-8, "tol_feas": 1e-8}
    sol = clarabel.DefaultSolver(
        sp.triu(p.P, format="csc"), p.q, p.A, p.b0, clarabel_cones(p.cones),
        clarabel_settings(tight),
    ).solve()  # fmt: skip
    assert str(sol.status) == "Solved", sol.status
    return sol


def _problem(**changes: Any) -> ConicProblem:
    return ConicProblem(**{**_fields(), **changes})


def _indefinite() -> sp.csc_matrix:
    P = np.eye(7)
    P[3, 3] = -1e-3
    return sp.csc_matrix(P)


def _lower_mismatch() -> sp.csc_matrix:
    P = np.eye(7)
    P[0, 1], P[1, 0] = 0.5, 0.25
    return sp.csc_matrix(P)


def _with(name: str, index: tuple[int, ...], value: float) -> Callable[[], Any]:
    def make() -> Any:
        f = _fields()[name]
        f = f.toarray() if sp.issparse(f) else f.copy()
        f[index] = value
        return sp.csc_matrix(f) if name in ("P", "A") else f

    return make


BASE_CONES = _fields()["cones"]
BAD: dict[str, tuple[Callable[[], dict[str, Any]], str]] = {
    "zero-size SOC": (lambda: {"cones": (("soc", 0), *BASE_CONES)}, "dimension >= 1"),
    "zero-size nonneg": (lambda: {"cones": (*BASE_CONES, ("nonneg", 0))}, "dimension >= 1"),
    "negative size": (
        lambda: {"cones": (("nonneg", -1), ("nonneg", 4), *BASE_CONES[1:])},
        "dimension >= 1",
    ),
    "float size": (lambda: {"cones": (("soc", 2.0), *BASE_CONES[1:])}, "dimension >= 1"),
    "bool size": (lambda: {"cones": (("soc", True), ("zero", 1), *BASE_CONES[1:])}, "dimension"),
    "unknown kind": (lambda: {"cones": (("psd", 2), *BASE_CONES[1:])}, "cone kinds"),
    "not pairs": (lambda: {"cones": (("soc",), *BASE_CONES)}, "(kind, dim) pairs"),
    "rows not covered": (lambda: {"cones": BASE_CONES[:-1]}, "sum to 8, not 13 rows"),
    "q NaN": (lambda: {"q": _with("q", (2,), np.nan)()}, "q has non-finite"),
    "A inf": (lambda: {"A": _with("A", (3, 1), np.inf)()}, "A has non-finite"),
    "b0 NaN": (lambda: {"b0": _with("b0", (0,), np.nan)()}, "b0 has non-finite"),
    "Bx inf": (lambda: {"Bx": _with("Bx", (4, 0), -np.inf)()}, "Bx has non-finite"),
    "P NaN": (lambda: {"P": _with("P", (1, 1), np.nan)()}, "P has non-finite"),
    "P indefinite": (lambda: {"P": _indefinite()}, "not positive semidefinite"),
    "P lower ≠ upper": (lambda: {"P": _lower_mismatch()}, "upper triangle or be symmetric"),
    "P shape": (lambda: {"P": sp.csc_matrix(np.eye(6))}, "P must be 7×7"),
    "P dense": (lambda: {"P": np.eye(7)}, "P must be a scipy sparse matrix"),
    "A shape": (lambda: {"A": sp.csc_matrix(np.ones((13, 6)))}, "A must be 13×7"),
    "Bx shape": (lambda: {"Bx": np.zeros((13, 2))}, "Bx must be 13×1"),
    "q 2-D": (lambda: {"q": np.zeros((7, 1))}, "q must be a 1-dimensional"),
    "u_slice outside z": (lambda: {"u_slice": (6, 8)}, "u_slice (6, 8)"),
    "x_slice reversed": (lambda: {"x_slice": (3, 2)}, "x_slice (3, 2)"),
    "n_u zero": (lambda: {"n_u": 0}, "n_u"),
    "role": (lambda: {"role": "other"}, "role must be one of"),
    "lift alone": (lambda: {"lift": sp.csc_matrix(np.eye(7))}, "given together"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_violating_problem_is_refused_by_its_constructor(case: str) -> None:
    """Each invariant of ipm.c/polish.c (and of the runtime) breaks the constructor in one
    line, whether the problem is built, replaced or unpickled."""
    changes, words = BAD[case]
    with pytest.raises(ValueError, match=re.escape(words)) as err:
        _problem(**changes())
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match=re.escape(words)):
        dataclasses.replace(_problem(), **changes())


def test_copies_and_pickles_pass_the_constructor() -> None:
    """A problem whose state was changed behind the constructor's back (frozen dataclass,
    forced) is refused when copied or unpickled: both rebuild through the constructor."""
    p = _problem()
    assert pickle.loads(pickle.dumps(p)).cones == p.cones
    object.__setattr__(p, "cones", (("soc", 0), *p.cones))
    with pytest.raises(ValueError, match="dimension >= 1"):
        pickle.loads(pickle.dumps(p))
    with pytest.raises(ValueError, match="dimension >= 1"):
        dataclasses.replace(p)


@needs_c
@pytest.mark.parametrize("case", ["zero-size SOC", "rows not covered", "P indefinite", "b0 NaN"])
def test_dense_solver_and_polish_meet_a_violating_problem_as_value_error(case: str) -> None:
    changes, words = BAD[case]
    with pytest.raises(ValueError, match=re.escape(words)):
        DenseIPM(_problem(**changes()))
    with pytest.raises(ValueError, match=re.escape(words)):
        Polisher(_problem(**changes()), engine="c")


@pytest.fixture(scope="module")
def artifacts(cache_file: Path) -> Any:
    return read_artifacts(cache_file)


def _zero_cone_first(problems: tuple[ConicProblem, ...]) -> list[ConicProblem]:
    first = problems[0]
    return [dataclasses.replace(first, cones=(("soc", 0), *first.cones)), *problems[1:]]


def test_the_controller_meets_a_zero_size_cone_as_value_error(artifacts: Any) -> None:
    a = artifacts
    with pytest.raises(ValueError, match="dimension >= 1"):
        Controller(
            A=a.A, B=a.B, K=a.K, Q=a.Q, R=a.R, P=a.P, N=a.N, n_horizons=a.n_horizons,
            X=a.X, U=a.U, D=a.D, design=a.design, problems=_zero_cone_first(a.problems), Ts=a.Ts,
        )  # fmt: skip
    with pytest.raises(ValueError, match="dimension >= 1"):
        Controller.from_artifacts(
            dataclasses.replace(a, problems=tuple(_zero_cone_first(a.problems)))
        )


def test_a_cache_file_with_a_zero_size_cone_is_refused(cache_file: Path, tmp_path: Path) -> None:
    """A file whose first problem gained a cone ("soc", 0), resealed so that the checksum
    passes: Controller.load refuses it in one line naming the problem and the rule."""
    bad = tmp_path / "zero-cone.h5"
    shutil.copyfile(cache_file, bad)
    with h5py.File(bad, "r+") as f:
        g = f["problems/000"]
        g.attrs["cones"] = json.dumps([["soc", 0], *json.loads(g.attrs["cones"])])
        hdf5.seal(f)
    with pytest.raises(ValueError, match=r"problems/000: every cone has dimension >= 1") as err:
        Controller.load(bad)
    assert "\n" not in str(err.value)


# ---------------------------------------------------------------------- struct layout
class _SwappedIPM(ctypes.Structure):
    """ipm.py's mirror with the double farkas and the int max_iter exchanged."""

    _fields_ = [
        *((f, t) for f, t in ipm._ProblemC._fields_[:-4]),  # type: ignore[misc]
        ("max_iter", ctypes.c_int),
        ("farkas", ctypes.c_double),
        *((f, t) for f, t in ipm._ProblemC._fields_[-2:]),  # type: ignore[misc]
    ]


class _ShortPolish(ctypes.Structure):
    """polish.py's mirror without its last field."""

    _fields_ = list(polish._ProblemC._fields_[:-1])  # type: ignore[misc]


class _WiderPolish(ctypes.Structure):
    """polish.py's mirror with ``newton_steps`` declared as a double."""

    _fields_ = [
        (f, ctypes.c_double if f == "newton_steps" else t)
        for f, t in polish._ProblemC._fields_  # type: ignore[misc]
    ]


@needs_c
@pytest.mark.parametrize(
    ("module", "mirror", "words"),
    [
        ("ipm", _SwappedIPM, "field 21 (max_iter in the mirror) has (offset, size) (144, 8) in C"),
        ("polish", _ShortPolish, "33 fields in C, 32 in the mirror"),
        (
            "polish",
            _WiderPolish,
            "(newton_steps in the mirror) has (offset, size) (184, 4) in C, (184, 8)",
        ),
    ],
)
def test_a_wrong_ctypes_mirror_is_refused_and_the_portable_path_runs(
    module: str, mirror: type[ctypes.Structure], words: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    names = {"ipm": ("ccg_ipm_abi", ipm.IPM_ABI), "polish": ("ccg_polish_abi", polish.POLISH_ABI)}
    symbol, abi = names[module]
    lib, why = load_extension(f"ccgmpc.runtime._{module}", symbol, abi, f"ccg_{module}_layout",
                              mirror)  # fmt: skip
    assert lib is None and "does not match its ctypes mirror" in why and words in why, why
    assert "\n" not in why
    if module == "polish":
        monkeypatch.setattr(polish, "_ProblemC", mirror)
        assert Polisher(_problem()).engine == "numpy"
        with pytest.raises(ValueError, match="does not match its ctypes mirror"):
            Polisher(_problem(), engine="c")
    else:
        monkeypatch.setattr(ipm, "_ProblemC", mirror)
        with pytest.raises(ValueError, match="does not match its ctypes mirror"):
            DenseIPM(_problem())


# ---------------------------------------------------------------------- buffers
def _public_attributes(obj: object) -> list[str]:
    return [k for k in dir(obj) if not k.startswith("_") and not callable(getattr(obj, k))]


@needs_c
def test_no_exposed_buffer_can_be_rebound() -> None:
    """Every public attribute of DenseIPM and Polisher refuses rebinding; ``dual`` is a
    read-only view of the buffer ipm.c writes, and holds the dual Clarabel finds (on a
    problem of non-negative rows, whose dual is unique)."""
    p = ConicProblem(**_fields(3, HAND_CONES[3]))
    solver = DenseIPM(p, tol=1e-10)
    status, _, _, _ = solver.solve(p.b0)
    assert status.usable
    assert _public_attributes(solver) == [
        "compiled",
        "dual",
        "residual_map",
        "residuals",
        "unknowns",
    ]
    for name in _public_attributes(solver):
        with pytest.raises(AttributeError):
            setattr(solver, name, np.zeros(p.n_rows))
    with pytest.raises(AttributeError, match=r"DenseIPM\.dual is read-only: compiled code writes"):
        solver.dual = np.zeros(p.n_rows)
    with pytest.raises(AttributeError, match="read-only"):
        del solver.dual
    with pytest.raises(ValueError, match="read-only"):
        solver.dual[0] = 1.0
    ref = _clarabel(p)
    assert np.abs(solver.dual - np.array(ref.z)).max() <= 1e-6
    pol = Polisher(p)
    assert _public_attributes(pol) == ["compiled", "engine", "tol"]
    for name, value in (
        ("tol", KKTTolerances(primal=1.0)),
        ("engine", "numpy"),
        ("compiled", None),
    ):
        with pytest.raises(AttributeError):
            setattr(pol, name, value)


# ---------------------------------------------------------------------- padding
HOSTILE_B = {
    "NaN": lambda b: np.where(np.arange(b.size) % 3 == 0, np.nan, b),
    "inf": lambda b: np.where(np.arange(b.size) % 2 == 0, np.inf, -b),
    "1e300": lambda b: b * 1e300,
    "subnormal": lambda b: b * 5e-324,
    "-1e300 and subnormal": lambda b: np.where(np.arange(b.size) % 2 == 0, -1e300, 5e-324),
}


@needs_c
def test_the_zero_padding_holds_after_hostile_solves_and_its_check_sees_a_pad() -> None:
    assert [int(_IPM.ccg_ipm_padded(k)) for k in range(10)] == [0, 4, 4, 4, 4, 8, 8, 8, 8, 12]
    p = _problem()
    solver = DenseIPM(p, early_tol=ipm.EARLY_TOL)  # the early stop's paths too
    assert solver.unknowns == 5 and p.n_rows - 2 == 11  # n_w = 5: the rows of G pad to 8
    for bad in HOSTILE_B.values():
        solver.solve(bad(p.b0))
        solver.refine()
        assert solver.padding_is_zero()
    solver.solve(p.b0)
    G = solver._data.arrays[3]
    G.flags.writeable = True
    G[-1, -1] = 1e-300
    assert not solver.padding_is_zero()
    G[-1, -1] = 0.0
    assert solver.padding_is_zero()


@needs_c
def test_a_non_zero_pad_is_refused_where_the_data_is_laid_out(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    laid_out = ipm._padded_rows

    def dirty(lib: ctypes.CDLL, G: np.ndarray) -> np.ndarray:
        padded = laid_out(lib, G)
        padded[-1, -1] = 1.0
        return padded

    monkeypatch.setattr(ipm, "_padded_rows", dirty)
    with pytest.raises(RuntimeError, match="zero padding"):
        DenseIPM(_problem())


# ---------------------------------------------------------------------- portability
COMPILERS = [cc for cc in ("gcc", "clang") if shutil.which(cc)]
STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O0", "-c"]


@pytest.mark.skipif(not COMPILERS, reason="neither gcc nor clang is installed")
@pytest.mark.parametrize("source", ["ipm.c", "polish.c"])
def test_the_c_sources_compile_warning_free_as_c99(source: str, tmp_path: Path) -> None:
    for cc in COMPILERS:
        for extra in ([], ["-DCCG_NO_VECTOR"]):
            cmd = [cc, *STRICT, *extra, str(RUNTIME / source), "-o", str(tmp_path / "x.o")]
            run = subprocess.run(cmd, capture_output=True, text=True, check=False)
            assert run.returncode == 0 and not run.stderr, (cmd, run.stderr)


def _shared_libraries(out: Path, flags: list[str], names: tuple[str, ...]) -> None:
    """``<name>.c`` (ipm, polish) as the plain shared library ``_<name>.so`` in out."""
    for name in names:
        cmd = ["gcc", "-std=c99", "-shared", "-fPIC", *flags, str(RUNTIME / f"{name}.c"),
               "-o", str(out / f"_{name}.so"), "-lm"]  # fmt: skip
        subprocess.run(cmd, check=True, capture_output=True)


DRIVER = "import sys, test_c_safety; test_c_safety.main(sys.argv[1:])"


def _python(env: dict[str, str], *args: str, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", DRIVER, *args],
        cwd=Path(__file__).parent, env={**os.environ, **env}, capture_output=True, text=True,
        timeout=timeout, check=False,
    )  # fmt: skip


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")
def test_the_portable_kernels_give_the_vector_kernels_answers(tmp_path: Path) -> None:
    """ipm.c built with -DCCG_NO_VECTOR (the struct kernels) and loaded through
    CCGMPC_NATIVE_DIR solves the hand problems as the installed build does."""
    _shared_libraries(tmp_path, ["-O1", "-DCCG_NO_VECTOR"], ("ipm",))
    run = _python({LIBRARY_DIR_VARIABLE: str(tmp_path)}, "solutions", timeout=60)
    assert run.returncode == 0, run.stderr
    portable = np.array(json.loads(run.stdout.splitlines()[-1]))
    assert np.abs(portable - np.array(_solutions())).max() <= 1e-7


@needs_c
@pytest.mark.parametrize("cones", HAND_CONES, ids=str)
def test_small_blocks_reach_clarabels_optimum(cones: tuple[tuple[str, int], ...]) -> None:
    """Regression: with second-order blocks of size 1 (every ray through the apex, so the
    step's discriminant is 0 and rounded below it) the dense solver stopped at its first
    iteration with a numerical error.  Its optimum now matches tight Clarabel's."""
    p = ConicProblem(**_fields(HAND_CONES.index(cones), cones))
    status, _, z, _ = DenseIPM(p, tol=1e-9).solve(p.b0)
    ref = _clarabel(p)
    assert status.usable
    assert ConeRows.of(p.cones).violation(p.b0 - p.A @ z) <= 1e-8
    assert abs(0.5 * z @ z + p.q @ z - ref.obj_val) <= 1e-7 * max(1.0, abs(ref.obj_val))


def test_a_failed_compilation_leaves_a_working_install_that_says_so(tmp_path: Path) -> None:
    """setup.py's build_ext with a compiler that does not exist: exit code 0, one line
    naming the portable backend, no extension."""
    (tmp_path / "ccgmpc" / "runtime").mkdir(parents=True)
    shutil.copy(ROOT / "setup.py", tmp_path)
    for f in ("ipm.c", "polish.c", "ccg_common.h"):
        shutil.copy(RUNTIME / f, tmp_path / "ccgmpc" / "runtime")
    run = subprocess.run(
        [sys.executable, "setup.py", "-q", "build_ext", "--inplace"], cwd=tmp_path,
        env={**os.environ, "CC": str(tmp_path / "no-such-cc")}, capture_output=True, text=True,
        check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "the portable backend (Clarabel + numpy polish) is used" in lines[0]
    assert not list((tmp_path / "ccgmpc" / "runtime").glob("*.so"))


# ---------------------------------------------------------------------- sanitizers
def _libasan() -> str | None:
    if shutil.which("gcc") is None:
        return None
    found = subprocess.run(
        ["gcc", "-print-file-name=libasan.so"], capture_output=True, text=True, check=False
    ).stdout.strip()
    return found if os.path.isabs(found) and os.path.exists(found) else None


@pytest.mark.skipif(_libasan() is None, reason="gcc or its libasan is not installed")
def test_the_core_under_address_and_undefined_behaviour_sanitizers(
    cache_file: Path, tmp_path: Path
) -> None:
    """Sanitized ipm.c and polish.c, loaded through CCGMPC_NATIVE_DIR in a subprocess and
    driven by :func:`drive`: exit code 0 and no sanitizer report."""
    flags = ["-O0", "-g", "-fsanitize=address,undefined", "-fno-omit-frame-pointer"]
    _shared_libraries(tmp_path, flags, ("ipm", "polish"))
    env = {
        LIBRARY_DIR_VARIABLE: str(tmp_path),
        "LD_PRELOAD": str(_libasan()),
        "ASAN_OPTIONS": "detect_leaks=0",
        "UBSAN_OPTIONS": "halt_on_error=1:print_stacktrace=1",
    }
    run = _python(env, "drive", str(cache_file), str(tmp_path), timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "runtime error" not in run.stderr and "ERROR: AddressSanitizer" not in run.stderr
    assert "driven" in run.stdout, run.stdout


# ---------------------------------------------------------------------- subprocess side
def _hand_problems() -> list[ConicProblem]:
    return [ConicProblem(**_fields(seed, cones)) for seed, cones in enumerate(HAND_CONES)]


def _solutions() -> list[list[float]]:
    out = []
    for p in _hand_problems():
        status, _, z, _ = DenseIPM(p, tol=1e-10).solve(p.b0)
        assert status.usable
        out.append([float(v) for v in z])
    return out


def drive(cache: str, folder: str) -> None:
    """Every problem of the build and the hand problems, through DenseIPM (solve, refine)
    and the C polish, for the build's states and hostile right-hand sides; every bad
    problem through both constructors; then Controller.load(...).step over states."""
    lib, note = ipm.compiled_library()
    assert lib is not None and lib._name.startswith(folder), (note, _WHY_IPM)
    plib, pnote = polish.compiled_library()
    assert plib is not None and plib._name.startswith(folder), pnote
    a = read_artifacts(cache)
    rng = np.random.default_rng(7)
    problems = [*a.problems, *_hand_problems()]
    count = 0
    for p in problems:
        solver, pol = DenseIPM(p, early_tol=ipm.EARLY_TOL), Polisher(p, engine="c")
        states = [np.zeros(p.n_x), *(rng.standard_normal(p.n_x) * s for s in (0.1, 1.0, 10.0))]
        rhs = [p.b(x) for x in states]
        rhs += [bad(rhs[0]) for bad in HOSTILE_B.values()]
        rhs += [rhs[1] + rng.standard_normal(p.n_rows) * 1e3]
        for b in rhs:
            _, _, z, _ = solver.solve(b)
            z2, _ = solver.refine()
            for zz in (z, z2):
                pol.polish(zz, b, np.array(solver.dual))
            pol.polish(np.full(p.n_variables, np.nan), b, np.full(p.n_rows, np.inf))
            count += 1
        assert solver.padding_is_zero()
    for changes, _ in BAD.values():
        for make in (DenseIPM, Polisher):
            try:
                make(_problem(**changes()))
            except ValueError:
                continue
            raise AssertionError("a bad problem was accepted")
    c = Controller.load(cache)
    for x in [np.zeros(c.n_x), *(rng.standard_normal(c.n_x) * 0.5 for _ in range(20))]:
        c.step(x)
    print(f"driven {count} right-hand sides over {len(problems)} problems")


def main(argv: list[str]) -> None:
    if argv[0] == "drive":
        drive(argv[1], argv[2])
    else:
        print(json.dumps(_solutions()))
