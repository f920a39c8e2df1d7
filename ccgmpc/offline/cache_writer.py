"""Write a build's artifacts to one HDF5 file atomically (layout in :mod:`ccgmpc.data.artifacts`).

The file is assembled in memory by HDF5 (so a full disk never reaches the HDF5
library, which can crash on a failed write), sealed with its checksum, then
written with plain writes to a temporary file ``.<name>.<random>.tmp`` in the
target directory, fsynced and renamed over the final name, so a reader never
sees a partial file under that name; ``complete`` is set last as a second
guard.  The writer holds an exclusive ``flock`` on its temporary file until
after the rename, so :func:`prepare_directory` can tell a stale temporary
file (its writer died) from one being written right now, and never removes a
file that is about to be renamed.
Every failure is a one-line :class:`~ccgmpc.data.artifacts.CacheError` and
leaves no temporary file behind.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import tempfile
from pathlib import Path

import h5py

from ccgmpc.data import hdf5
from ccgmpc.data.artifacts import FORMAT, MATRICES, SETS, Artifacts, CacheError, spec_digest
from ccgmpc.data.design import Design, Mode

STALE_GLOB = ".*.h5.*.tmp"
"""Temporary files of :func:`write_artifacts` (``.<name>.h5.<random>.tmp``)."""


def cache_path(
    name: str, spec_text: str, mode: Mode = "robust", cache_dir: str | Path = "cache"
) -> Path:
    """``<cache_dir>/<name>-<first 12 hex digits of spec_digest>.h5``."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "spec"
    return Path(cache_dir) / f"{safe}-{spec_digest(spec_text, mode)[:12]}.h5"


def prepare_directory(directory: str | Path, started: float) -> int:
    """Make sure ``directory`` can take a cache file, and remove stale temporary files.

    Creates the directory if missing, then probes it by creating and removing a
    temporary file; any failure is a one-line CacheError.  A temporary file of
    :func:`write_artifacts` last modified before ``started`` (a time.time()
    value) whose lock can be taken belongs to a writer that died: it is
    removed.  Returns how many were removed.
    """
    where = Path(directory)
    hint = "choose another --cache-dir"
    if where.exists() and not where.is_dir():
        raise CacheError(f"cache directory {where} is a file, not a directory; {hint}")
    try:
        where.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=where, prefix=".probe.", suffix=".tmp")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise CacheError(
            f"cache directory {where} is not writable ({_reason(err)}); {hint}"
        ) from None
    removed = 0
    for tmp in where.glob(STALE_GLOB):
        try:
            if tmp.stat().st_mtime >= started:
                continue
            fd = os.open(tmp, os.O_RDONLY)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            tmp.unlink()
            removed += 1
        except OSError:
            pass
        finally:
            os.close(fd)
    return removed


def write_artifacts(path: str | Path, artifacts: Artifacts) -> Path:
    """Write ``artifacts`` to ``path`` atomically (temp file, checksum, fsync, os.replace).

    Raises CacheError (one line) when the directory or the write fails; the
    temporary file is removed on every failure, KeyboardInterrupt included.
    """
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    except OSError as err:
        raise CacheError(f"{target}: cannot create the cache file ({_reason(err)})") from None
    tmp = Path(tmp_name)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        with h5py.File(tmp.name, "w", driver="core", backing_store=False) as f:
            _write(f, artifacts)
            f.flush()
            image = memoryview(f.id.get_file_image())
        while image:
            image = image[os.write(fd, image) :]
        os.fsync(fd)
        tmp.chmod(0o666 & ~_umask())
        os.replace(tmp, target)
    except Exception as err:
        tmp.unlink(missing_ok=True)
        raise CacheError(f"{target}: writing the cache file failed ({_reason(err)})") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        os.close(fd)
    _fsync_directory(target.parent)
    return target


def _reason(err: BaseException) -> str:
    """The error in one line: strerror for OS errors, else the message (at most 200 chars)."""
    text = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
    words = " ".join(text.split()) or type(err).__name__
    return words[:200]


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
            "code_fingerprint": a.code_fingerprint,
            "build_constants": json.dumps(dict(a.build_constants), sort_keys=True),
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
            "spec_facts": json.dumps(dict(a.spec_facts), sort_keys=True),
        }
    )
    sets = f.create_group("sets")
    for key in SETS:
        hdf5.write_record(sets.create_group(key), getattr(a, key))
    _write_design(f.create_group("design"), a.design)
    _write_indexed(f.create_group("problems"), a.problems)
    f.create_group("timings").attrs.update(a.timings)
    hdf5.seal(f)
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
    hdf5.write_record(group.create_group("handover"), design.handover)
    group.create_dataset("certificate", data=design.certificate.to_json())


def _write_indexed(group: h5py.Group, items: tuple[object, ...]) -> None:
    for i, item in enumerate(items):
        hdf5.write_record(group.create_group(f"{i:03d}"), item)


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
