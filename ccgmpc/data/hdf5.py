"""HDF5 encoding of the stored value types, the file checksum and bounded reads.

Records (:class:`~ccgmpc.sets.CCG`, :class:`~ccgmpc.data.conic.ConicProblem`,
:class:`~ccgmpc.data.design.Handover`) are written generically over their
dataclass fields, so a field added to one of them is stored without touching
this module:

* ``numpy.ndarray`` → a dataset of the same name;
* scipy sparse matrix → a subgroup ``kind="csc"`` with datasets ``data``,
  ``indices``, ``indptr`` (int64, canonical CSC: sorted, no duplicates) and the
  attribute ``shape``;
* tuples, lists and dicts → a JSON attribute, its name listed in ``json_fields``;
* ``bool``, ``int``, ``float``, ``str`` → an attribute;
* ``None`` → nothing (the dataclass default applies on reading).

Reading is bounded: no dataset or attribute larger than the file itself is
read, a CSC triplet is checked (index pointers start at 0, never decrease,
end at ``nnz``; row indices strictly increase inside a column and lie in
``[0, rows)``) before scipy sees it, and every float array must be float64
and finite.  A violation raises :class:`ValueError` with the HDF5 path.

The checksum (:func:`part_digests`) is SHA-256 over a sorted walk of the file;
:func:`seal` stores it in ``/meta``.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from dataclasses import fields
from typing import Any, TypeVar

import h5py
import numpy as np
import scipy.sparse as sp

from ccgmpc.data.conic import ConicProblem
from ccgmpc.data.design import Handover
from ccgmpc.sets import CCG

T = TypeVar("T")

DIGEST_ATTRS = ("checksum", "part_digests", "complete")
"""Attributes of /meta the checksum does not cover (the checksum itself, and the
completion flag written after it)."""
MAX_OBJECTS = 100_000
"""More groups, datasets or attributes than this in one file is refused as damaged."""

_KIND = {CCG: "CCG", ConicProblem: "ConicProblem", Handover: "Handover"}


# ---------------------------------------------------------------------- bounded reads
class Limits:
    """The byte budget of one file: no single object may be larger than the file."""

    def __init__(self, file_size: int) -> None:
        self.max_bytes = max(int(file_size), 1 << 16)

    def array(self, ds: Any) -> np.ndarray:
        """``ds[()]`` as an ndarray after checking its declared size and dtype."""
        if not isinstance(ds, h5py.Dataset):
            raise ValueError(f"{ds.name} is not a dataset")
        if ds.dtype.kind not in "fiub":
            raise ValueError(f"{ds.name} has non-numeric dtype {ds.dtype}")
        self.check_size(ds.name, ds.shape, ds.dtype)
        value = np.asarray(ds[()])
        if value.dtype.kind == "f":
            if value.dtype != np.float64:
                raise ValueError(f"{ds.name} has dtype {value.dtype}, expected float64")
            if not np.isfinite(value).all():
                raise ValueError(f"{ds.name} has non-finite entries")
        return value

    def text(self, ds: Any) -> str:
        """A scalar string dataset."""
        if (
            not isinstance(ds, h5py.Dataset)
            or ds.shape != ()
            or not h5py.check_string_dtype(ds.dtype)
        ):
            raise ValueError(f"{getattr(ds, 'name', ds)} is not a scalar string dataset")
        value = ds[()]
        if len(value) > self.max_bytes:
            raise ValueError(f"{ds.name} is larger than the file")
        return value.decode() if isinstance(value, bytes) else str(value)

    def attrs(self, obj: Any) -> dict[str, Any]:
        """Every attribute of ``obj`` (numpy scalars as Python values), size-checked first."""
        out: dict[str, Any] = {}
        for name in obj.attrs:
            aid = obj.attrs.get_id(name)
            self.check_size(f"{obj.name}@{name}", aid.shape or (), aid.dtype)
            value = obj.attrs[name]
            out[name] = value.item() if isinstance(value, np.generic) else value
        return out

    def check_size(self, name: str, shape: tuple[int, ...] | None, dtype: np.dtype) -> None:
        count = int(np.prod(shape, dtype=object)) if shape else 1
        if count * max(dtype.itemsize, 1) > self.max_bytes:
            raise ValueError(f"{name} declares {count} entries, more than the file can hold")


# ---------------------------------------------------------------------- records
def write_record(group: h5py.Group, record: Any) -> None:
    """Write a CCG, ConicProblem or Handover into ``group`` (encoding in the module docstring)."""
    group.attrs["kind"] = _KIND[type(record)]
    json_fields = []
    for f in fields(record):
        value = getattr(record, f.name)
        if value is None:
            continue
        if sp.issparse(value):
            _write_csc(group.create_group(f.name), value)
        elif isinstance(value, np.ndarray):
            group.create_dataset(f.name, data=value)
        elif isinstance(value, tuple | list | dict):
            group.attrs[f.name] = json.dumps(value)
            json_fields.append(f.name)
        elif isinstance(value, bool | int | float | str | np.generic):
            group.attrs[f.name] = value
        else:
            raise TypeError(f"cannot store field {f.name} of type {type(value).__name__}")
    group.attrs["json_fields"] = json.dumps(json_fields)


def read_record(group: Any, cls: type[T], limits: Limits) -> T:
    """Read a record of type ``cls`` written by :func:`write_record`; ValueError if damaged."""
    if not isinstance(group, h5py.Group):
        raise ValueError(f"{group.name} is not a group")
    attrs = limits.attrs(group)
    if attrs.pop("kind", None) != _KIND[cls]:
        raise ValueError(f"{group.name} does not hold a {_KIND[cls]}")
    names = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    json_fields = set(_json(attrs.pop("json_fields", "[]"), f"{group.name}@json_fields"))
    kwargs: dict[str, Any] = {}
    for key in sorted(group):
        if key not in names:
            raise ValueError(f"{group.name}/{key} is not a field of {cls.__name__}")
        obj = group[key]
        kwargs[key] = _read_csc(obj, limits) if isinstance(obj, h5py.Group) else limits.array(obj)
    for key, value in attrs.items():
        if key not in names:
            raise ValueError(f"{group.name}@{key} is not a field of {cls.__name__}")
        kwargs[key] = _tuples(_json(value, f"{group.name}@{key}")) if key in json_fields else value
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{group.name}: {' '.join(str(err).split())}") from None


def _json(value: Any, where: str) -> Any:
    if not isinstance(value, str):
        raise ValueError(f"{where} is not a JSON string")
    try:
        return json.loads(value)
    except ValueError:
        raise ValueError(f"{where} is not valid JSON") from None


def _tuples(value: Any) -> Any:
    """JSON lists back to (nested) tuples."""
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    return value


def _write_csc(group: h5py.Group, matrix: Any) -> None:
    mat = sp.csc_matrix(matrix, copy=True)
    mat.sum_duplicates()
    mat.sort_indices()
    group.attrs["kind"] = "csc"
    group.attrs["shape"] = np.asarray(mat.shape, dtype=np.int64)
    group.create_dataset("data", data=mat.data.astype(np.float64))
    group.create_dataset("indices", data=mat.indices.astype(np.int64))
    group.create_dataset("indptr", data=mat.indptr.astype(np.int64))


def _read_csc(group: h5py.Group, limits: Limits) -> sp.csc_matrix:
    """A CSC matrix whose triplet is checked before scipy sees it."""
    where = group.name
    attrs = limits.attrs(group)
    shape = np.asarray(attrs.get("shape", ()))
    if attrs.get("kind") != "csc" or shape.shape != (2,) or shape.dtype.kind != "i":
        raise ValueError(f"{where} is not a CSC matrix")
    rows, cols = (int(s) for s in shape)
    if sorted(group) != ["data", "indices", "indptr"]:
        raise ValueError(f"{where} must hold exactly data, indices and indptr")
    data, indices, indptr = (limits.array(group[k]) for k in ("data", "indices", "indptr"))
    if indices.dtype != np.int64 or indptr.dtype != np.int64:
        raise ValueError(f"{where}: indices and indptr must be int64")
    if min(rows, cols) < 0 or indptr.shape != (cols + 1,):
        raise ValueError(f"{where}: indptr must have columns + 1 = {cols + 1} entries")
    if data.ndim != 1 or indices.shape != data.shape:
        raise ValueError(f"{where}: data and indices differ in length")
    if indptr[0] != 0 or indptr[-1] != data.size or (np.diff(indptr) < 0).any():
        raise ValueError(f"{where}: indptr must rise from 0 to nnz = {data.size}")
    if data.size and (indices.min() < 0 or indices.max() >= rows):
        raise ValueError(f"{where}: row indices outside 0..{rows - 1}")
    steps = np.diff(indices)
    new_column = np.zeros(steps.size, dtype=bool)
    starts = indptr[1:-1][(indptr[1:-1] > 0) & (indptr[1:-1] < data.size)]
    new_column[starts - 1] = True
    if (steps[~new_column] <= 0).any():
        raise ValueError(f"{where}: row indices must increase strictly within each column")
    return sp.csc_matrix((data, indices, indptr), shape=(rows, cols))


# ---------------------------------------------------------------------- checksum
def part_digests(f: h5py.File, limits: Limits) -> dict[str, str]:
    """SHA-256 per part of the file, so that a mismatch names the damaged part.

    The root's members, their members, and the members of every deeper group
    that holds only groups (``design/sequence``) are expanded: such a group
    contributes its own attributes only and its members are parts of their own.
    Any other object is one part with its whole subtree.  Each object enters
    the hash as its path, its type, for datasets the dtype, shape and raw
    bytes, and every attribute (name, dtype, shape, bytes) in sorted order; the
    attributes :data:`DIGEST_ATTRS` of /meta are left out.  ValueError if an
    object is too large or unreadable.
    """
    parts: dict[str, str] = {}
    count = [0]

    def visit(obj: Any, depth: int) -> None:
        name = obj.name.lstrip("/")
        members = sorted(obj) if isinstance(obj, h5py.Group) else []
        expand = isinstance(obj, h5py.Group) and (
            depth <= 1 or (depth < 8 and all(isinstance(obj[m], h5py.Group) for m in members))
        )
        if not expand:
            parts[name] = _digest(_subtree(obj, limits, count))
            return
        if depth:
            parts[name] = _digest(_object_bytes(obj, limits, count))
        for member in members:
            visit(obj[member], depth + 1)

    visit(f, 0)
    return parts


def checksum(parts: dict[str, str]) -> str:
    """SHA-256 over the sorted ``part: digest`` lines."""
    return _digest(iter(f"{k}:{v}\n".encode() for k, v in sorted(parts.items())))


def seal(f: h5py.File) -> None:
    """Flush ``f`` and store its :func:`part_digests` and their :func:`checksum` in /meta."""
    f.flush()
    parts = part_digests(f, Limits(1 << 62))
    meta = f["meta"]
    meta.attrs["part_digests"] = json.dumps(parts, sort_keys=True)
    meta.attrs["checksum"] = checksum(parts)


def _digest(chunks: Iterator[bytes]) -> str:
    h = hashlib.sha256()
    for chunk in chunks:
        h.update(len(chunk).to_bytes(8, "little"))
        h.update(chunk)
    return h.hexdigest()


def _subtree(obj: Any, limits: Limits, count: list[int], depth: int = 0) -> Iterator[bytes]:
    if depth > 32:
        raise ValueError(f"{obj.name} is nested too deeply")
    yield from _object_bytes(obj, limits, count)
    if isinstance(obj, h5py.Group):
        for child in sorted(obj):
            yield from _subtree(obj[child], limits, count, depth + 1)


def _object_bytes(obj: Any, limits: Limits, count: list[int]) -> Iterator[bytes]:
    count[0] += 1 + len(obj.attrs)
    if count[0] > MAX_OBJECTS:
        raise ValueError(f"more than {MAX_OBJECTS} objects in the file")
    yield obj.name.encode()
    if isinstance(obj, h5py.Dataset):
        yield b"dataset"
        limits.check_size(obj.name, obj.shape, obj.dtype)
        yield from _value_bytes(obj[()])
    elif isinstance(obj, h5py.Group):
        yield b"group"
    else:
        raise ValueError(f"{obj.name} is neither a group nor a dataset")
    skip = DIGEST_ATTRS if obj.name == "/meta" else ()
    for name in sorted(obj.attrs):
        if name in skip:
            continue
        aid = obj.attrs.get_id(name)
        limits.check_size(f"{obj.name}@{name}", aid.shape or (), aid.dtype)
        yield name.encode()
        yield from _value_bytes(obj.attrs[name])


def _value_bytes(value: Any) -> Iterator[bytes]:
    if isinstance(value, bytes):
        yield b"bytes"
        yield value
    elif isinstance(value, str):
        yield b"str"
        yield value.encode("utf-8", "surrogatepass")
    else:
        arr = np.asarray(value)
        yield arr.dtype.str.encode()
        yield repr(arr.shape).encode()
        if arr.dtype.kind == "O":
            for item in arr.ravel():
                yield from _value_bytes(item)
        else:
            yield np.ascontiguousarray(arr).tobytes()
