"""Read a build's HDF5 cache file with checks (layout in :mod:`ccgmpc.data.artifacts`).

Imports neither cvxpy nor any build-side code.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import h5py
import numpy as np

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
from ccgmpc.sets import CCG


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
        n_horizons=int(model.attrs["n_horizons"]),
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
        solver_margin=float(group.attrs["solver_margin"]),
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
        "n_horizons": a.n_horizons,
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
