"""Text of the shipped configs for tests that edit them and write a copy elsewhere.

The paper configs name their cycle in a scenario file (``scenario = "scenarios/..."``,
relative to the config). A copy in ``tmp_path`` would not find it, so tests take the text
with that file pasted in as an inline ``[scenario]`` table: the same run
(tests/config/test_scenario_file.py).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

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
