"""Text of the shipped configs for tests that edit them and write a copy elsewhere.

The paper configs name their cycle in a scenario file (``scenario = "scenarios/..."``,
relative to the config). A copy in ``tmp_path`` would not find it, so tests take the text
with that file pasted in as an inline ``[scenario]`` table: the same run
(tests/config/test_scenario_file.py).
"""

from __future__ import annotations

import tomllib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pathlib import Path


def config_text(path: Path) -> str:
    """``path``'s text with the scenario file it names inlined as ``[scenario]``.

    A scenario file's arrays of tables (``[[moves]]``, ``[[commands]]``, ``[[faults]]``) become
    ``[[scenario.moves]]`` ...; a config with an inline ``[scenario]`` is returned as is.
    """
    text = path.read_text(encoding="utf-8")
    head, sep, rest = text.partition('\nscenario = "')
    if not sep:
        return text
    name, _, rest = rest.partition('"')
    rest = rest.partition("\n")[2]  # the rest of that line (its comment)
    scenario = (path.parent / name).read_text(encoding="utf-8")
    for table in ("moves", "commands", "faults"):
        scenario = scenario.replace(f"[[{table}]]", f"[[scenario.{table}]]")
    return head + "\n" + rest + "\n[scenario]\n" + scenario


def shortened(text: str, *, duration: float = 0.03, load_at: float | None = 0.018) -> str:
    """A paper cycle's text (:func:`config_text`) cut short: the ramp 5..49 ms is replaced
    by a 2 ms start to 60 rad/s, one 0.4 N*m load step at ``load_at`` (None: no load step),
    the end at ``duration``."""
    load_steps = "[]" if load_at is None else f"[[{load_at}, 0.4]]"
    replacements = {
        "duration = 0.35": f"duration = {duration}",
        "load_steps = [[0.15, 0.4], [0.30, 0.2]]": f"load_steps = {load_steps}",
        "start = 0.005\nomega_target = 200.0": "start = 0.002\nomega_target = 60.0",
        "start = 0.2\nomega_target = 0.0": f"start = {duration + 1.0}\nomega_target = 0.0",
    }
    for old, new in replacements.items():
        assert old in text, old
        text = text.replace(old, new)
    return text


def short_cycle_doc(path: Path, *, duration: float, load_at: float, start: float,
                    stop: float) -> dict[str, Any]:
    """Shipped paper config ``path`` as a document (its scenario file inlined) cut short: the
    first move starts at ``start`` (s) to 60 rad/s, the second (the stop) at ``stop``, one
    0.4 N*m load step at ``load_at``, the end at ``duration``."""
    from hil.config import inline_scenario

    data = inline_scenario(tomllib.loads(path.read_text(encoding="utf-8")), path, str(path))
    data["scenario"]["duration"] = duration
    data["scenario"]["load_steps"] = [[load_at, 0.4]]
    data["scenario"]["moves"][0]["start"] = start
    data["scenario"]["moves"][0]["omega_target"] = 60.0
    data["scenario"]["moves"][1]["start"] = stop
    return data
