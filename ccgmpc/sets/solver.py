"""The one place Clarabel is configured, for set queries and MPC problems alike."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import clarabel


def clarabel_settings(overrides: Mapping[str, Any] | None = None) -> clarabel.DefaultSettings:
    """Quiet Clarabel settings with presolve off.

    Presolve stays off whatever ``overrides`` say: it may drop rows, and both
    the set queries and the runtime update b in place, which needs every row
    kept.  The tolerances stay at Clarabel's defaults (gap and feasibility
    1e-8), the same as the cvxpy solve the build's parity check compares
    against.  ``overrides`` sets any other ``DefaultSettings`` attribute; an
    unknown name raises ``ValueError``.
    """
    s = clarabel.DefaultSettings()
    s.verbose = False
    for key, value in (overrides or {}).items():
        if not hasattr(s, key):
            raise ValueError(f"unknown Clarabel setting {key!r}")
        setattr(s, key, value)
    s.presolve_enable = False
    return s
