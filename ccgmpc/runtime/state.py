"""The rule for a measured state: a real floating-point vector of the model's size.

Accepted: a numpy array (or any array-like that is not a list or tuple) of a real
floating dtype (float16 … float64, longdouble), and a list or tuple of real numbers —
Python ``int`` and ``float``, numpy integer and floating scalars (``numbers.Real``,
bools excluded) — since a list of
Python ints such as ``[0, 0, …]`` is a common way to type a state.  Refused with one
``ValueError`` line: an array of integer, bool, complex, string or object dtype (an
integer *array* is taken for a dtype mistake), a list entry that is a bool, a complex
number, a string or a nested sequence, the wrong shape, and non-finite entries
(including Python ints too large for a float).  The accepted state is converted to
float64.
"""

from __future__ import annotations

import numbers

import numpy as np
import numpy.typing as npt


def as_state(x: npt.ArrayLike, n_x: int) -> np.ndarray:
    """x as a finite float64 vector of shape (n_x,) by the rule of the module docstring."""
    if isinstance(x, list | tuple):
        for i, v in enumerate(x):
            if not _real_number(v):
                raise ValueError(f"the state x must hold real numbers; entry {i} is {v!r}")
        try:
            xv = np.asarray(x, dtype=float)
        except OverflowError:
            raise ValueError("the state x has an entry too large for a float") from None
    else:
        arr = np.asarray(x)
        if arr.dtype.kind != "f":  # np.issubdtype(arr.dtype, np.floating), without its cost
            raise ValueError(
                f"the state x must be a real floating-point array, got dtype {arr.dtype}"
            )
        xv = arr.astype(float, copy=False)
    if xv.shape != (n_x,):
        raise ValueError(f"the state x must have shape ({n_x},), got {xv.shape}")
    finite = np.isfinite(xv)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        raise ValueError(f"the state x has non-finite entries at indices {bad.tolist()}")
    return xv


def _real_number(v: object) -> bool:
    """True for a real number (``numbers.Real``: Python and numpy ints and floats), False
    for bools and everything else."""
    return isinstance(v, numbers.Real) and not isinstance(v, bool)
