"""Typed configuration from TOML tables, checked by pydantic, with one-line errors naming the field.

A config is a dataclass; :func:`check_table` checks a table against its fields' type hints (TOML has
no implicit conversions: ``1.5`` is no integer, ``"1"`` no number, ``1`` no boolean) and
:func:`one_line` turns pydantic's errors into the project's one-line form, in one of two styles:
``"profile"`` (``<where> <field>: expected an integer, got "fast"``) and ``"device"``
(``<where>.<field>: must be an integer, got 'fast'``).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import json
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, Union

from pydantic import (
    AllowInfNan,
    BeforeValidator,
    ConfigDict,
    Strict,
    StrictBool,
    StrictInt,
    StrictStr,
    TypeAdapter,
    ValidationError,
    WrapValidator,
    create_model,
)
from pydantic_core import PydanticCustomError

Style = Literal["profile", "device"]

# what a value had to be, per pydantic error type: (profile wording, device wording)
_WHAT: dict[str, tuple[str, str]] = {
    "int_type": ("an integer", "an integer"),
    "int_from_float": ("an integer", "an integer"),
    "float_type": ("a number", "a finite number"),
    "finite_number": ("a finite number", "a finite number"),
    "bool_type": ("true or false", "true or false"),
    "string_type": ("a string", "a string"),
    "path_type": ("a path string", "a path string"),
    "dict_type": ("a table", "a table"),
    "model_type": ("a table", "a table"),
    "model_attributes_type": ("a table", "a table"),
    "list_type": ("an array", "an array"),
    "tuple_type": ("an array", "an array"),
}


def show(value: Any) -> str:
    """A value as the TOML file spells it (for messages)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "an array"
    return repr(value)


def type_name(tp: Any) -> str:
    """``int`` -> "an integer", ``Literal["a", "b"]`` -> 'one of "a", "b"' ... (for messages)."""
    names = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}
    if tp in names:
        return names[tp]
    origin = typing.get_origin(tp)
    if origin in (list, tuple):
        return "an array"
    if origin in (dict, Mapping) or (isinstance(tp, type) and dataclasses.is_dataclass(tp)):
        return "a table"
    if origin is Literal:
        return "one of " + ", ".join(json.dumps(a) if isinstance(a, str) else repr(a) for a in typing.get_args(tp))
    if origin in (Union, types.UnionType):
        return " or ".join(type_name(a) for a in typing.get_args(tp) if a is not type(None))
    return getattr(tp, "__name__", str(tp))


def _custom(text: str) -> PydanticCustomError:
    return PydanticCustomError("config", "{text}", {"text": text})


# --------------------------------------------------------------------------------------------------
# type hints -> pydantic types with TOML's strictness


def _literal(args: tuple) -> Callable[[Any], Any]:
    def check(v: Any) -> Any:
        if v in args and not (isinstance(v, bool) and not any(isinstance(a, bool) for a in args)):
            return v
        raise _custom(f"expected {type_name(Literal[args])}, got {show(v)}")  # type: ignore[valid-type]

    return check


def _enum(tp: type[enum.Enum]) -> Callable[[Any], Any]:
    def check(v: Any) -> Any:
        for member in tp:
            if v == member.value or (isinstance(v, str) and v.lower() == member.name.lower()):
                return member
        raise _custom(f"expected one of {', '.join(m.name.lower() for m in tp)}, got {show(v)}")

    return check


def _sized(n: int) -> Callable[[Any], Any]:
    def check(v: Any) -> Any:
        if isinstance(v, (list, tuple)) and len(v) != n:
            raise _custom(f"expected an array of {n} values, got {len(v)}")
        return v

    return check


def _array_only(v: Any) -> Any:
    if not isinstance(v, (list, tuple)):
        raise _custom(f"expected an array, got {show(v)}")
    return v


def _union(what: str) -> Callable[[Any, Any], Any]:
    def check(v: Any, handler: Any) -> Any:
        try:
            return handler(v)
        except ValidationError:
            raise _custom(f"expected {what}, got {show(v)}") from None

    return check


