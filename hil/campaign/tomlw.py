"""A parsed TOML document written back as TOML text (what ``hil bench`` reads from a file).

Tables become ``[a.b]`` sections, tables inside arrays inline tables; enough for config
documents (numbers, strings, booleans, arrays, tables). Round trip:
``tomllib.loads(dumps(doc)) == doc``.
"""

from __future__ import annotations

import json
import math
from typing import Any


def _scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a TOML basic string
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_scalar(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_key(k)} = {_scalar(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {type(value).__name__} as TOML: {value!r}")


def _key(key: str) -> str:
    bare = key.replace("_", "").replace("-", "").isalnum() and key.isascii()
    return key if bare else json.dumps(key)


def dumps(doc: dict[str, Any]) -> str:
    """``doc`` as TOML text."""
    lines: list[str] = []
    _table(doc, [], lines)
    return "\n".join(lines) + "\n"


def _table(doc: dict[str, Any], path: list[str], lines: list[str]) -> None:
    subtables = {k: v for k, v in doc.items() if isinstance(v, dict)}
    if path and (len(subtables) < len(doc) or not doc):
        lines.append(f"[{'.'.join(_key(p) for p in path)}]")
    for key, value in doc.items():
        if key not in subtables:
            lines.append(f"{_key(key)} = {_scalar(value)}")
    for key, value in subtables.items():
        _table(value, [*path, key], lines)
