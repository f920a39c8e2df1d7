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

:func:`load_spec` and :func:`parse_spec` are the entry points.  Every problem
is reported as one :class:`SpecError` whose message is a single line
``<dotted.field>: <what is wrong>; <how to fix it>``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal, get_args, get_origin

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    NonNegativeFloat,
    PositiveFloat,
    ValidationError,
    model_validator,
)

from ccgmpc.sets import CCG

SYSTEM_KINDS = ("triple_integrator", "linear")


class SpecError(ValueError):
    """An invalid spec: ``str(err)`` is one line naming the field and the fix."""

    def __init__(self, field: str, problem: str, fix: str) -> None:
        self.field = field
        self.problem = problem
        self.fix = fix
        super().__init__(" ".join(f"{field}: {problem}; {fix}".split()))


def _scalar_to_list(value: Any) -> Any:
    return [value] if _is_number(value) else value


def _diagonal_to_matrix(value: Any) -> Any:
    """A flat list of numbers is read as the diagonal of a square matrix."""
    value = _scalar_to_list(value)
    if isinstance(value, list) and value and all(isinstance(v, int | float) for v in value):
        return np.diag(np.asarray(value, dtype=float)).tolist()
    return value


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


Vector = Annotated[list[float], BeforeValidator(_scalar_to_list)]
PositiveVector = Annotated[list[PositiveFloat], BeforeValidator(_scalar_to_list)]
NonNegativeVector = Annotated[list[NonNegativeFloat], BeforeValidator(_scalar_to_list)]
Matrix = list[list[float]]
WeightMatrix = Annotated[Matrix, BeforeValidator(_diagonal_to_matrix)]
Angle = Annotated[PositiveFloat, BeforeValidator(_parse_angle)]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class BoxSpec(_Section):
    """The box {x : |x_i − c_i| ≤ h_i}; a single half-width is used on every axis."""

    half_widths: NonNegativeVector
    center: Vector | None = None


class BallSpec(_Section):
    """The Euclidean ball {x : ‖x − c‖₂ ≤ r}."""

    radius: NonNegativeFloat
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
        return self


System = Annotated[TripleIntegratorSystem | LinearSystem, Field(discriminator="kind")]


class Vehicle(_Section):
    """Physical limits of the quadrotor (thesis eq. 4.4–4.10).

    ``acceleration_box`` replaces the thrust ball of eq. 4.5 by a box of those
    half-widths centred at 0; ``input_radius`` replaces the jerk bound T̃Ω/m of
    eq. 4.9.  With both given, mass and thrust parameters are not needed.
    """

    mass: PositiveFloat | None = None
    max_thrust: PositiveFloat | None = None
    rate_thrust: PositiveFloat | None = None
    max_rate: Angle | None = None
    position_max: PositiveVector
    velocity_max: PositiveVector
    g: PositiveFloat = 9.8
    acceleration_box: PositiveVector | None = None
    input_radius: PositiveFloat | None = None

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
    """Sampling time, horizons and LQR/MPC weights (Q, R: diagonal list or full matrix)."""

    Ts: PositiveFloat
    N: int = Field(ge=1)
    n_horizons: int = Field(ge=1)
    Q: WeightMatrix
    R: WeightMatrix


class Disturbance(_Section):
    """D = {[0; 0; diag(Dmax) θ] : ‖θ‖∞ ≤ 1} on the accelerations (eq. 4.11)."""

    Dmax: NonNegativeVector


class Spec(_Section):
    """A validated spec.  Build it with :func:`load_spec` or :func:`parse_spec`."""

    name: str
    system: System
    vehicle: Vehicle | None = None
    controller: ControllerSpec
    disturbance: Disturbance | None = None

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
            for section in ("vehicle", "disturbance"):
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
        if len(d.Dmax) not in (1, axes):
            raise SpecError(
                "disturbance.Dmax",
                f"has {len(d.Dmax)} entries for {axes} axes",
                f"give one number or {axes}",
            )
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

    def _check_weights(self) -> None:
        for name, size, definite in (("Q", self.n_x, False), ("R", self.n_u, True)):
            M = getattr(self.controller, name)
            field = f"controller.{name}"
            if len(M) != size or any(len(row) != size for row in M):
                shape = f"{len(M)}×{len(M[0]) if M else 0}"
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


