"""Safe YAML reading and one-line validation errors for pydantic schemas.

Nothing here knows about vehicles: a spec, a mission file or any other YAML
input validated by a pydantic model can use it.

* :func:`load_yaml_document` reads one YAML document under the YAML 1.2 core
  schema (``1e3`` and ``2e-1`` are numbers, only ``true``/``false`` are
  booleans, ``010`` is ten), refuses duplicate keys, anchors and aliases, and
  bounds the file size and nesting depth.  Every problem is one
  :class:`FieldError`.
* :func:`validate` runs ``model_cls.model_validate`` and turns the first
  pydantic error into one :class:`FieldError` line
  ``<dotted.field>: <what is wrong>; <how to fix it>``;
  :func:`validate_document` does the same for a parsed document, which must be
  a mapping.

A validator inside a schema raises :class:`FieldError` (with a field relative
to the section it validates, or ``""``) to give its own problem and fix; the
translator prefixes the section's location.  Numeric bounds come from
:func:`bounded`, whose message carries the reason for the bound.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, TypeVar, get_args, get_origin

import yaml
from pydantic import AfterValidator, BaseModel, ValidationError

__all__ = [
    "FieldError",
    "bounded",
    "load_yaml_document",
    "number",
    "show",
    "validate",
    "validate_document",
]

M = TypeVar("M", bound=BaseModel)
E = TypeVar("E", bound="FieldError")


class FieldError(ValueError):
    """Invalid input: ``str(err)`` is one line ``field: problem; fix``."""

    def __init__(self, field: str, problem: str, fix: str) -> None:
        self.field = field
        self.problem = problem
        self.fix = fix
        super().__init__(" ".join(f"{field}: {problem}; {fix}".split()))


# ---------------------------------------------------------------------------- numeric bounds
def bounded(
    low: float, high: float, unit: str, why: str, *, low_open: bool = False
) -> AfterValidator:
    """A check ``low ≤ v ≤ high`` (``low < v`` if ``low_open``) whose message gives ``why``.

    Use as ``Annotated[float, bounded(...)]``; ``unit`` is printed after the
    numbers ("" for none).
    """
    suffix = f" {unit}" if unit else ""
    interval = f"{'(' if low_open else '['}{number(low)}, {number(high)}]{suffix}"

    def check(value: float) -> float:
        too_low = value <= low if low_open else value < low
        if too_low or value > high:
            raise FieldError(
                "",
                f"{number(value)}{suffix} is outside {interval} ({why})",
                f"use a value in {interval}",
            )
        return value

    return AfterValidator(check)


def number(value: float) -> str:
    """``value`` in short form: 0.1, 1e6, 1e-300, 13.48."""
    text = f"{value:.4g}"
    mantissa, _, exponent = text.partition("e")
    return f"{mantissa}e{int(exponent)}" if exponent else text


# ---------------------------------------------------------------------------- YAML 1.2 reading
_FLOAT_12 = re.compile(
    r"""^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)
_INT_12 = re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$")
_BOOL_12 = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$")
_NULL_12 = re.compile(r"^(?:~|null|Null|NULL|)$")


class _Refused(yaml.YAMLError):
    """A YAML construct the loader refuses (duplicate key, alias, too deep)."""

    def __init__(self, problem: str, fix: str, mark: Any) -> None:
        super().__init__(problem)
        self.problem, self.fix, self.problem_mark = problem, fix, mark


