"""Generated solvers at build time: QOCOGEN C code per problem, compiled into shared objects.

For each :class:`~ccgmpc.data.conic.ConicProblem` of a cache file the QOCO data
(:func:`ccgmpc.runtime.generated.qoco_rows`) is handed to QOCOGEN, which writes a
library-free C solver specialised to that problem (its KKT sparsity, permutation
and LDLᵀ factorisation unrolled).  A small glue file adds the entry points the
runtime calls through ctypes, and the machine's C compiler builds
``<cache stem>.codegen/<platform tag>/idx_NNN.so`` at ``-O1`` (as fast at run time
as ``-O2`` for these problems, and less than half the compile time).  No
``-march=native``: the objects must not fault on another CPU of the same platform.

``manifest.json`` next to them records, per index, the SHA-256 of the shared object
and of the problem data it was generated from, plus the generator, compiler, flags
and compile times.  The manifest's own SHA-256 is stored in the cache file's
``/codegen`` attrs under the platform tag (rewritten atomically), which is what the
runtime verifies before any ``dlopen``.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import io
import json
import os
import shlex
import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import scipy.sparse as sp

from ccgmpc.data.codegen_layout import (
    CODEGEN_GROUP,
    GENERATOR,
    GLUE_ABI,
    MANIFEST,
    codegen_dir,
    file_sha256,
    library_name,
    platform_tag,
    problem_digest,
    qoco_rows,
    verify_generated,
)
from ccgmpc.data.conic import ConicProblem

OPT_FLAGS = ("-O1", "-fPIC", "-shared", "-DDISABLE_PRINTING")
SOURCES = ("qoco_custom.c", "cone.c", "utils.c", "ldl.c", "kkt.c")
STAGE_LOCK = ".lock"
JOBS = min(2, os.cpu_count() or 1)
"""Compilers run at once by default."""
COMPILE_TIMEOUT = 900.0
"""Seconds one compile may take before it counts as failed."""

_GLUE = """\
#include <stddef.h>
#include "qoco_custom.h"

size_t ccg_workspace_size(void) { return sizeof(Workspace); }

void ccg_dims(int* nmp) { nmp[0] = %(n)d; nmp[1] = %(m)d; nmp[2] = %(p)d; }

void ccg_init(Workspace* w, int max_iters, double abstol, double reltol,
              double abstol_inacc, double reltol_inacc) {
   set_default_settings(w);
   w->settings.max_iters = max_iters;
   w->settings.abstol = abstol;
   w->settings.reltol = reltol;
   w->settings.abstol_inacc = abstol_inacc;
   w->settings.reltol_inacc = reltol_inacc;
   w->settings.verbose = 0;
}

int ccg_abi(void) { return %(abi)d; }

int ccg_solve(Workspace* w, double* b, double* h, double* x, double* y, double* z,
              int* iters) {
   load_data(w);
   update_b(w, b);
   update_h(w, h);
   qoco_custom_solve(w);
   for (int i = 0; i < %(n)d; ++i) x[i] = w->sol.x[i];
   for (int i = 0; i < %(p)d; ++i) y[i] = w->sol.y[i];
   for (int i = 0; i < %(m)d; ++i) z[i] = w->sol.z[i];
   *iters = w->sol.iters;
   return (int)w->sol.status;
}
"""


class CodegenError(RuntimeError):
    """Generating or compiling failed; ``str(err)`` is one line."""


@dataclass(frozen=True)
class CodegenReport:
    """What :func:`generate_solvers` did: the directory, the compiler, seconds per index
    (generation, compilation) and the manifest's SHA-256."""

    directory: Path
    compiler: str
    generate_seconds: dict[int, float]
    compile_seconds: dict[int, float]
    manifest_sha256: str


def find_compiler() -> str | None:
    """The C compiler to use: ``$CC`` if set (``None`` when it is not an executable),
    else ``cc`` or ``gcc`` on PATH."""
    cc = os.environ.get("CC")
    if cc:
        words = shlex.split(cc)
        return cc if words and shutil.which(words[0]) else None
    for name in ("cc", "gcc"):
        found = shutil.which(name)
        if found:
            return found
    return None


def codegen_available() -> str | None:
    """``None`` if generated solvers can be built here, else the one-line reason."""
    try:
        import qocogen  # noqa: F401
    except ImportError:
        return "qocogen is not installed (pip install 'ccgmpc[codegen]')"
    if find_compiler() is None:
        cc = os.environ.get("CC")
        return f"the C compiler CC={cc!r} is not found" if cc else "no C compiler found"
    return None