def load_spec(path: str | Path) -> Spec:
    """Read and validate the YAML spec at ``path``; the name defaults to the file stem."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise SpecError(
            str(p), f"cannot read the file ({err.strerror or err})", "check the path"
        ) from None
    return parse_spec(text, p.stem)


def parse_spec(text: str, name: str) -> Spec:
    """Validate the YAML document ``text``; ``name`` is used when the spec sets none."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or "syntax error"
        raise SpecError(name, f"not valid YAML{where} ({problem})", "fix the YAML syntax") from None
    if not isinstance(data, Mapping):
        raise SpecError(
            name,
            f"expected a mapping of sections, got {_show(data)}",
            "write system:, vehicle:, controller:, disturbance: sections",
        )
    return spec_from_dict({"name": name, **data})


def spec_from_dict(data: Mapping[str, Any]) -> Spec:
    """Validate an already parsed spec, turning pydantic's errors into one :class:`SpecError`."""
    try:
        return Spec.model_validate(dict(data))
    except ValidationError as err:
        raise _to_spec_error(err.errors()[0], data) from None


def _to_spec_error(error: Mapping[str, Any], data: Mapping[str, Any]) -> SpecError:
    raw = tuple(error["loc"])
    loc = _clean_location(raw)
    if loc and loc[-1] == 0 and _is_number(_lookup(data, loc[:-1])):
        loc = loc[:-1]
    ctx = error.get("ctx") or {}
    cause = ctx.get("error")
    if isinstance(cause, SpecError):
        field = ".".join(p for p in (_dotted(loc), cause.field) if p)
        return SpecError(field or "spec", cause.problem, cause.fix)
    kind, got = error["type"], _show(error.get("input"))
    field = _dotted(loc) or "spec"
    if kind == "missing":
        return SpecError(field, "missing", f"add {loc[-1]}")
    if kind == "extra_forbidden":
        allowed = ", ".join(_allowed_fields(raw[:-1]))
        return SpecError(
            field, "unknown field", f"remove it or fix its spelling (allowed: {allowed})"
        )
    if kind == "union_tag_not_found":
        return SpecError(f"{field}.kind", "missing", f"add kind: one of {', '.join(SYSTEM_KINDS)}")
    if kind == "union_tag_invalid":
        return SpecError(
            f"{field}.kind",
            f"unknown kind {ctx.get('tag')!r}",
            f"use one of {', '.join(SYSTEM_KINDS)}",
        )
    if kind == "literal_error":
        return SpecError(field, f"must be {ctx['expected']}, got {got}", f"use {ctx['expected']}")
    if kind in ("greater_than", "greater_than_equal"):
        op, bound = (">", ctx["gt"]) if kind == "greater_than" else ("≥", ctx["ge"])
        if bound == 0:
            fix = "use a positive value" if op == ">" else "use a non-negative value"
        else:
            fix = f"use a value {op} {bound:g}"
        return SpecError(field, f"must be {op} {bound:g}, got {got}", fix)
    if kind.startswith(("float", "int")):
        what = "an integer" if kind.startswith("int") else "a number"
        return SpecError(field, f"expected {what}, got {got}", f"write {what}")
    if kind in ("list_type", "model_type", "dict_type", "model_attributes_type"):
        what = "a list" if kind == "list_type" else "a mapping"
        return SpecError(field, f"expected {what}, got {got}", f"write {what}")
    return SpecError(
        field, f"{error['msg'][:1].lower()}{error['msg'][1:]}, got {got}", "fix this value"
    )


def _clean_location(loc: tuple[Any, ...]) -> tuple[Any, ...]:
    """Drop the discriminator tag pydantic inserts after ``system``."""
    if len(loc) > 1 and loc[0] == "system" and loc[1] in SYSTEM_KINDS:
        return (loc[0], *loc[2:])
    return tuple(loc)


def _lookup(data: Any, loc: tuple[Any, ...]) -> Any:
    """The raw value at ``loc`` in the parsed document, or None."""
    for part in loc:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _dotted(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _show(value: Any) -> str:
    text = " ".join(repr(value).split())
    return text if len(text) <= 40 else text[:37] + "..."


def _allowed_fields(loc: tuple[Any, ...]) -> list[str]:
    """Field names of the section at the raw pydantic location ``loc``."""
    models: list[type[BaseModel]] = [Spec]
    for part in loc:
        if part in SYSTEM_KINDS:
            models = [m for m in models if part in get_args(m.model_fields["kind"].annotation)]
        elif isinstance(part, str):
            found = [m.model_fields[part].annotation for m in models if part in m.model_fields]
            models = [t for a in found for t in _models_in(a)]
    return sorted({f for m in models for f in m.model_fields})


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    if get_origin(annotation) is Annotated:
        return _models_in(get_args(annotation)[0])
    return [m for arg in get_args(annotation) for m in _models_in(arg)]
