"""The YAML spec of a vehicle and its controller (pydantic v2 models).

A spec is either a quadrotor translation model (``system.kind:
triple_integrator``, thesis §4.2.1, eq. 4.3–4.11) described by physical
vehicle parameters, or a generic linear system (``system.kind: linear``) that
gives A, B and the sets X, U, D (and a terminal set) directly.  Example::

    system: {kind: triple_integrator, axes: 3}
    vehicle: {mass: 1.375, max_thrust: 18, rate_thrust: 3, max_rate: 2*pi,
              position_max: [20, 20, 20], velocity_max: [10, 10, 6]}
    controller: {Ts: 0.1, N: 4, n_horizons: 3, Q: [1000, 1000, 1000, 100, 100, 100, 10, 10, 10],
                 R: [0.1, 0.1, 0.1]}
    disturbance: {Dmax: 0.2}

The disturbance of a triple integrator is either ``Dmax`` (per-step bound on
each acceleration, eq. 4.11) or ``box`` (per-step half-widths on position,
velocity and acceleration: D = box(h_p) × box(h_v) × box(h_a)).
``controller.terminal_terms`` fixes the number of terms k of the certified
terminal set Ω_k (default: the smallest admissible k), and
``controller.max_generators`` caps the order of the robust sets (an inner
approximation, docs/design.md, "Order reduction").  ``model.drag`` adds a
linear drag v̇ = a − K_d v per axis (K_d = diag(drag) in 1/s, default 0: the
triple integrator), and ``disturbance.estimate: {bound: W, rate: δ}`` declares
an onboard estimate â of the external acceleration with |â|∞ ≤ W and
|â⁺ − â|∞ ≤ δ per tick: the build tightens the thrust ball by W and checks
that D holds the δ-box (docs/design.md, "Drag and the external-acceleration
estimate").  ``reference: {speed: [V_h, V_v], acceleration: [A_h, A_v], jerk: r_j}``
declares a moving reference (an exact model trajectory with its jerk as
feed-forward) and the build tightens X and U by what it uses (docs/design.md, "A
reference with velocity"); absent, the reference hovers at a setpoint.

Every numeric field is bounded (docs/spec.md lists the bounds and their
reasons); ``N·n_horizons`` is at most :data:`MAX_SEQUENCE` so that a build
stays short.  :func:`load_spec` and :func:`parse_spec` are the entry points.
Every problem is reported as one :class:`SpecError` whose message is a single
line ``<dotted.field>: <what is wrong>; <how to fix it>``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, model_validator

from ccgmpc.data.documents import (
    FieldError,
    bounded,
    load_yaml_document,
    number,
    show,
    validate,
    validate_document,
)
from ccgmpc.design.reference import ReferenceBudget, tightened_sets
from ccgmpc.sets import CCG

SYSTEM_KINDS = ("triple_integrator", "linear")
MAX_BYTES = 64 * 1024
MAX_DEPTH = 16
MAX_STATES = 20
MAX_INPUTS = 10
MAX_SEQUENCE = 40
RENAMED = {"controller.Nc": "n_horizons", "controller.J": "n_horizons"}


class SpecError(FieldError):
    """An invalid spec: ``str(err)`` is one line naming the field and the fix."""


def _refuse_long(value: Any, limit: int, what: str) -> None:
    if isinstance(value, list) and len(value) > limit:
        raise SpecError(
            "", f"has {len(value)} entries, more than {limit} ({what})", "check the list"
        )


def _scalar_to_list(value: Any) -> Any:
    _refuse_long(value, MAX_STATES, f"a system has at most {MAX_STATES} states")
    if isinstance(value, bool):
        raise SpecError("", f"expected a number, got the boolean {value}", "write a number")
    if isinstance(value, str):
        raise SpecError(
            "", f"expected a number or a list of numbers, got {show(value)}", "write numbers"
        )
    return [value] if _is_number(value) else value


def _diagonal_to_matrix(value: Any) -> Any:
    """A flat list of numbers is read as the diagonal of a square matrix."""
    value = _scalar_to_list(value)
    if not isinstance(value, list) or not value or isinstance(value[0], list):
        return value
    for i, entry in enumerate(value):
        if not _is_number(entry):
            what = "the boolean " if isinstance(entry, bool) else ""
            raise SpecError(
                f"[{i}]", f"expected a number, got {what}{show(entry)}", "write a number"
            )
    return np.diag(np.asarray(value, dtype=float)).tolist()


def _rows(value: Any) -> Any:
    _refuse_long(value, MAX_STATES, f"a system has at most {MAX_STATES} states")
    if isinstance(value, list):
        for row in value:
            _refuse_long(row, MAX_STATES, f"a system has at most {MAX_STATES} states")
    return value


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


_ANGLE = re.compile(r"^\s*([0-9.eE+-]*)\s*\*?\s*pi\s*$")


def _parse_angle(value: Any) -> Any:
    """Accept a number of rad/s, or ``k*pi`` / ``kpi`` / ``pi`` written as text."""
    if isinstance(value, str) and (match := _ANGLE.match(value)):
        factor = match.group(1)
        try:
            return (float(factor) if factor else 1.0) * math.pi
        except ValueError:
            return value
    return value


def _none_string(value: Any) -> Any:
    return None if isinstance(value, str) and value.strip().lower() == "none" else value


def _check_name(value: str) -> str:
    if not 1 <= len(value) <= 100 or any(c in value for c in "/\\") or not value.isprintable():
        raise SpecError(
            "",
            f"{show(value)} is not a file-name-safe name of 1 to 100 characters "
            "(it names the cache file)",
            "use letters, digits, '_', '-' or '.', without '/'",
        )
    return value


_SIZE = "sets wider than 1e6 or narrower than 1e-6 make the set computations ill-conditioned"
Entry = Annotated[float, bounded(-1e6, 1e6, "", "entries beyond ±1e6 are ill-conditioned")]
Width = Annotated[float, bounded(0.0, 1e6, "", _SIZE)]
Vector = Annotated[list[Entry], BeforeValidator(_scalar_to_list)]
WidthVector = Annotated[list[Width], BeforeValidator(_scalar_to_list)]
Matrix = Annotated[list[list[Entry]], BeforeValidator(_rows)]
Weight = Annotated[
    float, bounded(-1e9, 1e9, "", "weights beyond ±1e9 make the LQR ill-conditioned")
]
WeightMatrix = Annotated[list[list[Weight]], BeforeValidator(_diagonal_to_matrix)]


def _physical(low: float, high: float, unit: str, why: str, *, low_open: bool = False) -> Any:
    """A float in [low, high] (``(low, high]`` if ``low_open``) with the reason for the bounds."""
    return Annotated[float, bounded(low, high, unit, why, low_open=low_open)]


def _physical_vector(low: float, high: float, unit: str, why: str) -> Any:
    return Annotated[list[_physical(low, high, unit, why)], BeforeValidator(_scalar_to_list)]


Mass = _physical(0.01, 1000.0, "kg", "quadrotors weigh from 10 g to 1 t")
Thrust = _physical(0.0, 1e5, "N", "a positive thrust up to 100 kN", low_open=True)
Angle = Annotated[
    _physical(0.0, 100.0, "rad/s", "body rates beyond 100 rad/s are not physical", low_open=True),
    BeforeValidator(_parse_angle),
]
Gravity = _physical(0.1, 30.0, "m/s²", "surface gravity from small moons to Jupiter's 24.8")
PositionBox = _physical_vector(1e-3, 1e5, "m", "a flight volume from 1 mm to 100 km")
VelocityBox = _physical_vector(1e-3, 1e3, "m/s", "speeds from 1 mm/s to 1 km/s")
AccelerationBox = _physical_vector(1e-3, 1e3, "m/s²", "accelerations from 1e-3 to 1000 m/s²")
Jerk = _physical(1e-3, 1e5, "m/s³", "jerk bounds from 1e-3 to 1e5 m/s³")
DisturbanceBound = _physical_vector(0.0, 1e3, "", "a per-step disturbance of at most 1000")
DragVector = _physical_vector(
    0.0, 100.0, "1/s", "a drag rate is not negative and beyond 100 1/s is not a flying vehicle"
)
EstimateBound = _physical(
    0.0, 100.0, "m/s²", "an external acceleration of at most 100 m/s²", low_open=True
)
ReferenceSpeed = _physical(
    0.0, 1e3, "m/s", "a moving reference needs a positive speed of at most 1 km/s", low_open=True
)
ReferenceAcceleration = _physical(
    0.0, 1e3, "m/s²", "a positive path acceleration of at most 1000 m/s²", low_open=True
)
EstimateRate = _physical(0.0, 100.0, "m/s²", "a per-tick step of the estimate of at most 100")
EstimateGain = _physical(0.0, 1.0, "", "a low-pass gain per tick lies in (0, 1]", low_open=True)
SamplingTime = _physical(1e-4, 10.0, "s", "sampling from 10 kHz down to one sample per 10 s")
Horizon = Annotated[int, Field(ge=1, le=50)]
TerminalTerms = Annotated[int, Field(ge=1, le=100)]
MaxGenerators = Annotated[int, Field(ge=1, le=10_000)]
MAX_THRUST_TO_WEIGHT = 20.0
MAX_JERK = 1e5
MIN_WEIGHT_RATIO = 1e-12


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


class BoxSpec(_Section):
    """The box {x : |x_i − c_i| ≤ h_i}; a single half-width is used on every axis."""

    half_widths: WidthVector
    center: Vector | None = None


class BallSpec(_Section):
    """The Euclidean ball {x : ‖x − c‖₂ ≤ r}."""

    radius: Width
    center: Vector | None = None


class SetSpec(_Section):
    """Exactly one of ``box`` or ``ball``."""

    box: BoxSpec | None = None
    ball: BallSpec | None = None

    @model_validator(mode="after")
    def _one_shape(self) -> SetSpec:
        if (self.box is None) == (self.ball is None):
            raise SpecError(
                "", "give exactly one of box or ball", "write {box: ...} or {ball: ...}"
            )
        return self

    def sizes(self) -> dict[str, int]:
        """Lengths of the vectors given, keyed by sub-field (length-1 half-widths broadcast)."""
        if self.box is not None:
            out = (
                {"box.half_widths": len(self.box.half_widths)}
                if len(self.box.half_widths) > 1
                else {}
            )
            if self.box.center is not None:
                out["box.center"] = len(self.box.center)
            return out
        assert self.ball is not None
        return {} if self.ball.center is None else {"ball.center": len(self.ball.center)}

    def smallest_width(self) -> tuple[str, float]:
        """(sub-field, value) of the smallest half-width or the radius."""
        if self.box is not None:
            return "box.half_widths", min(self.box.half_widths)
        assert self.ball is not None
        return "ball.radius", self.ball.radius

    def to_ccg(self, dim: int) -> CCG:
        """The set in R^dim as a CCG: an ℓ∞ box (eq. 4.4) or an ℓ2 ball (eq. 4.6)."""
        if self.box is not None:
            h = np.broadcast_to(np.asarray(self.box.half_widths, dtype=float), (dim,))
            return CCG.box(h, self.box.center)
        assert self.ball is not None
        return CCG.ball(self.ball.radius, dim, self.ball.center)


class TripleIntegratorSystem(_Section):
    """Quadrotor translation as a triple integrator per axis (thesis eq. 4.3)."""

    kind: Literal["triple_integrator"]
    axes: Literal[2, 3] = 3

    @property
    def n_x(self) -> int:
        """State dimension 3·axes: position, velocity, acceleration."""
        return 3 * self.axes

    @property
    def n_u(self) -> int:
        """Input dimension: one jerk per axis."""
        return self.axes


class LinearSystem(_Section):
    """x⁺ = A x + B u + d with x ∈ X, u ∈ U, d ∈ D given explicitly."""

    kind: Literal["linear"]
    A: Matrix
    B: Matrix
    X: SetSpec
    U: SetSpec
    D: Annotated[SetSpec | None, BeforeValidator(_none_string)] = None
    terminal: SetSpec | None = None

    @property
    def n_x(self) -> int:
        """State dimension (rows of A)."""
        return len(self.A)

    @property
    def n_u(self) -> int:
        """Input dimension (columns of B)."""
        return len(self.B[0]) if self.B else 0

    @model_validator(mode="after")
    def _shapes(self) -> LinearSystem:
        n = len(self.A)
        if n == 0 or any(len(row) != n for row in self.A):
            raise SpecError(
                "A",
                f"must be a non-empty square matrix, got rows of lengths "
                f"{[len(r) for r in self.A]}",
                "give n rows of n numbers",
            )
        if len(self.B) != n or not self.B[0] or any(len(row) != len(self.B[0]) for row in self.B):
            raise SpecError(
                "B",
                f"must be a {n}×m matrix (A is {n}×{n}), got rows of lengths "
                f"{[len(r) for r in self.B]}",
                f"give {n} rows of m numbers",
            )
        if self.n_u > MAX_INPUTS:
            raise SpecError(
                "B",
                f"has {self.n_u} columns, more than {MAX_INPUTS} inputs",
                f"use at most {MAX_INPUTS} inputs",
            )
        dims = {"X": n, "U": self.n_u, "D": n, "terminal": n}
        for name, expected in dims.items():
            shape: SetSpec | None = getattr(self, name)
            if shape is None:
                continue
            for sub, size in shape.sizes().items():
                if size != expected:
                    where = "B has" if name == "U" else "A has"
                    count = "columns" if name == "U" else "rows"
                    raise SpecError(
                        f"{name}.{sub}",
                        f"has {size} entries but {where} {expected} {count}",
                        f"give {expected} entries",
                    )
        for name in ("X", "U", "terminal"):
            shape = getattr(self, name)
            sub, width = shape.smallest_width() if shape is not None else ("", 1.0)
            if width < 1e-6:
                raise SpecError(
                    f"{name}.{sub}",
                    f"{width:g} is below 1e-6: the set {name} must have an interior",
                    "give every half-width (or the radius) ≥ 1e-6",
                )
        return self


System = Annotated[TripleIntegratorSystem | LinearSystem, Field(discriminator="kind")]


class Vehicle(_Section):
    """Physical limits of the quadrotor (thesis eq. 4.4–4.10).

    ``acceleration_box`` replaces the thrust ball of eq. 4.5 by a box of those
    half-widths centred at 0; ``input_radius`` replaces the jerk bound T̃Ω/m of
    eq. 4.9.  With both given, mass and thrust parameters are not needed.
    Besides the bound on each field, Tmax/(m g) ≤ 20 and T̃Ω/m ≤ 1e5 m/s³.
    """

    mass: Mass | None = None
    max_thrust: Thrust | None = None
    rate_thrust: Thrust | None = None
    max_rate: Angle | None = None
    position_max: PositionBox
    velocity_max: VelocityBox
    g: Gravity = 9.8
    acceleration_box: AccelerationBox | None = None
    input_radius: Jerk | None = None

    @model_validator(mode="after")
    def _complete(self) -> Vehicle:
        needed: list[tuple[str, str, str]] = []
        if self.acceleration_box is None:
            use = ("the thrust ball Tmax/m", "acceleration_box")
            needed += [(f, *use) for f in ("mass", "max_thrust")]
        if self.input_radius is None:
            use = ("the jerk bound T̃Ω/m", "input_radius")
            needed += [(f, *use) for f in ("mass", "rate_thrust", "max_rate")]
        for field, use, alternative in needed:
            if getattr(self, field) is None:
                raise SpecError(
                    field,
                    f"missing (needed for {use})",
                    f"add {field} or give vehicle.{alternative}",
                )
        if (
            self.rate_thrust is not None
            and self.max_thrust is not None
            and (self.rate_thrust > self.max_thrust)
        ):
            raise SpecError(
                "rate_thrust",
                f"{self.rate_thrust} N exceeds max_thrust = "
                f"{self.max_thrust} N (eq. 4.9 needs T̃ ≤ Tmax)",
                "lower rate_thrust",
            )
        if self.acceleration_box is None and self.mass is not None and self.max_thrust:
            ratio = self.max_thrust / (self.mass * self.g)
            if ratio > MAX_THRUST_TO_WEIGHT:
                raise SpecError(
                    "max_thrust",
                    f"gives a thrust-to-weight ratio Tmax/(m·g) = {ratio:.3g}, above "
                    f"{MAX_THRUST_TO_WEIGHT:g} (no quadrotor is that strong; check the units)",
                    "lower max_thrust or raise mass",
                )
        if self.input_radius is None and self.jerk_radius() > MAX_JERK:
            raise SpecError(
                "max_rate",
                f"gives a jerk bound T̃Ω/m = {self.jerk_radius():.3g} m/s³, above "
                f"{MAX_JERK:g} m/s³ (check the units)",
                "lower rate_thrust or max_rate, or raise mass",
            )
        return self

    def acceleration_radius(self) -> float:
        """Tmax/m, the radius of the acceleration ball (eq. 4.5)."""
        assert self.max_thrust is not None and self.mass is not None
        return self.max_thrust / self.mass

    def jerk_radius(self) -> float:
        """r_U = T̃Ω/m (eq. 4.9), or the ``input_radius`` override."""
        if self.input_radius is not None:
            return self.input_radius
        assert self.rate_thrust is not None and self.max_rate is not None and self.mass
        return self.rate_thrust * self.max_rate / self.mass


class ControllerSpec(_Section):
    """Sampling time, horizons and LQR/MPC weights (Q, R: diagonal list or full matrix).

    ``N`` is the MPC horizon, ``n_horizons`` the number of horizons in the
    backward sequence (its length is N·n_horizons ≤ :data:`MAX_SEQUENCE`), and
    ``terminal_terms`` the number of terms k of the certified terminal set Ω_k
    (default: the smallest k whose set fits in X and U with a margin), and
    ``max_generators`` caps the generators of each tightened set Ŝ_j of a robust
    build by :meth:`~ccgmpc.sets.CCG.merge_generators` (an inner approximation, so
    the guarantee is kept; default: no cap).
    """

    Ts: SamplingTime
    N: Horizon
    n_horizons: Horizon
    Q: WeightMatrix
    R: WeightMatrix
    terminal_terms: TerminalTerms | None = None
    max_generators: MaxGenerators | None = None

    @model_validator(mode="after")
    def _sequence_length(self) -> ControllerSpec:
        length = self.N * self.n_horizons
        if length > MAX_SEQUENCE:
            raise SpecError(
                "n_horizons",
                f"N·n_horizons = {self.N}·{self.n_horizons} = {length} exceeds {MAX_SEQUENCE} "
                "(the build time grows faster than linearly with the sequence length)",
                f"choose N and n_horizons with N·n_horizons ≤ {MAX_SEQUENCE}",
            )
        return self


class DisturbanceBox(_Section):
    """Per-step half-widths of D on position, velocity and acceleration (each default 0)."""

    position: DisturbanceBound | None = None
    velocity: DisturbanceBound | None = None
    acceleration: DisturbanceBound | None = None


class EstimateSpec(_Section):
    """The onboard estimate â of the external acceleration: |â|∞ ≤ ``bound`` (W, m/s² per
    axis) and |â⁺ − â|∞ ≤ ``rate`` (δ, m/s² per tick).  ``gain`` is the filter's low-pass
    gain λ per tick (default: the estimator's 0.3); it is not part of the certificate,
    which holds for every λ because the filter saturates â to W and its step to δ."""

    bound: EstimateBound
    rate: EstimateRate
    gain: EstimateGain | None = None


class Disturbance(_Section):
    """Exactly one of ``Dmax`` or ``box``, and optionally an ``estimate``.

    ``Dmax``: D = {[0; 0; diag(Dmax) θ] : ‖θ‖∞ ≤ 1} on the accelerations (eq. 4.11).
    ``box``: D = box(h_p) × box(h_v) × box(h_a) on the whole state.
    ``estimate``: the residual D is that of the error dynamics about the shifted
    equilibrium [r; 0; −â] (docs/design.md); absent, there is no estimate.
    """

    Dmax: DisturbanceBound | None = None
    box: DisturbanceBox | None = None
    estimate: EstimateSpec | None = None

    @model_validator(mode="after")
    def _one_form(self) -> Disturbance:
        if (self.Dmax is None) == (self.box is None):
            raise SpecError(
                "",
                "give exactly one of Dmax or box",
                "write {Dmax: 0.2} or {box: {position: [...], velocity: [...], ...}}",
            )
        return self

    def parts(self) -> dict[str, list[float] | None]:
        """The given vectors keyed by their dotted sub-field."""
        if self.Dmax is not None:
            return {"Dmax": self.Dmax}
        assert self.box is not None
        return {f"box.{q}": getattr(self.box, q) for q in ("position", "velocity", "acceleration")}

    def half_widths(self, axes: int) -> np.ndarray:
        """Half-widths of D on the state [p; v; a] of a triple integrator with ``axes`` axes."""
        if self.Dmax is not None:
            groups: list[list[float] | None] = [None, None, self.Dmax]
        else:
            assert self.box is not None
            groups = [self.box.position, self.box.velocity, self.box.acceleration]
        return np.concatenate(
            [np.broadcast_to(np.asarray(g or [0.0], dtype=float), (axes,)) for g in groups]
        )


class ReferenceSpec(_Section):
    """The budget of a moving reference: ``speed`` (V_h, V_v) m/s bounds ‖v̄_xy‖ and |v̄_z|,
    ``acceleration`` (A_h, A_v) m/s² the path acceleration on top of the drag
    compensation K_d v̄, ``jerk`` r_j m/s³ bounds ‖j̄‖₂."""

    speed: Annotated[list[ReferenceSpeed], Field(min_length=2, max_length=2)]
    acceleration: Annotated[list[ReferenceAcceleration], Field(min_length=2, max_length=2)]
    jerk: Jerk

    def budget(self) -> ReferenceBudget:
        """The :class:`~ccgmpc.design.reference.ReferenceBudget` of this section."""
        return ReferenceBudget(
            (self.speed[0], self.speed[1]), (self.acceleration[0], self.acceleration[1]), self.jerk
        )


class ModelSpec(_Section):
    """Terms of the continuous model beyond the triple integrator: ``drag`` K_d (1/s per
    axis) in v̇ = a − K_d v (default 0)."""

    drag: DragVector = Field(default_factory=lambda: [0.0])

    def drag_rates(self, axes: int) -> np.ndarray:
        """K_d's diagonal, one entry per axis (one entry given is used on every axis)."""
        return np.broadcast_to(np.asarray(self.drag, dtype=float), (axes,)).copy()


class Spec(_Section):
    """A validated spec.  Build it with :func:`load_spec` or :func:`parse_spec`."""

    name: Annotated[str, AfterValidator(_check_name)]
    system: System
    vehicle: Vehicle | None = None
    model: ModelSpec | None = None
    controller: ControllerSpec
    disturbance: Disturbance | None = None
    reference: ReferenceSpec | None = None

    def drag_rates(self) -> np.ndarray:
        """K_d's diagonal of a triple integrator (zeros without a ``model`` section)."""
        assert isinstance(self.system, TripleIntegratorSystem)
        axes = self.system.axes
        return np.zeros(axes) if self.model is None else self.model.drag_rates(axes)

    @property
    def n_x(self) -> int:
        """State dimension."""
        return self.system.n_x

    @property
    def n_u(self) -> int:
        """Input dimension."""
        return self.system.n_u

    @model_validator(mode="after")
    def _consistent(self) -> Spec:
        if isinstance(self.system, TripleIntegratorSystem):
            self._check_vehicle(self.system.axes)
        else:
            for section in ("vehicle", "model", "disturbance", "reference"):
                if getattr(self, section) is not None:
                    raise SpecError(
                        section,
                        "only used by system.kind triple_integrator",
                        "remove it (a linear system gives X, U, D in system)",
                    )
        self._check_weights()
        return self

    def _check_vehicle(self, axes: int) -> None:
        v, d = self.vehicle, self.disturbance
        if v is None:
            raise SpecError(
                "vehicle",
                "missing (required by system.kind triple_integrator)",
                "add a vehicle section with mass, max_thrust, ...",
            )
        if d is None:
            raise SpecError(
                "disturbance",
                "missing (required by system.kind triple_integrator)",
                "add disturbance: {Dmax: <bound in m/s² per step>}",
            )
        for field in ("position_max", "velocity_max", "acceleration_box"):
            values = getattr(v, field)
            if values is not None and len(values) != axes:
                raise SpecError(
                    f"vehicle.{field}",
                    f"has {len(values)} entries for {axes} axes",
                    f"give {axes} entries",
                )
        vectors = {f"disturbance.{k}": values for k, values in d.parts().items()}
        if self.model is not None:
            vectors["model.drag"] = self.model.drag
        for field, values in vectors.items():
            if values is not None and len(values) not in (1, axes):
                raise SpecError(
                    field,
                    f"has {len(values)} entries for {axes} axes",
                    f"give one number or {axes}",
                )
        self._check_estimate(v, d, axes)
        self._check_reference(v, d, axes)
        if v.acceleration_box is None:
            assert v.mass is not None and v.max_thrust is not None
            weight = v.mass * v.g
            if v.max_thrust <= weight:
                raise SpecError(
                    "vehicle.max_thrust",
                    f"{v.max_thrust} N cannot hover a "
                    f"{v.mass} kg vehicle (needs > m·g = {weight:.2f} N)",
                    "raise max_thrust",
                )

    @staticmethod
    def _check_estimate(v: Vehicle, d: Disturbance, axes: int) -> None:
        """The estimate's budget must leave an acceleration set: √axes·W < radius of 𝔸
        (ball) or W < every half-width (``acceleration_box``)."""
        if d.estimate is None:
            return
        W = d.estimate.bound
        if v.acceleration_box is not None:
            room, what = min(v.acceleration_box), "the smallest vehicle.acceleration_box"
            needed, how = W, "W"
        else:
            assert v.mass is not None and v.max_thrust is not None
            radius = v.acceleration_radius()
            room = radius if axes == 3 else math.sqrt(radius**2 - v.g**2)
            what = "Tmax/m" if axes == 3 else "the horizontal thrust acceleration √((Tmax/m)² − g²)"
            needed, how = math.sqrt(axes) * W, f"√{axes}·W"
        if needed >= room:
            raise SpecError(
                "disturbance.estimate.bound",
                f"{how} = {number(needed)} m/s² is not below {what} = {number(room)} m/s², "
                "so no acceleration is admissible for every estimate",
                "lower the bound",
            )

    def _check_reference(self, v: Vehicle, d: Disturbance, axes: int) -> None:
        """The reference's budget must leave a velocity box, an input ball and a thrust ball
        that holds hover (:func:`~ccgmpc.design.reference.tightened_sets`)."""
        if self.reference is None:
            return
        if axes != 3:
            raise SpecError(
                "reference", f"needs the 3-axis model, got axes = {axes}", "set system.axes: 3"
            )
        W = 0.0 if d.estimate is None else d.estimate.bound
        try:
            tightened_sets(v, self.reference.budget(), self.drag_rates(), W)
        except ValueError as err:
            field, _, rest = str(err).partition(": ")
            problem, _, fix = rest.partition("; ")
            raise SpecError(field, problem, fix) from None

    def _check_weights(self) -> None:
        for name, size, definite in (("Q", self.n_x, False), ("R", self.n_u, True)):
            M = getattr(self.controller, name)
            field = f"controller.{name}"
            lengths = sorted({len(row) for row in M})
            if len(lengths) > 1:
                raise SpecError(
                    field,
                    f"is ragged: its {len(M)} rows have lengths {[len(r) for r in M]}",
                    f"give {size} diagonal entries or {size} rows of {size} numbers",
                )
            if len(M) != size or lengths != [size]:
                shape = f"{len(M)}×{lengths[0] if lengths else 0}"
                raise SpecError(
                    field,
                    f"must be {size}×{size}, got {shape}",
                    f"give {size} diagonal entries or a {size}×{size} matrix",
                )
            arr = np.asarray(M, dtype=float)
            if not np.allclose(arr, arr.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(arr).max())):
                raise SpecError(field, "is not symmetric", "make it symmetric")
            low = float(np.linalg.eigvalsh(arr).min())
            if low < 0 or (definite and low <= 0):
                kind = "positive definite" if definite else "positive semidefinite"
                raise SpecError(
                    field,
                    f"is not {kind} (smallest eigenvalue {low:.3g})",
                    f"use a {kind} matrix, e.g. positive diagonal entries",
                )
        Q, R = (np.asarray(getattr(self.controller, k), dtype=float) for k in ("Q", "R"))
        spread = max(np.linalg.eigvalsh(Q).max(), np.linalg.eigvalsh(R).max())
        smallest = float(np.linalg.eigvalsh(R).min())
        if smallest < MIN_WEIGHT_RATIO * spread:
            raise SpecError(
                "controller.R",
                f"smallest eigenvalue {number(smallest)} is below {number(MIN_WEIGHT_RATIO)} "
                f"times the largest weight {number(spread)} (the Riccati solve would be "
                "ill-conditioned)",
                "raise R or lower Q",
            )


