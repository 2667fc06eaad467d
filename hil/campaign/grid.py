"""Dotted TOML keys of a config document and the Cartesian product of their values.

``KEY=V1,V2,...`` names a dotted key of the config's TOML (``controller.mpc.zeta``;
an index selects an array element: ``scenario.moves.0.alpha``) and its values, written
as TOML values (``1e4``, ``3``, ``true``, ``"custom"``; a bare word is a string).
"""

from __future__ import annotations

import copy
import itertools
import tomllib
from typing import TYPE_CHECKING, Any

from hil.errors import ConfigError

if TYPE_CHECKING:
    from collections.abc import Sequence

Value = Any
"""A TOML value: int, float, bool, str, ..."""


def parse_value(text: str) -> Value:
    """A command-line value read as a TOML value, else as a bare string."""
    text = text.strip()
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_assignment(text: str, *, multi: bool) -> tuple[str, list[Value]]:
    """``KEY=V1,V2,...`` (or ``KEY=VALUE``) into the key and its values."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not key or not values.strip():
        form = "KEY=V1,V2,..." if multi else "KEY=VALUE"
        raise ConfigError(f"expected {form}, got {text!r}")
    items = values.split(",") if multi else [values]
    if any(not v.strip() for v in items):
        raise ConfigError(f"{key}: empty value in {values!r}")
    return key, [parse_value(v) for v in items]


def apply_key(data: dict[str, Any], key: str, value: Value, source: str) -> None:
    """Set the dotted ``key`` of a parsed TOML document (missing tables are created)."""
    parts = key.split(".")
    node: Any = data
    for depth, part in enumerate(parts[:-1]):
        where = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ConfigError(f"{source}: {key}: {where} is not an element of a "
                                  f"{len(node)}-element array")
            node = node[int(part)]
        elif isinstance(node, dict) and isinstance(node.get(part), dict | list):
            node = node[part]
        elif isinstance(node, dict) and part not in node:
            # a table the file leaves out (its defaults apply): materialise it; a misspelt
            # name is then an unknown key of the config, exit 2 naming it
            node[part] = {}
            node = node[part]
        else:
            raise ConfigError(f"{source}: {key}: no table [{where}] in the config")
    leaf = parts[-1]
    if isinstance(node, list):
        if not leaf.isdigit() or int(leaf) >= len(node):
            raise ConfigError(f"{source}: {key}: not an element of the array")
        node[int(leaf)] = value
    elif isinstance(node, dict):
        if isinstance(node.get(leaf), dict):
            raise ConfigError(f"{source}: {key}: is a table, not a value")
        node[leaf] = value
    else:
        raise ConfigError(f"{source}: {key}: not inside a table")


def grid_points(axes: Sequence[tuple[str, Sequence[Value]]]) -> list[dict[str, Value]]:
    """The Cartesian product of the axes, as ``{key: value}`` per point (last axis fastest)."""
    keys = [k for k, _ in axes]
    return [dict(zip(keys, combo, strict=True))
            for combo in itertools.product(*(values for _, values in axes))]


def point_document(base: dict[str, Any], fixed: dict[str, Value], point: dict[str, Value],
                   source: str) -> dict[str, Any]:
    """The TOML document of one grid point: base + fixed overrides + the point's values."""
    data = copy.deepcopy(base)
    for key, value in (*fixed.items(), *point.items()):
        apply_key(data, key, value, source)
    return data
