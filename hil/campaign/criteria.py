"""Pass criteria of a campaign: the pytest plugin's checks (:mod:`hil.testing.checks`).

A criterion names a check and its keyword arguments as the test would write them::

    [[criteria]]
    check = "settles_within"        # settles_within, stays_within, overshoot_below,
    signal = "position_error"       # reaches_safe_state_within, metric_below,
    target = 0.0                    # no_deadline_misses
    tol = 0.01
    after = 0.02
    within = 0.03
    when = { faults = ["none"] }    # optional: only the cells with these axis labels

so a campaign cell and a pytest case judge a run by the same code and a failing cell
carries the very message the test would print.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from hil.errors import ConfigError
from hil.testing import checks

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    from hil.testing.result import BenchRun

CHECKS: dict[str, Callable[..., None]] = {
    "settles_within": checks.settles_within,
    "stays_within": checks.stays_within,
    "overshoot_below": checks.overshoot_below,
    "reaches_safe_state_within": checks.reaches_safe_state_within,
    "metric_below": checks.metric_below,
    "no_deadline_misses": checks.no_deadline_misses,
}
"""The checks a criterion may name, by name."""


@dataclass(frozen=True, slots=True)
class Criterion:
    """One pass criterion: ``check(run, **args)``, for the cells ``when`` selects."""

    check: str
    args: tuple[tuple[str, Any], ...]
    when: tuple[tuple[str, tuple[str, ...]], ...] = ()
    """(axis, labels): the criterion applies to a cell whose axis label is one of them."""

    def applies(self, labels: Mapping[str, str]) -> bool:
        """Whether this criterion judges a cell with these axis labels."""
        return all(labels.get(axis) in allowed for axis, allowed in self.when)

    def describe(self) -> str:
        """The check as a call, e.g. ``metric_below(key='x', limit=1.0)``."""
        args = ", ".join(f"{k}={v!r}" for k, v in self.args)
        return f"{self.check}({args})"


def parse_criterion(raw: object, where: str, axes: Mapping[str, tuple[str, ...]]) -> Criterion:
    """A ``[[criteria]]`` table, its check and arguments validated (ConfigError if not)."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expected a table, got {type(raw).__name__}")
    data = dict(raw)
    name = data.pop("check", None)
    if name not in CHECKS:
        raise ConfigError(f"{where}: check must be one of {', '.join(CHECKS)}, got {name!r}")
    when = _when(data.pop("when", {}), where, axes)
    func = CHECKS[name]
    try:
        inspect.signature(func).bind(None, **data)
    except TypeError as exc:
        params = [p for p in inspect.signature(func).parameters if p != "run"]
        raise ConfigError(f"{where}: {name}: {exc}; its arguments: "
                          f"{', '.join(params) or 'none'}") from None
    for key, value in data.items():
        if not isinstance(value, int | float | str) or isinstance(value, bool):
            raise ConfigError(f"{where}: {name}: {key} must be a number or a signal name, "
                              f"got {value!r}")
    return Criterion(check=str(name), args=tuple(sorted(data.items())), when=when)


def _when(raw: object, where: str, axes: Mapping[str, tuple[str, ...]]) -> tuple[
        tuple[str, tuple[str, ...]], ...]:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: when must be a table of axis = label(s), got {raw!r}")
    out: list[tuple[str, tuple[str, ...]]] = []
    for axis, value in raw.items():
        if axis not in axes:
            raise ConfigError(f"{where}: when: no axis {axis!r}; axes: {', '.join(axes)}")
        labels = tuple(str(v) for v in (value if isinstance(value, list) else [value]))
        unknown = [v for v in labels if v not in axes[axis]]
        if unknown:
            raise ConfigError(f"{where}: when: {axis} has no label {unknown[0]!r}; its "
                              f"labels: {', '.join(axes[axis])}")
        out.append((axis, labels))
    return tuple(out)


def judge(run: BenchRun, criteria: tuple[Criterion, ...]) -> tuple[bool, str]:
    """(passed, message): every criterion in order; the message of each that failed,
    exactly as the check raised it (joined by blank lines)."""
    failures: list[str] = []
    for criterion in criteria:
        try:
            CHECKS[criterion.check](run, **dict(criterion.args))
        except checks.HilAssertionError as exc:
            failures.append(str(exc))
        except KeyError as exc:  # a signal the run does not have
            failures.append(f"{criterion.describe()}: {exc.args[0] if exc.args else exc}")
    return not failures, "\n\n".join(failures)
