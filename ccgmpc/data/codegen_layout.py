"""Where a build's generated solvers live, and how they are verified before any load.

``ccgmpc build --codegen`` writes one QOCOGEN solver per problem into
``<cache dir>/<stem>.codegen/<platform tag>/idx_NNN.so`` with a ``manifest.json``
listing each library's SHA-256 and the digest of the problem data it was made
from; the cache file records the manifest's own SHA-256 per platform.  The
offline writer (:mod:`ccgmpc.offline.codegen`) and the online loader
(:mod:`ccgmpc.runtime.generated`) share this layout through the data layer, so the
offline side never imports the runtime.
"""

from __future__ import annotations

import hashlib
import json
import sys
import sysconfig
from collections.abc import Sequence
from pathlib import Path

import h5py
import numpy as np

from ccgmpc.data.conic import ConeRows, ConicProblem

MANIFEST = "manifest.json"
CODEGEN_GROUP = "codegen"
"""HDF5 group of the cache file whose attrs map a platform tag to its manifest's SHA-256."""
GENERATOR = "qocogen"
GLUE_ABI = 2
"""Version of the entry points below; a library of another version is refused."""


def platform_tag() -> str:
    """``<sysconfig platform>-<interpreter cache tag>``, e.g. ``linux-x86_64-cpython-312``:
    shared objects are only used on the platform they were compiled for."""
    tag = f"{sysconfig.get_platform()}-{sys.implementation.cache_tag}"
    return tag.replace("/", "_").replace(" ", "_")


def codegen_dir(cache_file: str | Path) -> Path:
    """``<cache dir>/<cache file stem>.codegen/<platform tag>``."""
    path = Path(cache_file)
    return path.with_name(f"{path.stem}.codegen") / platform_tag()


def library_name(index: int) -> str:
    return f"idx_{index:03d}.so"


def qoco_rows(problem: ConicProblem) -> tuple[np.ndarray, np.ndarray, int, list[int]]:
    """(equality rows, cone rows, l, SOC sizes) of the QOCO form in the module docstring."""
    rows = ConeRows.of(problem.cones)
    cone_rows = np.concatenate([rows.nonneg, np.flatnonzero(rows.kinds == "soc")]).astype(np.intp)
    soc = [d for k, d in problem.cones if k == "soc"]
    return rows.zero, cone_rows, int(rows.nonneg.size), soc


def problem_digest(problem: ConicProblem) -> str:
    """SHA-256 over everything a generated solver is specialised to: P, q, A (CSC arrays),
    b₀, the cone list and the index (b₀ enters the generated defaults only)."""
    h = hashlib.sha256()
    h.update(f"{problem.index}:{problem.cones}:{problem.A.shape}".encode())
    for mat in (problem.P.tocsc(), problem.A.tocsc()):
        for arr in (mat.data.astype(np.float64), mat.indices.astype(np.int64)):
            h.update(np.ascontiguousarray(arr).tobytes())
        h.update(np.ascontiguousarray(mat.indptr.astype(np.int64)).tobytes())
    for vec in (problem.q, problem.b0):
        h.update(np.ascontiguousarray(vec, dtype=np.float64).tobytes())
    return h.hexdigest()


def file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def stored_manifest_digest(cache_file: str | Path, tag: str | None = None) -> str | None:
    """The manifest SHA-256 recorded in the cache file for ``tag`` (this platform)."""
    try:
        with h5py.File(cache_file, "r", locking=False) as f:
            group = f.get(CODEGEN_GROUP)
            if not isinstance(group, h5py.Group):
                return None
            value = group.attrs.get(tag or platform_tag())
    except OSError:
        return None
    return None if value is None else str(value)


def verify_generated(
    cache_file: str | Path, problems: Sequence[ConicProblem]
) -> tuple[dict[int, Path] | None, str]:
    """The verified shared object of every problem by index, or ``None`` and the reason.

    Checks, in order and without loading anything: the manifest exists, its SHA-256
    equals the digest the cache file records for this platform, it lists every
    problem with the digest of exactly this problem's data, and every shared
    object's SHA-256 matches its entry.
    """
    directory = codegen_dir(cache_file)
    manifest_path = directory / MANIFEST
    if not manifest_path.is_file():
        return None, f"no generated solvers for {platform_tag()} (build with --codegen)"
    raw = manifest_path.read_bytes()
    expected = stored_manifest_digest(cache_file)
    if expected is None:
        return None, "the cache file records no generated solvers for this platform"
    if hashlib.sha256(raw).hexdigest() != expected:
        return None, f"{manifest_path} does not match the digest in the cache file"
    try:
        entries = {int(e["index"]): e for e in json.loads(raw)["libraries"]}
    except (ValueError, KeyError, TypeError) as err:
        return None, f"{manifest_path} is unreadable ({err})"
    libraries: dict[int, Path] = {}
    for problem in problems:
        entry = entries.get(problem.index)
        if entry is None:
            return None, f"no generated solver for index {problem.index}"
        if entry.get("problem_sha256") != problem_digest(problem):
            return None, f"the generated solver for index {problem.index} is for other data"
        lib = directory / library_name(problem.index)
        if not lib.is_file():
            return None, f"{lib} is missing"
        if file_sha256(lib) != entry.get("sha256"):
            return None, f"{lib} fails its SHA-256 check"
        libraries[problem.index] = lib
    return libraries, f"{len(libraries)} generated solvers verified ({platform_tag()})"