class _Loader(yaml.SafeLoader):
    """SafeLoader with the YAML 1.2 core schema, no duplicate keys, no aliases, bounded depth."""

    yaml_implicit_resolvers: ClassVar[dict[str, list[tuple[str, re.Pattern[str]]]]] = {}
    max_depth = 32
    _depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            raise _Refused(
                "anchors and aliases (*name) are not supported",
                "write the values out",
                self.peek_event().start_mark,
            )
        self._depth += 1
        try:
            if self._depth > self.max_depth:
                raise _Refused(
                    f"nested deeper than {self.max_depth} levels",
                    "flatten the document",
                    self.peek_event().start_mark,
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, Any] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.setdefault(key, key_node)
            except TypeError:
                raise _Refused(
                    "a key must be a plain scalar", "write key: value", key_node.start_mark
                ) from None
            if first is not key_node:
                raise _Refused(
                    f"duplicate key {key!r} (first given at line {first.start_mark.line + 1})",
                    "keep one of them",
                    key_node.start_mark,
                )
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node: yaml.ScalarNode) -> int:
        text = str(self.construct_scalar(node))
        if text.startswith("0o"):
            return int(text[2:], 8)
        if text.startswith("0x"):
            return int(text[2:], 16)
        return int(text)

    def construct_yaml_float(self, node: yaml.ScalarNode) -> float:
        text = str(self.construct_scalar(node)).lower()
        if text.lstrip("+-") == ".inf":
            return -math.inf if text.startswith("-") else math.inf
        return math.nan if text == ".nan" else float(text)


for _tag, _pattern, _first in (
    ("bool", _BOOL_12, "tTfF"),
    ("int", _INT_12, "-+0123456789"),
    ("float", _FLOAT_12, "-+0123456789."),
    ("null", _NULL_12, ["~", "n", "N", ""]),
):
    _Loader.add_implicit_resolver(f"tag:yaml.org,2002:{_tag}", _pattern, list(_first))
_Loader.add_constructor("tag:yaml.org,2002:int", _Loader.construct_yaml_int)
_Loader.add_constructor("tag:yaml.org,2002:float", _Loader.construct_yaml_float)


def load_yaml_document(
    source: str | bytes | Path,
    *,
    name: str = "input",
    max_bytes: int = 1 << 20,
    max_depth: int = 32,
    error_cls: type[FieldError] = FieldError,
) -> Any:
    """Parse one YAML 1.2 document from a file (``Path``), bytes or text.

    Refuses, as one ``error_cls(name, problem, fix)``: a file that cannot be
    read, more than ``max_bytes`` bytes, bytes that are not UTF-8 (a UTF-8 BOM
    is accepted; UTF-16 and binary files are refused), NUL bytes, a YAML
    syntax error, duplicate keys, aliases and nesting deeper than
    ``max_depth``.  Returns the parsed value (any YAML type).
    """
    if isinstance(source, Path):
        try:
            with source.open("rb") as f:
                raw = f.read(max_bytes + 1)
        except OSError as err:
            raise error_cls(
                str(source), f"cannot read the file ({err.strerror or err})", "check the path"
            ) from None
    else:
        raw = source.encode("utf-8") if isinstance(source, str) else bytes(source)
    if len(raw) > max_bytes:
        raise error_cls(
            name,
            f"larger than {max_bytes} bytes (a spec is a few hundred bytes)",
            "check that this is the right file",
        )
    text = _decode(raw, name, error_cls)
    loader: _Loader | None = None
    try:
        loader = _Loader(text)
        loader.max_depth = max_depth
        return loader.get_single_data()
    except yaml.YAMLError as err:
        raise _yaml_error(err, name, error_cls) from None
    except RecursionError:
        raise error_cls(
            name, "nested too deeply to parse", f"flatten the document (≤ {max_depth} levels)"
        ) from None
    finally:
        if loader is not None:
            loader.dispose()


def _decode(raw: bytes, name: str, error_cls: type[FieldError]) -> str:
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise error_cls(name, "is UTF-16 text, not UTF-8", "save the file as UTF-8")
    if b"\x00" in raw:
        raise error_cls(
            name, "contains NUL bytes (a binary or UTF-16 file?)", "give a UTF-8 YAML text file"
        )
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = raw[: err.start].count(b"\n") + 1
        raise error_cls(
            name, f"is not UTF-8 text (byte {err.start} on line {line})", "save the file as UTF-8"
        ) from None


