"""The runtime's optional compiled extensions, found by import and loaded through ctypes.

Each extension is a plain C file that pip builds when a compiler is present
(``setup.py``); its module object is empty and its entry points are called through
ctypes.  An extension is only used when it loads and reports the ABI version its
Python wrapper was written for.
"""

from __future__ import annotations

import ctypes
import functools
import importlib.util


@functools.cache
def load_extension(module: str, abi_symbol: str, abi: int) -> tuple[ctypes.CDLL | None, str]:
    """The loaded extension ``module`` and a one-line note, or None and why not (not
    built — no C compiler at install time —, unloadable, or of another ABI)."""
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        return None, f"the extension {module} was not built (no C compiler at install)"
    try:
        lib = ctypes.CDLL(spec.origin)
        found = int(getattr(lib, abi_symbol)())
    except (OSError, AttributeError) as err:
        return None, f"the extension {module} cannot be loaded ({err})"
    if found != abi:
        return None, f"the extension {module} has entry points v{found}, this module needs v{abi}"
    return lib, f"compiled ({spec.origin.rsplit('/', 1)[-1]})"
