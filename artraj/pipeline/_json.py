"""Strict JSON for run-folder files: loading, field checks, rounding, one-frame-per-line output.

Every check raises :class:`~artraj.pipeline.errors.InputError` with the message
``"<file>: <field>: <what was wrong>, expected <what>"``, where the field is a
path into the document such as ``frames[12].T_cam_world``.

Missing values are JSON ``null`` in files and NaN in arrays. Files never hold
``NaN`` or ``Infinity`` (Python's ``json`` would accept and emit them though
they are not JSON), nor numbers too large for a float.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from artraj.core.tracks import json_number

from .errors import InputError


@dataclass(frozen=True)
class Where:
    """The file being read or written, as the caller named it, for error messages."""

    file: str

    def error(self, field: str, problem: str) -> InputError:
        return InputError(f"{self.file}: {field}: {problem}")


class _NonFinite:
    """Stands in for a non-finite literal while parsing, so the check can name its field."""

    def __init__(self, text: str) -> None:
        self.text = text


def _parse_float(text: str) -> float | _NonFinite:
    value = float(text)
    return value if math.isfinite(value) else _NonFinite(text)


def _parse_int(text: str) -> int | _NonFinite:
    value = int(text)
    try:
        float(value)
    except OverflowError:
        return _NonFinite(text[:20] + "...")
    return value


def load_document(path: str | os.PathLike[str]) -> tuple[Where, Any]:
    """Parse the JSON in ``path``; non-finite literals are kept for :func:`check_finite` to name."""
    where = Where(os.fspath(path))
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except FileNotFoundError:
        raise InputError(f"{where.file}: file not found") from None
    except OSError as e:
        raise InputError(f"{where.file}: cannot read ({e.strerror or e})") from None
    try:
        doc = json.loads(
            raw.decode("utf-8"), parse_float=_parse_float, parse_int=_parse_int, parse_constant=_NonFinite
        )
    except UnicodeDecodeError as e:
        raise InputError(f"{where.file}: not JSON (not UTF-8 text: {e.reason} at byte {e.start})") from None
    except json.JSONDecodeError as e:
        raise InputError(f"{where.file}: not JSON ({e.msg} at line {e.lineno} column {e.colno})") from None
    except ValueError as e:  # e.g. an integer with more digits than Python converts
        raise InputError(f"{where.file}: not JSON ({e})") from None
    return where, doc


def check_format(where: Where, doc: Any, format_id: str) -> None:
    """Check ``doc`` is an object whose ``format`` is exactly ``format_id``, and all numbers are finite."""
    if not isinstance(doc, dict):
        raise InputError(f"{where.file}: top level is {type_name(doc)}, expected a JSON object")
    if "format" not in doc:
        raise where.error("format", f"missing, expected {format_id!r}")
    found = doc["format"]
    if found != format_id:
        hint = ""
        if isinstance(found, str) and found.split("/")[0] != format_id.split("/")[0]:
            hint = " (is this the right file?)"
        elif isinstance(found, str):
            hint = " (a newer or older version of this format than this artraj reads)"
        raise where.error("format", f"{found!r} is not supported, expected {format_id!r}{hint}")
    check_finite(where, doc, "")


def check_finite(where: Where, value: Any, field: str) -> None:
    """Raise naming the first non-finite number anywhere inside ``value``."""
    if isinstance(value, _NonFinite):
        raise where.error(field, f"non-finite number {value.text}, expected a finite number or null")
    if isinstance(value, float) and not math.isfinite(value):
        raise where.error(field, f"non-finite number {value}, expected a finite number or null")
    if isinstance(value, dict):
        for key, item in value.items():
            check_finite(where, item, f"{field}.{key}" if field else str(key))
    elif isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            check_finite(where, item, f"{field}[{i}]")


def type_name(value: Any) -> str:
    """JSON-ish name of a value's type, for messages."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, dict):
        return "an object"
    return type(value).__name__


# --- field checks ---------------------------------------------------------


def member(where: Where, obj: dict[str, Any], key: str, field: str, expected: str) -> Any:
    """``obj[key]``, or an error saying the field is missing and what it should hold."""
    if key not in obj:
        raise where.error(field, f"missing, expected {expected}")
    return obj[key]


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def number(where: Where, value: Any, field: str) -> float:
    """A finite JSON number as a float."""
    if not is_number(value):
        raise where.error(field, f"{type_name(value)} {value!r}, expected a number")
    return float(value)


def positive_number(where: Where, value: Any, field: str) -> float:
    x = number(where, value, field)
    if not x > 0:
        raise where.error(field, f"{value!r}, expected a positive number")
    return x


def positive_int(where: Where, value: Any, field: str) -> int:
    if not is_number(value) or float(value) != int(value) or value <= 0:
        raise where.error(field, f"{value!r}, expected a positive integer")
    return int(value)