def _yaml_error(err: yaml.YAMLError, name: str, error_cls: type[FieldError]) -> FieldError:
    if isinstance(err, _Refused):
        mark = err.problem_mark
        return error_cls(name, f"{err.problem} at line {mark.line + 1}", err.fix)
    if isinstance(err, yaml.reader.ReaderError):
        return error_cls(
            name,
            f"contains the non-printable character U+{err.character:04X} at position "
            f"{err.position}",
            "give a YAML text file",
        )
    mark = getattr(err, "problem_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
    problem = getattr(err, "problem", None) or "syntax error"
    return error_cls(name, f"not valid YAML{where} ({problem})", "fix the YAML syntax")


# ---------------------------------------------------------------------------- pydantic errors
def validate(
    model_cls: type[M],
    data: Mapping[str, Any],
    error_cls: type[E],
    *,
    renamed: Mapping[str, str] | None = None,
    root: str = "input",
) -> M:
    """``model_cls.model_validate(data)``, a pydantic error becoming one ``error_cls`` line.

    ``renamed`` maps an old dotted field (``"controller.Nc"``) to its new name:
    an old spelling is then reported as "renamed to <new>" before any other
    problem.  ``root`` names the document in an error about the whole of it.
    """
    try:
        return model_cls.model_validate(dict(data))
    except ValidationError as err:
        errors = err.errors()
    for error in errors:
        old = _dotted(_clean_location(model_cls, tuple(error["loc"])))
        new = (renamed or {}).get(old)
        if error["type"] == "extra_forbidden" and new is not None:
            raise error_cls(old, f"renamed to {new}", f"write {new}: instead")
    raise _translate(model_cls, errors[0], data, error_cls, root)


def validate_document(
    model_cls: type[M],
    data: Any,
    error_cls: type[E],
    *,
    name: str,
    sections: str,
    renamed: Mapping[str, str] | None = None,
) -> M:
    """:func:`validate` a parsed document that must be a mapping.

    ``name`` fills the model's ``name`` field when the document sets none (and
    names the document in the error for a non-mapping); ``sections`` is the
    hint for that error, e.g. ``"write geofence: and waypoints: sections"``.
    """
    if not isinstance(data, Mapping):
        raise error_cls(name, f"expected a mapping of sections, got {show(data)}", sections)
    document = {"name": name, **data} if "name" in model_cls.model_fields else dict(data)
    return validate(model_cls, document, error_cls, renamed=renamed, root=name)


def _translate(
    model_cls: type[BaseModel], error: Mapping[str, Any], data: Any, error_cls: type[E], root: str
) -> E:
    raw = tuple(error["loc"])
    loc = _clean_location(model_cls, raw)
    if loc and isinstance(loc[-1], int) and _is_number(_lookup(data, loc[:-1])):
        loc = loc[:-1]
    ctx = error.get("ctx") or {}
    cause = ctx.get("error")
    if isinstance(cause, FieldError):
        field = _dotted(loc) + ("." if loc and cause.field[:1] not in ("", "[") else "")
        return error_cls(field + cause.field or root, cause.problem, cause.fix)
    kind, got = error["type"], show(error.get("input"))
    if kind == "invalid_key":
        where = _dotted(loc[:-1]) or root
        return error_cls(where, f"the key {got} is not text", "write field names as text")
    field = _dotted(loc) or root
    if kind == "missing":
        return error_cls(field, "missing", f"add {loc[-1]}")
    if kind == "extra_forbidden":
        allowed = ", ".join(_allowed_fields(model_cls, raw[:-1]))
        return error_cls(
            field, "unknown field", f"remove it or fix its spelling (allowed: {allowed})"
        )
    if kind in ("union_tag_not_found", "union_tag_invalid"):
        key = str(ctx.get("discriminator", "kind")).strip("'")
        members = _models_at(model_cls, raw)
        tags = ", ".join(str(t) for t in (_tag_of(m) for m in members) if t is not None)
        if kind == "union_tag_not_found":
            return error_cls(f"{field}.{key}", "missing", f"add {key}: one of {tags}")
        tag = ctx.get("tag")
        return error_cls(f"{field}.{key}", f"unknown {key} {tag!r}", f"use one of {tags}")
    if kind == "literal_error":
        return error_cls(field, f"must be {ctx['expected']}, got {got}", f"use {ctx['expected']}")
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op, bound = {
            "greater_than": (">", ctx.get("gt")),
            "greater_than_equal": ("≥", ctx.get("ge")),
            "less_than": ("<", ctx.get("lt")),
            "less_than_equal": ("≤", ctx.get("le")),
        }[kind]
        if bound == 0 and op in (">", "≥"):
            fix = "use a positive value" if op == ">" else "use a non-negative value"
        else:
            fix = f"use a value {op} {bound:g}"
        return error_cls(field, f"must be {op} {bound:g}, got {got}", fix)
    if kind in ("finite_number",):
        return error_cls(field, f"must be a finite number, got {got}", "write a finite number")
    if kind.startswith(("float", "int", "bool")):
        what = "an integer" if kind.startswith("int") else "a number"
        if isinstance(error.get("input"), bool):
            return error_cls(field, f"expected {what}, got the boolean {got}", f"write {what}")
        return error_cls(field, f"expected {what}, got {got}", f"write {what}")
    if kind == "string_type":
        return error_cls(field, f"expected text, got {got}", "write text")
    if kind in ("list_type", "model_type", "dict_type", "model_attributes_type"):
        what = "a list" if kind == "list_type" else "a mapping"
        return error_cls(field, f"expected {what}, got {got}", f"write {what}")
    return error_cls(field, f"{_lower(error['msg'])}, got {got}", "fix this value")


def _lower(text: str) -> str:
    return text[:1].lower() + text[1:]


def _clean_location(model_cls: type[BaseModel], loc: tuple[Any, ...]) -> tuple[Any, ...]:
    """Drop the tags pydantic inserts after a discriminated-union value."""
    return _walk(model_cls, loc)[0]


def _models_at(model_cls: type[BaseModel], loc: tuple[Any, ...]) -> list[type[BaseModel]]:
    """The models a value at the raw pydantic location ``loc`` may be validated as."""
    return _walk(model_cls, loc)[1]


def _walk(
    model_cls: type[BaseModel], loc: tuple[Any, ...]
) -> tuple[tuple[Any, ...], list[type[BaseModel]]]:
    """(``loc`` without union tags, the models the value at ``loc`` may be validated as)."""
    out: list[Any] = []
    models: list[type[BaseModel]] = [model_cls]
    for part in loc:
        if isinstance(part, str) and not any(part in m.model_fields for m in models):
            tagged = [m for m in models if _tag_of(m) == part]
            if tagged:
                models = tagged
                continue
        out.append(part)
        if isinstance(part, str):
            found = [m.model_fields[part].annotation for m in models if part in m.model_fields]
            models = [t for a in found for t in _models_in(a)]
    return tuple(out), models


def _tag_of(model: type[BaseModel]) -> Any:
    """The Literal value of the model's discriminator field (``kind``), if it has one."""
    for info in model.model_fields.values():
        if get_origin(info.annotation) is Literal and len(get_args(info.annotation)) == 1:
            return get_args(info.annotation)[0]
    return None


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


def show(value: Any) -> str:
    """``repr(value)`` on one line, cut to 40 characters."""
    text = " ".join(repr(value).split())
    return text if len(text) <= 40 else text[:37] + "..."


def _allowed_fields(model_cls: type[BaseModel], loc: tuple[Any, ...]) -> list[str]:
    """Field names of the section at the raw pydantic location ``loc``."""
    return sorted({f for m in _models_at(model_cls, loc) for f in m.model_fields})


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    if get_origin(annotation) is Annotated:
        return _models_in(get_args(annotation)[0])
    return [m for arg in get_args(annotation) for m in _models_in(arg)]
