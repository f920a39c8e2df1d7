"""Write a build's artifacts to one HDF5 file atomically (layout in :mod:`ccgmpc.data.artifacts`).

The file is written to a temporary file in the target directory, fsynced and
renamed over the final name, so a reader never sees a partial file under that
name; ``complete`` is set last as a second guard.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from dataclasses import fields
from pathlib import Path

import h5py
import numpy as np

from ccgmpc.data.artifacts import FORMAT, MATRICES, SETS, Artifacts, spec_digest
from ccgmpc.data.conic import ConicProblem
from ccgmpc.data.design import Design, Handover, Mode
from ccgmpc.sets import CCG


def cache_path(
    name: str, spec_text: str, mode: Mode = "robust", cache_dir: str | Path = "cache"
) -> Path:
    """``<cache_dir>/<name>-<first 12 hex digits of spec_digest>.h5``."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "spec"
    return Path(cache_dir) / f"{safe}-{spec_digest(spec_text, mode)[:12]}.h5"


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
            "n_horizons": a.n_horizons,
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
            "solver_margin": design.solver_margin,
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