def choice(where: Where, value: Any, field: str, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise where.error(field, f"{value!r}, expected one of {', '.join(map(repr, choices))}")
    return value


def json_object(where: Where, value: Any, field: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise where.error(field, f"{type_name(value)}, expected an object")
    return value


def json_list(where: Where, value: Any, field: str, length: int | None = None, what: str = "") -> list[Any]:
    """A JSON list, of exactly ``length`` entries if given (``what`` says what one entry is)."""
    if not isinstance(value, list):
        raise where.error(field, f"{type_name(value)}, expected a list{' of ' + what if what else ''}")
    if length is not None and len(value) != length:
        raise where.error(field, f"{len(value)} entries, expected {length}{' (' + what + ')' if what else ''}")
    return value


def named(field: str, joint: str | None) -> str:
    """``field`` with the joint it belongs to, for messages: ``frames[3].points[7] (l_elbow)``."""
    return f"{field} ({joint})" if joint else field


def vector(
    where: Where, value: Any, field: str, n: int, what: str = "numbers", joint: str | None = None
) -> np.ndarray:
    """(n,) float array from a list of n numbers (``joint`` names the joint they belong to)."""
    items = json_list(where, value, named(field, joint), n, f"{n} {what}")
    return np.array([number(where, x, named(f"{field}[{i}]", joint)) for i, x in enumerate(items)])


def matrix(where: Where, value: Any, field: str, rows: int, cols: int) -> np.ndarray:
    """(rows, cols) float array from a list of lists of numbers."""
    shape = f"a {rows}x{cols} matrix as a list of {rows} rows"
    if not isinstance(value, list) or len(value) != rows or not all(isinstance(r, list) for r in value):
        got = f"{len(value)} entries" if isinstance(value, list) else type_name(value)
        raise where.error(field, f"{got}, expected {shape}")
    return np.stack([vector(where, r, f"{field}[{i}]", cols) for i, r in enumerate(value)])


def frame_list(where: Where, doc: dict[str, Any]) -> list[dict[str, Any]]:
    """The ``frames`` list, each an object whose ``index`` counts 0..N-1 in order."""
    frames = json_list(where, member(where, doc, "frames", "frames", "a list of frames"), "frames", what="frames")
    for i, frame in enumerate(frames):
        json_object(where, frame, f"frames[{i}]")
        index = member(where, frame, "index", f"frames[{i}].index", f"the frame number {i}")
        if not is_number(index) or index != i:
            raise where.error(f"frames[{i}].index", f"{index!r}, expected {i} (frames are numbered 0..N-1 in order)")
    return frames


def joint_name(where: Where, value: Any, field: str, known: tuple[str, ...]) -> str:
    """A name from ``known``."""
    if not isinstance(value, str) or value not in known:
        raise where.error(field, f"unknown joint {value!r}, expected one of {', '.join(known)}")
    return value


def joint_names(where: Where, value: Any, field: str, known: tuple[str, ...]) -> tuple[str, ...]:
    """Distinct names from ``known``, in the file's order."""
    names = json_list(where, value, field, what="joint names")
    seen: set[str] = set()
    for i, name in enumerate(names):
        joint_name(where, name, f"{field}[{i}]", known)
        if name in seen:
            raise where.error(f"{field}[{i}]", f"joint {name!r} listed twice, expected each joint once")
        seen.add(name)
    return tuple(names)


# --- writing --------------------------------------------------------------


def rounded(values: np.ndarray, decimals: int | None = None, sig: int | None = None) -> list[Any]:
    """Nested lists of floats rounded to ``sig`` significant digits, then ``decimals`` places; NaN -> None.

    Both can be given: ``sig=12, decimals=12`` keeps a transform's precision
    but writes a rotation's round-off (1e-17) as 0. Infinities are kept so
    that the validation of the written document names them.
    """

    def one(x: float) -> float | None:
        if math.isinf(x):
            return x
        y = json_number(x, sig=sig, decimals=decimals)
        return None if y is None else y + 0.0  # no "-0.0" in files

    return np.vectorize(one, otypes=[object])(np.asarray(values, dtype=float)).tolist()


def plain(where: Where, value: Any, field: str) -> Any:
    """``value`` as plain JSON types (numpy arrays and scalars converted, NaN -> None)."""
    if isinstance(value, np.ndarray):
        return plain(where, value.tolist(), field)
    if isinstance(value, np.generic):
        return plain(where, value.item(), field)
    if isinstance(value, float) and math.isnan(value):
        return None
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, dict):
        for key in value:
            if not isinstance(key, str):
                raise where.error(field, f"key {key!r} is {type(key).__name__}, expected a string")
        return {k: plain(where, v, f"{field}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(where, v, f"{field}[{i}]") for i, v in enumerate(value)]
    raise where.error(field, f"{type(value).__name__} value {value!r} is not JSON-serialisable")


def _compact(value: Any) -> str:
    return json.dumps(value, allow_nan=False, ensure_ascii=False, separators=(", ", ": "))


def _lines(key: str, items: Iterable[Any]) -> str:
    body = ",\n".join(f"    {_compact(item)}" for item in items)
    return f'  "{key}": [\n{body}\n  ]' if body else f'  "{key}": []'


def dumps_document(doc: dict[str, Any], listed: tuple[str, ...] = ("frames",)) -> str:
    """JSON text with one header key per line and each entry of the ``listed`` keys on its own line."""
    parts = [_lines(key, value) if key in listed else f"  {_compact(key)}: {_compact(value)}"
             for key, value in doc.items()]
    return "{\n" + ",\n".join(parts) + "\n}\n"

