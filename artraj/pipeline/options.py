"""A stage's options, defined once: the fields of its ``Config`` dataclass.

Each stage module has a keyword-only dataclass ``Config``; its fields are the
stage's command-line options and the keys of its table in a TOML
configuration, generated from the fields here:

- field ``sigma_px`` is the flag ``--sigma-px`` and the TOML key
  ``sigma-px`` (``sigma_px`` is accepted as well);
- the annotation gives the type: ``float``, ``int``, ``str``, ``Path``, a
  ``StrEnum`` (its values are the choices), ``X | None`` (None: unset, the
  stage decides), ``bool`` (a flag that sets it, so its default is False);
- ``field(metadata=...)``: ``help`` (argparse's ``%(default)s`` works),
  ``choices`` (a ``str`` field's; an enum's, in the order ``--help`` lists them),
  ``metavar``.

Use :func:`option` to write such a field.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import functools
import types
import typing
from pathlib import Path
from typing import Any

from .errors import InputError


def option(default: Any, help: str | None = None, *, choices: tuple[str, ...] | None = None,
           metavar: str | None = None) -> Any:
    """A ``Config`` field: its default and what ``--help`` says of it."""
    meta = {"help": help}
    if choices is not None:
        meta["choices"] = tuple(str(c) for c in choices)  # an enum member: its value
    if metavar is not None:
        meta["metavar"] = metavar
    return dataclasses.field(default=default, metadata=meta)


def key(name: str) -> str:
    """The TOML key (and, with ``--``, the flag) of field ``name``."""
    return name.replace("_", "-")


@dataclasses.dataclass(frozen=True)
class _Field:
    name: str
    kind: type  # bool, int, float, str, Path or a StrEnum
    optional: bool  # None allowed
    default: Any
    meta: typing.Mapping[str, Any]

    @property
    def choices(self) -> tuple[str, ...] | None:
        if self.meta.get("choices") is None and issubclass(self.kind, enum.Enum):
            return tuple(m.value for m in self.kind)
        return self.meta.get("choices")


@functools.cache
def _fields(cls: type) -> tuple[_Field, ...]:
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r}: expected a dataclass")
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        tp, optional = hints[f.name], False
        if typing.get_origin(tp) in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            optional = len(args) < len(typing.get_args(tp))
            if len(args) != 1:
                raise TypeError(f"{cls.__name__}.{f.name}: {tp}: expected one type, or one type | None")
            tp = args[0]
        if tp not in (bool, int, float, str, Path) and not (isinstance(tp, type) and issubclass(tp, enum.StrEnum)):
            # a StrEnum: a flag's value and a TOML value are its member's string
            raise TypeError(f"{cls.__name__}.{f.name}: {tp}: expected bool, int, float, str, Path or a StrEnum")
        if f.default is dataclasses.MISSING:
            raise TypeError(f"{cls.__name__}.{f.name}: an option needs a default")
        if tp is bool and (optional or f.default is not False):
            raise TypeError(f"{cls.__name__}.{f.name}: a bool option is a flag that sets it: default False")
        out.append(_Field(f.name, tp, optional, f.default, f.metadata))
    return tuple(out)


def keys(cls: type) -> tuple[str, ...]:
    """The TOML keys of ``cls``, in field order."""
    return tuple(key(f.name) for f in _fields(cls))


def add_dataclass_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    """One ``--flag`` per field of ``cls``: name, type, default, help and choices from the field."""
    for f in _fields(cls):
        kw: dict[str, Any] = {"dest": f.name, "default": f.default, "help": f.meta.get("help")}
        if f.kind is bool:
            kw["action"] = "store_true"
        else:
            kw["type"] = str if f.choices is not None else f.kind
            if f.choices is not None:
                kw["choices"] = list(f.choices)
            if f.meta.get("metavar"):
                kw["metavar"] = f.meta["metavar"]
        parser.add_argument("--" + key(f.name), **kw)


def add_configuration_arguments(parser: argparse.ArgumentParser, whose: str = "") -> None:
    """``--config FILE`` and ``--set STAGE.OPTION=VALUE``: the configuration of ``artraj run``, ``batch``, ``config``.

    ``whose`` says whose options they set in the help, e.g. " of every run".
    """
    parser.add_argument("--config", type=Path, help=f"TOML file{whose}: a table per stage, long option names as keys")
    parser.add_argument("--set", action="append", default=[], metavar="STAGE.OPTION=VALUE",
                        help=f"override one option{whose}, e.g. --set limbs.prior=none (repeatable)")


def config_from_args(cls: type, args: argparse.Namespace) -> Any:
    """``cls`` from the parsed flags of :func:`add_dataclass_arguments`."""
    return cls(**{f.name: _coerce(f, getattr(args, f.name), "--" + key(f.name)) for f in _fields(cls)})


def config_from_dict(cls: type, table: typing.Mapping[str, Any], *, where: str, base: Any = None) -> Any:
    """``base`` (default ``cls()``) with the options of a TOML table; a bad key or value is an InputError.

    ``where`` names the table in the messages, e.g. ``"run.toml: limbs"``
    gives ``run.toml: limbs.prior: 'x': expected one of learned, ...``.
    Keys are written with ``-`` or ``_``.
    """
    by_key = {key(f.name): f for f in _fields(cls)}
    changes: dict[str, Any] = {}
    for name, value in table.items():
        f = by_key.get(key(str(name)))
        if f is None:
            raise InputError(f"{where}.{name}: unknown option; expected one of {', '.join(by_key)}")
        changes[f.name] = _coerce(f, value, f"{where}.{name}")
    return dataclasses.replace(base if base is not None else cls(), **changes)


def config_to_dict(config: Any) -> dict[str, Any]:
    """{TOML key: value} of a ``Config``, in field order: enums as their strings, paths as strings."""
    out = {}
    for f in _fields(type(config)):
        v = getattr(config, f.name)
        if isinstance(v, enum.Enum):
            v = v.value
        elif isinstance(v, Path):
            v = str(v)
        out[key(f.name)] = v
    return out


def _coerce(f: _Field, value: Any, where: str) -> Any:
    """``value`` as field ``f``'s type, or an InputError naming ``where`` and what was expected."""
    if value is None:
        if f.optional:
            return None
        raise InputError(f"{where}: no value; expected {_expected(f)}")
    if f.kind is bool:
        if isinstance(value, bool):
            return value
        raise InputError(f"{where}: {value!r}: expected true or false")
    if isinstance(value, (bool, dict)):
        raise InputError(f"{where}: {value!r}: expected {_expected(f)}")
    if isinstance(value, list):  # a TOML list for a comma-separated option, e.g. export.format = ["bvh", "glb"]
        if f.kind is not str or f.choices is not None or not all(
                isinstance(v, (str, int, float)) and not isinstance(v, bool) for v in value):
            raise InputError(f"{where}: {value!r}: expected {_expected(f)}")
        value = ",".join(map(str, value))
    if f.choices is not None:
        if not isinstance(value, str) or str(value) not in f.choices:
            raise InputError(f"{where}: {value!r}: expected {_expected(f)}")
        return f.kind(value) if f.kind is not str else str(value)
    if f.kind is int and isinstance(value, float):
        raise InputError(f"{where}: {value!r}: expected {_expected(f)}")
    try:
        return f.kind(value)
    except (TypeError, ValueError):
        raise InputError(f"{where}: {value!r}: expected {_expected(f)}") from None


def _expected(f: _Field) -> str:
    if f.choices is not None:
        what = "one of " + ", ".join(f.choices)
    else:
        what = {int: "an integer", float: "a number", str: "a string", Path: "a path"}[f.kind]
    return what + (" (or leave it out: unset)" if f.optional else "")