def load_spec(path: str | Path) -> Spec:
    """Read and validate the YAML spec at ``path``; the name defaults to the file stem.

    The file is read with :func:`~ccgmpc.data.documents.load_yaml_document`
    (YAML 1.2, at most :data:`MAX_BYTES` bytes and :data:`MAX_DEPTH` levels).
    """
    p = Path(path)
    data = load_yaml_document(
        p, name=p.stem, max_bytes=MAX_BYTES, max_depth=MAX_DEPTH, error_cls=SpecError
    )
    return _from_document(data, p.stem)


def parse_spec(text: str, name: str) -> Spec:
    """Validate the YAML document ``text``; ``name`` is used when the spec sets none."""
    data = load_yaml_document(
        text, name=name, max_bytes=MAX_BYTES, max_depth=MAX_DEPTH, error_cls=SpecError
    )
    return _from_document(data, name)


def _from_document(data: Any, name: str) -> Spec:
    hint = "write system:, vehicle:, controller:, disturbance: sections"
    return validate_document(Spec, data, SpecError, name=name, sections=hint, renamed=RENAMED)


def spec_from_dict(data: Mapping[str, Any]) -> Spec:
    """Validate an already parsed spec, turning pydantic's errors into one :class:`SpecError`."""
    return validate(Spec, data, SpecError, renamed=RENAMED)
