"""Validated TOML files: scenarios and estimator configurations.

pydantic does the validation: typed, range-checked models with the path of
the offending key, which a hand-written checker would repeat for every field.
Every problem ends in one :class:`~flexobs.errors.DataError` line
naming the file and the key.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from flexobs.errors import DataError

ModelT = TypeVar("ModelT", bound=BaseModel)


def format_loc(loc: tuple[int | str, ...]) -> str:
    """A pydantic error location as a dotted key with ``[i]`` for list entries."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + part
    return out


def read_text_file(path: str | os.PathLike[str]) -> str:
    """The UTF-8 text of a file (a TOML file); an unreadable or binary one is a DataError."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise DataError(exc.strerror or "cannot read", file=os.fspath(path)) from None
    except UnicodeDecodeError as exc:
        raise DataError(
            f"not UTF-8 text (byte {exc.start}): not a TOML file", file=os.fspath(path)
        ) from None


def read_toml(text: str, source: str) -> dict[str, Any]:
    """Parse TOML text; a syntax error names ``source``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DataError(f"not valid TOML: {exc}", file=source) from None


def set_key(data: dict[str, Any], key: str, value: Any, source: str) -> None:
    """Set a dotted ``key`` (list entries by index) in nested TOML data."""
    parts = key.split(".")
    node: Any = data
    for p in parts[:-1]:
        if isinstance(node, list):
            try:
                node = node[int(p)]
            except (ValueError, IndexError):
                raise DataError(f"--set {key}: no entry {p!r}", file=source) from None
            continue
        node = node.setdefault(p, {})
        if not isinstance(node, dict | list):
            raise DataError(f"--set {key}: {p!r} is not a table", file=source)
    if isinstance(node, list):
        raise DataError(f"--set {key}: cannot set a whole list entry", file=source)
    node[parts[-1]] = value


def parse_override(item: str) -> tuple[str, Any]:
    """``key=value`` with the value read as TOML (numbers, booleans, arrays, strings)."""
    if "=" not in item:
        raise DataError(f"--set {item!r}: expected key=value")
    key, raw = item.split("=", 1)
    key = key.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key, value


def validate(
    model: type[ModelT],
    data: dict[str, Any],
    source: str,
    overrides: dict[str, Any] | None = None,
) -> ModelT:
    """Apply ``overrides`` (dotted keys) to ``data`` and validate it as ``model``."""
    for key, value in (overrides or {}).items():
        set_key(data, key, value, source)
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = format_loc(tuple(err["loc"]))
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        elif err["type"] == "missing":
            msg = "missing key"
        raise DataError(msg, file=source, field=loc or None) from None
