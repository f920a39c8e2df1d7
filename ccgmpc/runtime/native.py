"""The runtime's optional compiled extensions, found by import and loaded through ctypes.

Each extension is a plain C file that pip builds when a compiler is present
(``setup.py``); its module object is empty and its entry points are called through
ctypes.  An extension is only used when it loads, reports the ABI version its Python
wrapper was written for, and reports the layout of its problem struct (``sizeof``, and
the offset and size of every field) equal to that of the wrapper's ctypes mirror;
otherwise the wrapper uses its portable path (Clarabel, the numpy polish) and says why.

The environment variable ``CCGMPC_NATIVE_DIR`` (read once per process, at the first
load) points the loader at a directory holding ``_ipm.so`` and ``_polish.so`` instead
of the installed extensions: ``tests/test_c_safety.py`` loads sanitizer builds this way.

Memory shared with C: the arrays C reads or writes are private to the object that owns
them, held together with their addresses in one immutable :class:`Pinned`, so no address
outlives its array; a buffer C writes into is exposed only as a read-only view
(:class:`ReadOnlyBuffer`), and rebinding it raises AttributeError.
"""

from __future__ import annotations

import ctypes
import functools
import importlib.util
import os
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

LIBRARY_DIR_VARIABLE = "CCGMPC_NATIVE_DIR"


@functools.cache
def load_extension(
    module: str, abi_symbol: str, abi: int, layout_symbol: str, mirror: type[ctypes.Structure]
) -> tuple[ctypes.CDLL | None, str]:
    """The loaded extension ``module`` and a one-line note, or None and why not (not
    built — no C compiler at install time —, unloadable, of another ABI, or its struct's
    layout differs from ``mirror``)."""
    path, why = _library_path(module)
    if path is None:
        return None, why
    try:
        lib = ctypes.CDLL(path)
        found = int(getattr(lib, abi_symbol)())
        layout = getattr(lib, layout_symbol)
    except (OSError, AttributeError) as err:
        return None, f"the extension {module} cannot be loaded ({err})"
    if found != abi:
        return None, f"the extension {module} has entry points v{found}, this module needs v{abi}"
    mismatch = layout_mismatch(layout, mirror)
    if mismatch:
        return None, f"the extension {module} does not match its ctypes mirror: {mismatch}"
    return lib, f"compiled ({path.rsplit('/', 1)[-1]})"


def _library_path(module: str) -> tuple[str | None, str]:
    """The file to load for ``module`` (from ``CCGMPC_NATIVE_DIR`` when set), or None and why."""
    folder = os.environ.get(LIBRARY_DIR_VARIABLE)
    if folder:
        path = os.path.join(folder, module.rsplit(".", 1)[-1] + ".so")
        if os.path.isfile(path):
            return path, ""
        return None, f"{path} (from ${LIBRARY_DIR_VARIABLE}) does not exist"
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        return None, f"the extension {module} was not built (no C compiler at install)"
    return spec.origin, ""


def layout_mismatch(layout: Any, mirror: type[ctypes.Structure]) -> str:
    """How the C struct's layout report (``layout(out, cap)`` writes sizeof, then the offset
    and size of each field, and returns the report's length) differs from ``mirror``;
    empty when it does not."""
    names = [field[0] for field in mirror._fields_]  # type: ignore[attr-defined]
    want = [ctypes.sizeof(mirror)]
    for name in names:
        want += [getattr(mirror, name).offset, getattr(mirror, name).size]
    layout.restype = ctypes.c_size_t
    layout.argtypes = [ctypes.POINTER(ctypes.c_size_t), ctypes.c_size_t]
    out = (ctypes.c_size_t * len(want))()
    n = int(layout(out, len(want)))
    if n != len(want):
        return f"{(n - 1) // 2} fields in C, {len(names)} in the mirror"
    for i, name in enumerate(names):
        got, expected = tuple(out[1 + 2 * i : 3 + 2 * i]), tuple(want[1 + 2 * i : 3 + 2 * i])
        if got != expected:
            return f"field {i} ({name} in the mirror) has (offset, size) {got} in C, {expected}"
    if out[0] != want[0]:
        return f"sizeof is {out[0]} in C, {want[0]} in the mirror"
    return ""


@dataclass(frozen=True, eq=False)
class Pinned:
    """Arrays handed to compiled code and their addresses, owned together (module
    docstring); with ``read_only`` the arrays are made unwritable (data C only reads)."""

    arrays: tuple[np.ndarray, ...]
    addresses: tuple[int, ...]

    @classmethod
    def of(cls, arrays: Iterable[np.ndarray], read_only: bool = False) -> Pinned:
        held = tuple(arrays)
        for a in held:
            if not (a.flags.c_contiguous and a.flags.aligned and a.size):
                raise ValueError("compiled code needs non-empty C-contiguous aligned arrays")
            if read_only:
                a.flags.writeable = False
        return cls(held, tuple(a.ctypes.data for a in held))


class ReadOnlyBuffer:
    """A class attribute that exposes the private array ``_<name>`` of its instance, which
    compiled code writes into, as a read-only view; assigning or deleting it raises
    AttributeError (the compiled code holds that array's address)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self._name = name

    def __get__(self, obj: object, owner: type | None = None) -> Any:
        if obj is None:
            return self
        return read_only_view(getattr(obj, f"_{self._name}"))

    def __set__(self, obj: object, value: object) -> None:
        raise AttributeError(self._refusal(obj))

    def __delete__(self, obj: object) -> None:
        raise AttributeError(self._refusal(obj))

    def _refusal(self, obj: object) -> str:
        return (
            f"{type(obj).__name__}.{self._name} is read-only: compiled code writes into the "
            "array behind it (copy it to change it)"
        )


def read_only_view(a: np.ndarray) -> np.ndarray:
    """A view of ``a`` (no copy) that cannot be written through."""
    view = a.view()
    view.flags.writeable = False
    return view


@dataclass(frozen=True, eq=False)
class CompiledProblem:
    """A problem as its C solver reads it: every field of the ctypes struct in order, an
    ``int`` (C ``int``), a ``float`` (C ``double``) or, for a pointer field, a read-only
    view of the pinned array it points to; and the sizes of the workspace arrays the solver
    needs for it (C's own ``*_dwork``/``*_iwork`` answers)."""

    fields: tuple[tuple[str, int | float | np.ndarray], ...]
    work: tuple[int, ...]

    @classmethod
    def of(cls, struct: ctypes.Structure, data: Pinned, work: Iterable[int]) -> CompiledProblem:
        """The description of ``struct``, whose pointers must all point into ``data``."""
        by_address = dict(zip(data.addresses, data.arrays, strict=True))
        fields: list[tuple[str, int | float | np.ndarray]] = []
        for name, ctype in type(struct)._fields_:  # type: ignore[attr-defined]
            value = getattr(struct, name)
            if ctype is ctypes.c_void_p:
                if value not in by_address:
                    raise ValueError(f"the solver field {name} points to no pinned array")
                fields.append((name, read_only_view(by_address[value])))
            else:
                fields.append((name, int(value) if ctype is ctypes.c_int else float(value)))
        return cls(tuple(fields), tuple(int(w) for w in work))
