"""The build's HDF5 file: everything the runtime needs, written atomically, read with checks.

Layout (``NNN`` are zero-padded indices)::

    /meta                 attrs format="ccgmpc", schema_version, package_version,
                          name, mode, spec_hash, complete (written last)
    /spec                 the spec file text
    /model                datasets A, B, K, P, Q, R, A_cl; attrs Ts, N, Nc and
                          groups, state_labels, input_labels (JSON)
    /sets/X, /sets/U, /sets/D                         CCGs (CCG.to_hdf5)
    /design               attrs mode, terminal_method, timings (JSON)
    /design/sequence/NNN  sequence[j]; /design/tightened/NNN  tightened[j]
    /design/handover      the Handover fields: arrays as datasets, scalars as attrs,
                          None fields left out
    /design/certificate   the certificate as a JSON string
    /problems/NNN         ConicProblems (ConicProblem.to_hdf5), in family order
    /timings              attrs: seconds per build stage

The file is written to a temporary file in the target directory, fsynced and
renamed over the final name, so a reader never sees a partial file under that
name; ``complete`` is set last as a second guard.  This module imports neither
cvxpy nor any build-side code.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
from collections import Counter
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ccgmpc import __version__
from ccgmpc.certificate import Certificate
from ccgmpc.conic_data import ConicProblem
from ccgmpc.design import Design, Handover, Mode
from ccgmpc.sets import CCG

SCHEMA_VERSION = 1
FORMAT = "ccgmpc"
MATRICES = ("A", "B", "K", "P", "Q", "R", "A_cl")
SETS = ("X", "U", "D")
REBUILD = "rebuild with `ccgmpc build --force`"


class CacheError(ValueError):
    """A cache file that cannot be used; ``str(err)`` is one line saying why."""


@dataclass(frozen=True, eq=False)
class Artifacts:
    """Everything one build produces: the spec, the model, the design and the problems."""

    name: str
    spec_text: str
    spec_hash: str
    mode: Mode
    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    A_cl: np.ndarray
    Ts: float
    N: int
    Nc: int
    X: CCG
    U: CCG
    D: CCG
    design: Design
    problems: tuple[ConicProblem, ...]
    groups: dict[str, tuple[int, ...]]
    state_labels: tuple[str, ...]
    input_labels: tuple[str, ...]
    timings: dict[str, float]
    package_version: str = __version__
    schema_version: int = SCHEMA_VERSION


def spec_digest(spec_text: str, mode: Mode) -> str:
    """sha256 hex digest of the spec text, the schema version, the mode and the package version."""
    key = f"{spec_text}\0schema={SCHEMA_VERSION}\0mode={mode}\0ccgmpc={__version__}"
    return hashlib.sha256(key.encode()).hexdigest()


def cache_path(
    name: str, spec_text: str, mode: Mode = "robust", cache_dir: str | Path = "cache"
) -> Path:
    """``<cache_dir>/<name>-<first 12 hex digits of spec_digest>.h5``."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "spec"
    return Path(cache_dir) / f"{safe}-{spec_digest(spec_text, mode)[:12]}.h5"


