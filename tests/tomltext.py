"""Edit a config's TOML text the way the tests need: set keys of a table that may exist."""

from __future__ import annotations

import re


def set_keys(text: str, table: str, keys: dict[str, str]) -> str:
    """``text`` with ``keys`` (TOML values as text) set in ``[table]``: an existing key's line
    is replaced, a missing key goes right under the table's header, a missing table is
    appended.

    >>> set_keys('[a]\\nx = 1\\n', "a", {"x": "2", "y": '"z"'})
    '[a]\\ny = "z"\\nx = 2\\n'
    """
    header = f"[{table}]"
    lines = text.splitlines()
    if header not in (ln.strip() for ln in lines):
        return text.rstrip("\n") + f"\n\n{header}\n" + "".join(
            f"{k} = {v}\n" for k, v in keys.items())
    start = next(i for i, ln in enumerate(lines) if ln.strip() == header)
    end = next((i for i in range(start + 1, len(lines))
                if lines[i].lstrip().startswith("[")), len(lines))
    missing = dict(keys)
    for i in range(start + 1, end):
        match = re.match(r"\s*([A-Za-z0-9_]+)\s*=", lines[i])
        if match and match.group(1) in missing:
            lines[i] = f"{match.group(1)} = {missing.pop(match.group(1))}"
    lines[start + 1:start + 1] = [f"{k} = {v}" for k, v in missing.items()]
    return "\n".join(lines) + "\n"