def _build_dataclass(cls: type) -> Callable[[Any], Any]:
    def build(m: Any) -> Any:
        try:
            return construct(cls, {k: getattr(m, k) for k in m.model_fields_set})
        except ValueError as exc:
            raise _custom(str(exc)) from None

    return build


@functools.cache
def strict_type(tp: Any) -> Any:
    """``tp`` as a pydantic type that accepts what TOML spells for it and nothing else."""
    if tp is Any or tp is object:
        return Any
    if tp is bool:
        return StrictBool
    if tp is int:
        return StrictInt
    if tp is float:
        return Annotated[float, Strict(), AllowInfNan(False)]
    if tp is str:
        return StrictStr
    if tp is Path:
        return Annotated[Path, BeforeValidator(lambda v: v if isinstance(v, str) else _raise_path(v))]
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (Union, types.UnionType):
        arms = [a for a in args if a is not type(None)]
        inner = strict_type(arms[0]) if len(arms) == 1 else Annotated[
            Union[tuple(strict_type(a) for a in arms)], WrapValidator(_union(type_name(tp)))]  # noqa: UP007
        return inner | None if type(None) in args else inner
    if origin is Literal:
        return Annotated[Any, BeforeValidator(_literal(args))]
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return Annotated[Any, BeforeValidator(_enum(tp))]
    if origin in (list, tuple, Sequence):
        if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis):
            return Annotated[tuple[tuple(strict_type(a) for a in args)], BeforeValidator(_sized(len(args))),
                             BeforeValidator(_array_only)]
        item = strict_type(args[0]) if args else Any
        return Annotated[tuple[item, ...] if origin is tuple else list[item], BeforeValidator(_array_only)]
    if origin in (dict, Mapping) or tp is dict:
        return dict[str, strict_type(args[1]) if len(args) == 2 else Any]
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        from pydantic import AfterValidator

        return Annotated[table_model(tp), AfterValidator(_build_dataclass(tp))]
    return Annotated[Any, BeforeValidator(_instance_of(tp))] if isinstance(tp, type) else Any


def _raise_path(v: Any) -> Any:
    raise _custom(f"expected a path string, got {show(v)}")


def _instance_of(tp: type) -> Callable[[Any], Any]:
    def check(v: Any) -> Any:
        if isinstance(v, tp):
            return v
        raise _custom(f"expected {type_name(tp)}, got {show(v)}")

    return check


_STRICT_TABLE = ConfigDict(extra="forbid", arbitrary_types_allowed=True)


@functools.cache
def table_model(cls: type, skip: tuple[str, ...] = (), extra: tuple[tuple[str, Any, Any], ...] = ()) -> type:
    """A pydantic model of the dataclass ``cls``'s init fields (minus ``skip``, plus ``extra`` as
    ``(name, hint, default)``); a field without default is required."""
    hints = typing.get_type_hints(cls)
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not f.init or f.name in skip:
            continue
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        fields[f.name] = (strict_type(hints.get(f.name, Any)), ... if required else None)
    for name, hint, default in extra:
        fields[name] = (strict_type(hint), default)
    return create_model(f"{cls.__name__}Table", __config__=_STRICT_TABLE, **fields)


# --------------------------------------------------------------------------------------------------
# errors -> one line


def _path(loc: tuple, sep: str, where: str, prefix: str) -> str:
    out = prefix
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    if not where:
        return out
    if where.endswith((".", " ")):
        return where + out
    return f"{where}{sep}{out}" if out else where