# ---------------------------------------------------------------------- writing
def write_artifacts(path: str | Path, artifacts: Artifacts) -> Path:
    """Write ``artifacts`` to ``path`` atomically (temp file, fsync, os.replace)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        with h5py.File(tmp, "w") as f:
            _write(f, artifacts)
            f.flush()
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        tmp.chmod(0o666 & ~_umask())
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_directory(target.parent)
    return target


def _write(f: h5py.File, a: Artifacts) -> None:
    meta = f.create_group("meta")
    meta.attrs.update(
        {
            "format": FORMAT,
            "schema_version": a.schema_version,
            "package_version": a.package_version,
            "name": a.name,
            "mode": a.mode,
            "spec_hash": a.spec_hash,
        }
    )
    f.create_dataset("spec", data=a.spec_text)
    model = f.create_group("model")
    for key in MATRICES:
        model.create_dataset(key, data=getattr(a, key))
    model.attrs.update(
        {
            "Ts": a.Ts,
            "N": a.N,
            "Nc": a.Nc,
            "groups": json.dumps({k: list(v) for k, v in a.groups.items()}),
            "state_labels": json.dumps(list(a.state_labels)),
            "input_labels": json.dumps(list(a.input_labels)),
        }
    )
    sets = f.create_group("sets")
    for key in SETS:
        getattr(a, key).to_hdf5(sets.create_group(key))
    _write_design(f.create_group("design"), a.design)
    _write_indexed(f.create_group("problems"), a.problems)
    f.create_group("timings").attrs.update(a.timings)
    meta.attrs["complete"] = True


def _write_design(group: h5py.Group, design: Design) -> None:
    group.attrs.update(
        {
            "mode": design.mode,
            "terminal_method": design.terminal_method,
            "timings": json.dumps(design.timings),
        }
    )
    _write_indexed(group.create_group("sequence"), design.sequence)
    _write_indexed(group.create_group("tightened"), design.tightened)
    handover = group.create_group("handover")
    for f in fields(Handover):
        value = getattr(design.handover, f.name)
        if isinstance(value, np.ndarray):
            handover.create_dataset(f.name, data=value)
        elif value is not None:
            handover.attrs[f.name] = value
    group.create_dataset("certificate", data=design.certificate.to_json())


def _write_indexed(group: h5py.Group, items: tuple[CCG, ...] | tuple[ConicProblem, ...]) -> None:
    for i, item in enumerate(items):
        item.to_hdf5(group.create_group(f"{i:03d}"))


def _umask() -> int:
    """The process umask (mkstemp creates files 0600; the cache file gets the usual mode)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fsync_directory(directory: Path) -> None:
    """Make the rename durable (POSIX); a no-op where directories cannot be opened."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


# ---------------------------------------------------------------------- reading
def read_artifacts(path: str | Path) -> Artifacts:
    """Read a file written by :func:`write_artifacts`; :class:`CacheError` if unusable."""
    source = Path(path)
    if not source.is_file():
        raise CacheError(f"{source}: no such cache file")
    try:
        f = h5py.File(source, "r")
    except OSError:
        raise CacheError(f"{source}: not an HDF5 file or truncated; {REBUILD}") from None
    with f:
        meta = f.get("meta")
        if not isinstance(meta, h5py.Group) or meta.attrs.get("format") != FORMAT:
            raise CacheError(f"{source}: not a ccgmpc cache file (no /meta format={FORMAT!r})")
        schema = int(meta.attrs.get("schema_version", -1))
        if schema != SCHEMA_VERSION:
            raise CacheError(
                f"{source}: written by schema {schema}, this ccgmpc reads schema "
                f"{SCHEMA_VERSION}; {REBUILD}"
            )
        if not bool(meta.attrs.get("complete", False)):
            raise CacheError(f"{source}: incomplete (the write was interrupted); {REBUILD}")
        try:
            return _read(f)
        except (KeyError, ValueError, OSError, TypeError) as err:
            detail = " ".join(str(err).split())
            raise CacheError(f"{source}: damaged ccgmpc file ({detail}); {REBUILD}") from None


def _read(f: h5py.File) -> Artifacts:
    meta, model = f["meta"].attrs, f["model"]
    return Artifacts(
        name=str(meta["name"]),
        spec_text=f["spec"].asstr()[()],
        spec_hash=str(meta["spec_hash"]),
        mode=_mode(meta["mode"]),
        **{key: model[key][()] for key in MATRICES},
        Ts=float(model.attrs["Ts"]),
        N=int(model.attrs["N"]),
        Nc=int(model.attrs["Nc"]),
        **{key: CCG.from_hdf5(f["sets"][key]) for key in SETS},
        design=_read_design(f["design"]),
        problems=tuple(ConicProblem.from_hdf5(g) for g in _indexed(f["problems"])),
        groups={k: tuple(v) for k, v in json.loads(model.attrs["groups"]).items()},
        state_labels=tuple(json.loads(model.attrs["state_labels"])),
        input_labels=tuple(json.loads(model.attrs["input_labels"])),
        timings={k: float(v) for k, v in f["timings"].attrs.items()},
        package_version=str(meta["package_version"]),
        schema_version=int(meta["schema_version"]),
    )


def _read_design(group: h5py.Group) -> Design:
    h = group["handover"]
    handover = Handover(
        **{key: h[key][()] for key in h},
        **{key: value.item() if isinstance(value, np.generic) else value
           for key, value in h.attrs.items()},
    )  # fmt: skip
    return Design(
        mode=_mode(group.attrs["mode"]),
        terminal_method=str(group.attrs["terminal_method"]),
        sequence=tuple(CCG.from_hdf5(g) for g in _indexed(group["sequence"])),
        tightened=tuple(CCG.from_hdf5(g) for g in _indexed(group["tightened"])),
        handover=handover,
        certificate=Certificate.from_json(group["certificate"].asstr()[()]),
        timings={k: float(v) for k, v in json.loads(group.attrs["timings"]).items()},
    )


def _indexed(group: h5py.Group) -> list[h5py.Group]:
    """The subgroups 000, 001, … in order; ValueError if the numbering has gaps."""
    names = sorted(group.keys())
    if names != [f"{i:03d}" for i in range(len(names))]:
        raise ValueError(f"{group.name} is not numbered 000..{len(names) - 1:03d}")
    return [group[n] for n in names]


def _blocks(S: CCG) -> str:
    """The cone list in short: ``linf:<generators>`` and ``l2:<dim>×<count>`` per ℓ2 size."""
    linf = sum(d for k, d in S.cones if k == "linf")
    l2 = Counter(d for k, d in S.cones if k == "l2")
    parts = [f"linf:{linf}"] if linf else []
    parts += [f"l2:{d}×{n}" for d, n in sorted(l2.items())]
    return ", ".join(parts) or "none"


def _mode(value: Any) -> Mode:
    if value not in ("robust", "thesis"):
        raise ValueError(f"unknown mode {value!r}")
    return value  # type: ignore[no-any-return]


# ---------------------------------------------------------------------- summary
def summary(artifacts: Artifacts) -> dict[str, Any]:
    """A JSON-ready description of a build: sets and sizes, certificate, problems, timings."""
    a, d = artifacts, artifacts.design

    def set_row(label: str, S: CCG) -> dict[str, Any]:
        return {
            "set": label,
            "dim": S.dim,
            "generators": S.n_generators,
            "constraints": S.n_constraints,
            "blocks": _blocks(S),
        }

    sets = [set_row(key, getattr(a, key)) for key in SETS]
    sets += [set_row(f"sequence[{j}]", S) for j, S in enumerate(d.sequence)]
    sets += [set_row(f"tightened[{j}]", S) for j, S in enumerate(d.tightened)]
    problems = [
        {
            "index": p.index,
            "role": p.role,
            "variables": p.n_variables,
            "rows": p.n_rows,
            "cones": len(p.cones),
            "soc": sum(1 for k, _ in p.cones if k == "soc"),
        }
        for p in a.problems
    ]
    return {
        "name": a.name,
        "mode": a.mode,
        "spec_hash": a.spec_hash,
        "package_version": a.package_version,
        "schema_version": a.schema_version,
        "n_x": int(a.A.shape[0]),
        "n_u": int(a.B.shape[1]),
        "N": a.N,
        "Nc": a.Nc,
        "Ts": a.Ts,
        "terminal_method": d.terminal_method,
        "handover": {"lqr_allowed": d.handover.lqr_allowed, "reason": d.handover.reason},
        "sets": sets,
        "certificate": d.certificate.lines(),
        "certificate_valid": d.certificate.valid,
        "problems": problems,
        "timings": dict(a.timings),
        "design_timings": dict(d.timings),
    }
