"""Generic validation of a TOML table: typed, ranged access to its keys, and leftover
keys as errors naming the file and the key."""

from __future__ import annotations

import math
from typing import Any

from hil.config.limits import INT_LIMIT, MAGNITUDE_LIMIT
from hil.errors import ConfigError

MISSING: Any = object()
"""The default of a required key (absent: an error saying so)."""


def _fmt(bound: float | None) -> str:
    if bound is None:
        return ""
    if isinstance(bound, float):
        return f"{bound:g}"
    return str(bound)


class Section:
    """Typed, validated access to one TOML table; leftover keys are errors."""

    def __init__(self, source: str, name: str, data: object) -> None:
        self.source = source
        self.name = name
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: [{name}] must be a table, got {type(data).__name__}")
        self.data: dict[str, Any] = dict(data)

    def qualified(self, key: str) -> str:
        """``key`` with the table's dotted name (as errors name it)."""
        return f"{self.name}.{key}" if self.name else key

    def error(self, key: str, message: str) -> ConfigError:
        return ConfigError(f"{self.source}: {self.qualified(key)}: {message}")

    def number(
        self,
        key: str,
        default: object = MISSING,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        optional: bool = False,
        lo: float | None = None,
        hi: float | None = None,
    ) -> Any:
        """A finite float; ``lo``/``hi`` give its physical range (inclusive).

        Every number also obeys :data:`MAGNITUDE_LIMIT` (no 1e300, no 1e-300).
        """
        value = self.data.pop(key, default)
        if value is MISSING:
            raise self.error(key, "missing (required)")
        if value is None and optional:
            return None
        return self.check_number(key, value, positive=positive, nonnegative=nonnegative,
                                 lo=lo, hi=hi)

    def check_number(self, key: str, value: object, *, positive: bool = False,
                     nonnegative: bool = False, lo: float | None = None,
                     hi: float | None = None) -> float:
        """Validate one number (type, finiteness, magnitude, sign, range) of ``key``."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"expected a number, got {value!r}")
        try:
            value = float(value)
        except OverflowError:
            raise self.error(key, f"must be finite, got {value!r}") from None
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, got {value!r}")
        if positive and not value > 0.0:
            raise self.error(key, f"must be > 0, got {value!r}")
        if nonnegative and value < 0.0:
            raise self.error(key, f"must be >= 0, got {value!r}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.error(key, f"must be in {_fmt(lo)}..{_fmt(hi)}, got {value!r}")
        size = abs(value)
        if size > MAGNITUDE_LIMIT or (0.0 < size < 1.0 / MAGNITUDE_LIMIT**2):
            raise self.error(key, f"{value!r} is outside the range any bench quantity has "
                             f"(|x| <= {MAGNITUDE_LIMIT:g} and 0 or >= "
                             f"{1.0 / MAGNITUDE_LIMIT**2:g})")
        return value

    def integer(self, key: str, default: object = MISSING, *, lo: int | None = None,
                hi: int | None = None) -> int:
        value = self.data.pop(key, default)
        if value is MISSING:
            raise self.error(key, "missing (required)")
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected an integer, got {value!r}")
        if hi is None and abs(value) > INT_LIMIT:
            raise self.error(key, f"must be at most {INT_LIMIT} in size, got {value!r}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.error(key, f"must be in {_fmt(lo)}..{_fmt(hi)}, got {value!r}")
        return value

    def string(self, key: str, default: object = MISSING, *,
               choices: tuple[str, ...] | None = None, optional: bool = False) -> Any:
        value = self.data.pop(key, default)
        if value is MISSING:
            raise self.error(key, "missing (required)")
        if value is None and optional:
            return None
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {value!r}")
        if choices is not None and value not in choices:
            raise self.error(key, f"must be one of {', '.join(choices)}; got {value!r}")
        return value

    def boolean(self, key: str, default: object = MISSING) -> bool:
        value = self.data.pop(key, default)
        if value is MISSING:
            raise self.error(key, "missing (required)")
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {value!r}")
        return value

    def sub(self, key: str) -> Section:
        return Section(self.source, self.qualified(key), self.data.pop(key, {}))

    def raw(self, key: str, default: object = MISSING) -> Any:
        value = self.data.pop(key, default)
        if value is MISSING:
            raise self.error(key, "missing (required)")
        return value

    def done(self) -> None:
        if self.data:
            unknown = ", ".join(sorted(self.qualified(k) for k in self.data))
            raise ConfigError(f"{self.source}: unknown key(s): {unknown}")
