"""Read a build's HDF5 cache file with checks (layout in :mod:`ccgmpc.data.artifacts`).

Order of the checks: the file is HDF5 with ``/meta format="ccgmpc"``, the
schema is this package's, the write completed, the checksum over every
dataset and attribute matches (:mod:`ccgmpc.data.hdf5`; a mismatch names the
damaged parts), every object is decoded with bounded reads, and the artifacts
pass :func:`ccgmpc.data.validate.validate`.  Any failure is one
:class:`~ccgmpc.data.artifacts.CacheError`.  Imports neither cvxpy nor any
build-side code.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import asdict
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ccgmpc.data import hdf5
from ccgmpc.data.artifacts import (
    FORMAT,
    MATRICES,
    REBUILD,
    SCHEMA_VERSION,
    SETS,
    Artifacts,
    CacheError,
)
from ccgmpc.data.certificate import Certificate
from ccgmpc.data.conic import ConicProblem
from ccgmpc.data.design import Design, Handover, Mode
from ccgmpc.data.validate import validate
from ccgmpc.sets import CCG

MAX_DAMAGED_NAMED = 4
"""How many damaged parts a checksum error names."""


def read_artifacts(path: str | Path) -> Artifacts:
    """Read and check a file written by ``write_artifacts``; :class:`CacheError` if unusable."""
    source = Path(path)
    if not source.is_file():
        what = "not a file" if source.exists() else "no such cache file"
        raise CacheError(f"{source}: {what}")
    limits = hdf5.Limits(source.stat().st_size)
    try:
        f = h5py.File(source, "r", locking=False)
    except Exception:
        raise CacheError(f"{source}: not an HDF5 file or truncated; {REBUILD}") from None
    with f:
        try:
            meta = _meta(f, limits)
        except Exception:
            raise CacheError(
                f"{source}: not a ccgmpc cache file (no /meta format={FORMAT!r})"
            ) from None
        if meta.get("format") != FORMAT:
            raise CacheError(f"{source}: not a ccgmpc cache file (no /meta format={FORMAT!r})")
        schema = meta.get("schema_version")
        if schema != SCHEMA_VERSION:
            raise CacheError(
                f"{source}: written by schema {schema}, this ccgmpc reads schema "
                f"{SCHEMA_VERSION}; {REBUILD}"
            )
        if meta.get("complete") is not True:
            raise CacheError(f"{source}: incomplete (the write was interrupted); {REBUILD}")
        try:
            damaged = _damaged_parts(f, meta, limits)
        except Exception as err:
            raise CacheError(f"{source}: unreadable ({_one_line(err)}); {REBUILD}") from None
        if damaged:
            shown = ", ".join(damaged[:MAX_DAMAGED_NAMED])
            more = len(damaged) - MAX_DAMAGED_NAMED
            shown += f" and {more} more" if more > 0 else ""
            raise CacheError(f"{source}: checksum mismatch in {shown} (damaged file); {REBUILD}")
        try:
            artifacts = _read(f, meta, limits)
        except Exception as err:
            raise CacheError(
                f"{source}: damaged ccgmpc file ({_one_line(err)}); {REBUILD}"
            ) from None
    try:
        validate(artifacts)
    except Exception as err:
        raise CacheError(
            f"{source}: inconsistent ccgmpc file ({_one_line(err)}); {REBUILD}"
        ) from None
    return artifacts


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())[:300] or type(err).__name__


def _meta(f: h5py.File, limits: hdf5.Limits) -> dict[str, Any]:
    group = f["meta"]
    if not isinstance(group, h5py.Group):
        raise ValueError("/meta is not a group")
    return limits.attrs(group)


def _damaged_parts(f: h5py.File, meta: dict[str, Any], limits: hdf5.Limits) -> list[str]:
    """The parts whose digest differs from the stored one (empty if the file is intact)."""
    record, stored_sum = meta.get("part_digests"), meta.get("checksum")
    try:
        stored = json.loads(record) if isinstance(record, str) else None
    except ValueError:
        stored = None
    if not isinstance(stored, dict) or stored_sum != hdf5.checksum(stored):
        return ["the checksum record of /meta"]
    actual = hdf5.part_digests(f, limits)
    names = sorted(set(stored) | set(actual))
    return [name for name in names if stored.get(name) != actual.get(name)]


def _read(f: h5py.File, meta: dict[str, Any], limits: hdf5.Limits) -> Artifacts:
    model = f["model"]
    attrs = limits.attrs(model)
    return Artifacts(
        name=str(meta["name"]),
        spec_text=limits.text(f["spec"]),
        spec_hash=str(meta["spec_hash"]),
        mode=_mode(meta["mode"]),
        **{key: _matrix(limits.array(model[key]), key) for key in MATRICES},
        Ts=float(attrs["Ts"]),
        N=attrs["N"],
        n_horizons=attrs["n_horizons"],
        **{key: hdf5.read_record(f["sets"][key], CCG, limits) for key in SETS},
        design=_read_design(f["design"], limits),
        problems=tuple(hdf5.read_record(g, ConicProblem, limits) for g in _indexed(f["problems"])),
        groups={k: tuple(v) for k, v in _json_dict(attrs["groups"]).items()},
        state_labels=tuple(str(s) for s in json.loads(attrs["state_labels"])),
        input_labels=tuple(str(s) for s in json.loads(attrs["input_labels"])),
        timings={k: float(v) for k, v in limits.attrs(f["timings"]).items()},
        package_version=str(meta["package_version"]),
        schema_version=int(meta["schema_version"]),
        code_fingerprint=str(meta["code_fingerprint"]),
        build_constants={k: float(v) for k, v in _json_dict(meta["build_constants"]).items()},
        spec_facts=_json_dict(attrs["spec_facts"]),
    )


def _matrix(value: np.ndarray, key: str) -> np.ndarray:
    if value.ndim != 2 or value.dtype != np.float64:
        raise ValueError(f"model/{key} is not a float64 matrix")
    return value


def _json_dict(text: Any) -> dict[str, Any]:
    value = json.loads(text)
    if not isinstance(value, dict):
        raise ValueError("expected a JSON object")
    return value


def _read_design(group: h5py.Group, limits: hdf5.Limits) -> Design:
    attrs = limits.attrs(group)
    return Design(
        mode=_mode(attrs["mode"]),
        terminal_method=str(attrs["terminal_method"]),
        sequence=tuple(hdf5.read_record(g, CCG, limits) for g in _indexed(group["sequence"])),
        tightened=tuple(hdf5.read_record(g, CCG, limits) for g in _indexed(group["tightened"])),
        handover=hdf5.read_record(group["handover"], Handover, limits),
        certificate=Certificate.from_json(limits.text(group["certificate"])),
        timings={k: float(v) for k, v in _json_dict(attrs["timings"]).items()},
        solver_margin=float(attrs["solver_margin"]),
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
        "code_fingerprint": a.code_fingerprint,
        "build_constants": dict(a.build_constants),
        "n_x": int(a.A.shape[0]),
        "n_u": int(a.B.shape[1]),
        "N": a.N,
        "n_horizons": a.n_horizons,
        "Ts": a.Ts,
        "drag": a.drag.tolist(),
        "estimate": None if a.estimate is None else asdict(a.estimate),
        "reference": None if a.reference is None else asdict(a.reference),
        "terminal_method": d.terminal_method,
        "handover": {"lqr_allowed": d.handover.lqr_allowed, "reason": d.handover.reason},
        "sets": sets,
        "certificate": d.certificate.lines(),
        "certificate_valid": d.certificate.valid,
        "problems": problems,
        "timings": dict(a.timings),
        "design_timings": dict(d.timings),
    }