def one_line(exc: ValidationError, where: str, style: Style = "profile", *, prefix: str = "",
             known: Sequence[str] = ()) -> str:
    """The first of pydantic's errors as ``<where><sep><field>: <problem>`` (``sep``: " " for profiles,
    "." for device tables); ``known`` lists the fields for an unknown-field message."""
    err = exc.errors(include_url=False)[0]
    kind, value = err["type"], err.get("input")
    sep = " " if style == "profile" else "."
    loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
    path = _path(loc, sep, where, prefix)
    if kind == "config":
        return f"{path}: {err['ctx']['text']}"
    if kind == "missing":
        return f"{path}: " + ("missing (required)" if style == "profile" else "is required")
    if kind == "extra_forbidden":
        if style == "profile":
            return f"{path}: unknown field (expected one of: {', '.join(known)})"
        return f"{path}: unknown field (known: {', '.join(known)})"
    what = _WHAT.get(kind)
    if what is None:
        return f"{path}: {err['msg']}"
    if style == "profile":
        return f"{path}: expected {what[0]}, got {show(value)}"
    return f"{path}: must be {what[1]}, got {value!r}"


def _known(cls: type, loc: tuple, skip: tuple[str, ...], extra: tuple) -> list[str]:
    """The field names of the table an unknown key at ``loc`` sits in (top level or a nested dataclass)."""
    names = [f.name for f in dataclasses.fields(cls) if f.init and f.name not in skip] + [e[0] for e in extra]
    hints = typing.get_type_hints(cls)
    for part in loc[:-1]:
        tp = hints.get(part) if isinstance(part, str) else None
        if not (isinstance(tp, type) and dataclasses.is_dataclass(tp)):
            return names
        cls, hints = tp, typing.get_type_hints(tp)
        names = [f.name for f in dataclasses.fields(cls) if f.init]
    return names


# --------------------------------------------------------------------------------------------------
# tables -> values


def check_table(
    cls: type,
    table: Mapping[str, Any],
    where: str,
    *,
    style: Style = "device",
    prefix: str = "",
    skip: tuple[str, ...] = (),
    extra: tuple[tuple[str, Any, Any], ...] = (),
    error: type[Exception] = ValueError,
) -> dict[str, Any]:
    """The values of ``table`` for the fields of dataclass ``cls``, each checked against its type hint.

    Only the keys the table gives come back (the dataclass keeps its defaults); an unknown key, a
    missing required field or a wrong type raises ``error`` with one line naming ``where`` and the field.
    """
    model = table_model(cls, skip, extra)
    try:
        got = model.model_validate(dict(table))
    except ValidationError as exc:
        loc = exc.errors()[0]["loc"]
        raise error(one_line(exc, where, style, prefix=prefix, known=_known(cls, loc, skip, extra))) from None
    return {k: getattr(got, k) for k in table}


def device_table(
    cls: type,
    data: Any,
    where: str,
    device_type: str,
    *,
    skip: tuple[str, ...] = (),
    extra: tuple[tuple[str, Any, Any], ...] = (),
    error: type[Exception] = ValueError,
) -> dict[str, Any]:
    """:func:`check_table` for a device's profile table: it must be a table, its optional ``type`` must
    be ``device_type``; the checked values come back without ``type``."""
    if not isinstance(data, Mapping):
        raise error(f"{where}: must be a table, got {type(data).__name__}")
    if "type" in data and data["type"] != device_type:
        raise error(f"{where}.type: must be {device_type!r}, got {data['type']!r}")
    kwargs = check_table(cls, data, where, skip=skip, extra=(("type", Any, None), *extra), error=error)
    kwargs.pop("type", None)
    return kwargs


def check_value(value: Any, tp: Any, path: str, style: Style = "profile") -> Any:
    """``value`` checked against the type hint ``tp`` (``ValueError("<path>: ...")`` otherwise)."""
    try:
        return _adapter(tp).validate_python(value)
    except ValidationError as exc:
        raise ValueError(one_line(exc, path, style)) from None


@functools.cache
def _adapter(tp: Any) -> TypeAdapter:
    return TypeAdapter(strict_type(tp))


def construct(cls: type, kwargs: dict[str, Any]) -> Any:
    """``cls(**kwargs)``, then its ``validate()`` if it has one (either may raise ``ValueError``)."""
    obj = cls(**kwargs)
    validate = getattr(obj, "validate", None)
    if callable(validate):
        validate()
    return obj