def _int32(M: sp.spmatrix) -> sp.csc_matrix:
    out = sp.csc_matrix(M, dtype=np.float64)
    out.indices = out.indices.astype(np.int32)
    out.indptr = out.indptr.astype(np.int32)
    return out


def generate_source(problem: ConicProblem, out_dir: Path) -> Path:
    """Write QOCOGEN's solver for ``problem`` plus the glue into ``out_dir/qoco_custom``."""
    from qocogen import generate_solver

    eq, cone, n_nonneg, soc = qoco_rows(problem)
    A = problem.A.tocsr()
    out_dir.mkdir(parents=True, exist_ok=True)
    with contextlib.redirect_stdout(io.StringIO()):
        generate_solver(
            problem.n_variables,
            int(cone.size),
            int(eq.size),
            _int32(sp.triu(problem.P, format="csc")),
            np.asarray(problem.q, dtype=np.float64),
            _int32(A[eq]) if eq.size else None,
            np.asarray(problem.b0[eq], dtype=np.float64) if eq.size else None,
            _int32(A[cone]),
            np.asarray(problem.b0[cone], dtype=np.float64),
            n_nonneg,
            len(soc),
            np.asarray(soc, dtype=np.int32),
            output_dir=str(out_dir),
            name="qoco_custom",
        )
    src = out_dir / "qoco_custom"
    sizes = {"n": problem.n_variables, "m": int(cone.size), "p": int(eq.size)}
    glue = _GLUE % {**sizes, "abi": GLUE_ABI}
    (src / "ccg_glue.c").write_text(glue)
    return src


def compile_library(src: Path, target: Path, compiler: str) -> float:
    """Compile the solver in ``src`` into the shared object ``target``; seconds taken."""
    cmd = [
        *shlex.split(compiler),
        *OPT_FLAGS,
        *(str(src / name) for name in (*SOURCES, "ccg_glue.c")),
        "-o",
        str(target),
        "-lm",
    ]
    start = time.perf_counter()
    try:
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=COMPILE_TIMEOUT)
    except (OSError, subprocess.TimeoutExpired) as err:
        raise CodegenError(f"{compiler} failed: {' '.join(str(err).split())}") from None
    if run.returncode != 0:
        first = next((ln for ln in run.stderr.splitlines() if "error" in ln), run.stderr.strip())
        raise CodegenError(f"{compiler} exited with {run.returncode}: {first[:200]}")
    return time.perf_counter() - start


def generate_solvers(
    cache_file: str | Path,
    problems: Sequence[ConicProblem],
    progress: Callable[[int, float], None] | None = None,
    jobs: int = JOBS,
) -> CodegenReport:
    """Generate, compile and record the solvers of ``problems`` next to ``cache_file``.

    Raises :class:`CodegenError` (one line) when qocogen or the compiler is missing or
    a compile fails; the cache file is then left as it was.  ``progress(index, seconds)``
    is called after each compile.  Up to ``jobs`` compilers run at once while the next
    sources are generated.
    """
    import qocogen

    why = codegen_available()
    if why is not None:
        raise CodegenError(why)
    compiler = find_compiler()
    assert compiler is not None
    target = codegen_dir(cache_file)
    target.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_stages(target)
    stage = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}."))
    lock_fd = os.open(stage / STAGE_LOCK, os.O_CREAT | os.O_RDWR, 0o600)
    fcntl.flock(lock_fd, fcntl.LOCK_EX)
    gen_s: dict[int, float] = {}
    comp_s: dict[int, float] = {}
    lock = threading.Lock()

    def one(problem: ConicProblem) -> dict[str, object]:
        with lock:  # QOCOGEN prints; stdout is redirected around it, one at a time
            t0 = time.perf_counter()
            src = generate_source(problem, stage / f"src_{problem.index:03d}")
            gen_s[problem.index] = time.perf_counter() - t0
        lib = stage / library_name(problem.index)
        comp_s[problem.index] = compile_library(src, lib, compiler)
        shutil.rmtree(src.parent)
        if progress is not None:
            progress(problem.index, comp_s[problem.index])
        return {
            "index": problem.index,
            "file": lib.name,
            "sha256": file_sha256(lib),
            "problem_sha256": problem_digest(problem),
            "generate_seconds": round(gen_s[problem.index], 3),
            "compile_seconds": round(comp_s[problem.index], 3),
        }

    try:
        with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
            libraries = list(pool.map(one, problems))
        manifest = {
            "generator": f"{GENERATOR} {getattr(qocogen, '__version__', _version('qocogen'))}",
            "compiler": compiler,
            "compiler_version": _compiler_version(compiler),
            "flags": list(OPT_FLAGS),
            "glue_abi": GLUE_ABI,
            "platform": platform_tag(),
            "cache_file": Path(cache_file).name,
            "libraries": libraries,
        }
        raw = (json.dumps(manifest, indent=1) + "\n").encode()
        (stage / MANIFEST).write_bytes(raw)
        digest = record_manifest_digest(cache_file, raw)
        (stage / STAGE_LOCK).unlink()
        if target.exists():
            shutil.rmtree(target)
        os.replace(stage, target)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    finally:
        os.close(lock_fd)
    return CodegenReport(target, compiler, gen_s, comp_s, digest)


