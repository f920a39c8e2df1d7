"""The build's artifacts and the layout of the HDF5 cache file that holds them.

Layout (``NNN`` are zero-padded indices; records are encoded by
:mod:`ccgmpc.data.hdf5`)::

    /meta                 attrs format="ccgmpc", schema_version, package_version,
                          name, mode, spec_hash, code_fingerprint, build_constants
                          (JSON), part_digests (JSON), checksum, complete (written last)
    /spec                 the spec file text
    /model                datasets A, B, K, P, Q, R, A_cl; attrs Ts, N, n_horizons and
                          groups, state_labels, input_labels, spec_facts (JSON)
    /sets/X, /sets/U, /sets/D                         CCG records
    /design               attrs mode, terminal_method, timings (JSON), solver_margin
    /design/sequence/NNN  sequence[j]; /design/tightened/NNN  tightened[j]
    /design/handover      the Handover record
    /design/certificate   the certificate as a JSON string
    /problems/NNN         ConicProblem records, in family order
    /timings              attrs: seconds per build stage
    /codegen              (``build --codegen`` only) attrs: platform tag → manifest SHA-256

``checksum`` is SHA-256 over ``part_digests``, the SHA-256 of every object at
depth one or two of the file and of the members of deeper groups of groups (see
:func:`ccgmpc.data.hdf5.part_digests`), so a mismatch names the damaged part.
docs/cache.md describes the checks made on reading and the atomic write.  The
writer lives in :mod:`ccgmpc.offline.cache_writer`, the reader in
:mod:`ccgmpc.data.reader`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ccgmpc import __version__
from ccgmpc.data.conic import ConicProblem
from ccgmpc.data.design import Design, Estimate, Mode, ReferenceLimits
from ccgmpc.sets import CCG

SCHEMA_VERSION = 3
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
    n_horizons: int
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
    code_fingerprint: str = ""
    """SHA-256 of the build-side sources and ``build_constants`` (see ccgmpc.offline.pipeline)."""
    build_constants: Mapping[str, float] = field(default_factory=dict)
    """The margins and tolerances the build used, by name (``solver_margin``, …)."""
    spec_facts: Mapping[str, Any] = field(default_factory=dict)
    """What the build's spec parser read from ``spec_text`` that the model must match:
    ``kind``, ``Ts`` and ``axes`` (triple integrator) or ``A``, ``B`` (linear); for a
    triple integrator also ``drag`` (K_d per axis, 1/s) and, with an estimate,
    ``estimate_bound`` (W), ``estimate_rate`` (δ) and optionally ``estimate_gain`` (λ),
    read by :attr:`drag` and :attr:`estimate`, and, with a reference, ``reference_speed``,
    ``reference_acceleration`` (the limits of the model state ā, drag compensation
    included) and ``reference_jerk``, read by :attr:`reference`."""

    @property
    def drag(self) -> np.ndarray:
        """K_d's diagonal (1/s per axis) of a triple integrator; zeros when the file stores
        none (no drag, or a file written before drag existed); empty for a linear system."""
        facts = self.spec_facts
        axes = facts.get("axes")
        if facts.get("kind") != "triple_integrator" or not isinstance(axes, int):
            return np.zeros(0)
        return np.array(facts.get("drag", [0.0] * axes), dtype=float)

    @property
    def estimate(self) -> Estimate | None:
        """The estimate budget (W, δ) the design holds, or None (no estimate)."""
        bound, rate = (self.spec_facts.get(k) for k in ("estimate_bound", "estimate_rate"))
        if bound is None and rate is None:
            return None
        if bound is None or rate is None:
            raise ValueError("the stored spec facts give only one of estimate_bound and _rate")
        gain = self.spec_facts.get("estimate_gain")
        return Estimate(float(bound), float(rate), None if gain is None else float(gain))

    @property
    def reference(self) -> ReferenceLimits | None:
        """The limits of the moving reference the design is tightened for, or None (hover)."""
        names = ("reference_speed", "reference_acceleration", "reference_jerk")
        values = [self.spec_facts.get(k) for k in names]
        if all(v is None for v in values):
            return None
        if any(v is None for v in values):
            raise ValueError("the stored spec facts give only part of the reference limits")
        speed, acceleration, jerk = values
        return ReferenceLimits(
            (float(speed[0]), float(speed[1])),
            (float(acceleration[0]), float(acceleration[1])),
            float(jerk),
        )


def spec_digest(spec_text: str, mode: Mode) -> str:
    """sha256 hex digest of the spec text, the schema version, the mode and the package version."""
    key = f"{spec_text}\0schema={SCHEMA_VERSION}\0mode={mode}\0ccgmpc={__version__}"
    return hashlib.sha256(key.encode()).hexdigest()