def _remove_stale_stages(target: Path) -> None:
    """Remove the staging directories ``.<tag>.*`` of builds that died (killed mid-compile).

    A live build holds an exclusive ``flock`` on its ``.lock`` file; a directory whose
    lock can be taken, or that has no lock an hour after it was made, is stale.
    """
    for old in target.parent.glob(f".{target.name}.*"):
        try:
            fd = os.open(old / STAGE_LOCK, os.O_RDONLY)
        except OSError:
            with contextlib.suppress(OSError):
                if time.time() - old.stat().st_mtime > 3600:
                    shutil.rmtree(old, ignore_errors=True)
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            shutil.rmtree(old, ignore_errors=True)
        except OSError:
            pass
        finally:
            os.close(fd)


def run_codegen(
    cache_file: str | Path, problems: Sequence[ConicProblem], required: bool = False
) -> str:
    """The build's codegen step, as one line for the user; never raises a CodegenError.

    Up-to-date verified solvers are kept.  Without qocogen or a compiler the controller
    uses its other backends (said as such; ``required`` only changes the wording), and
    so after a failed generation or compilation.
    """
    done, why = verify_generated(cache_file, problems)
    if done is not None:
        return f"generated solvers up to date: {why}"
    missing = codegen_available()
    if missing is not None:
        lead = "--codegen not possible" if required else "no generated solvers"
        return f"{lead}: {missing}; the controller uses its other backends"
    try:
        report = generate_solvers(cache_file, problems)
    except (CodegenError, OSError, ValueError) as err:
        detail = " ".join(str(err).split())[:300]
        return f"generated solvers failed ({detail}); the controller uses its other backends"
    worst = max(report.compile_seconds.values(), default=0.0)
    total = sum(report.compile_seconds.values())
    return (
        f"generated solvers: {len(report.compile_seconds)} compiled by {report.compiler} "
        f"({' '.join(OPT_FLAGS[:1])}) in {total:.1f} s, longest {worst:.1f} s, "
        f"in {report.directory}"
    )


def record_manifest_digest(cache_file: str | Path, manifest: bytes) -> str:
    """Store sha256(manifest) in ``/codegen`` attrs under this platform's tag.

    The cache file is copied, updated and renamed over itself, so a reader sees
    either the old or the new file, never a partial one.  When the file carries the
    cache checksum (``/meta`` ``part_digests``, ``checksum``), it is verified first
    and then recomputed with ``/codegen`` included, so the manifest digest is itself
    covered by the cache file's integrity check.
    """
    digest = hashlib.sha256(manifest).hexdigest()
    tag = platform_tag()
    path = Path(cache_file)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        shutil.copyfile(path, tmp)
        with h5py.File(tmp, "a") as f:
            _reseal(f, lambda: f.require_group(CODEGEN_GROUP).attrs.__setitem__(tag, digest))
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        shutil.copymode(path, tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return digest


def _reseal(f: h5py.File, change: Callable[[], None]) -> None:
    """Apply ``change`` to an open cache file, keeping its checksum valid (see above).

    Raises :class:`CodegenError` when the stored checksum does not match the file
    before the change: a damaged file is never re-sealed.
    """
    meta = f["meta"]
    if "checksum" not in meta.attrs:
        change()
        return
    from ccgmpc.data import hdf5

    before = hdf5.part_digests(f, hdf5.Limits(1 << 62))
    if hdf5.checksum(before) != str(meta.attrs["checksum"]):
        raise CodegenError(f"{f.filename}: the cache checksum does not match; rebuild with --force")
    change()
    hdf5.seal(f)


def _version(package: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(package)
    except PackageNotFoundError:
        return "unknown"


def _compiler_version(compiler: str) -> str:
    try:
        run = subprocess.run(
            [*shlex.split(compiler), "--version"], capture_output=True, text=True, timeout=30
        )
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    return (run.stdout.splitlines() or ["unknown"])[0]
