"""The bench's DBC rewritten for another node id (for generic tools: cantools, can.viewer,
Vector tools decode that axis without masks).

Every identifier becomes ``node_id << 5 | cmd``; the E2E DataIDs follow because they are
the CAN ID (profile 5) or ``(CAN ID + counter) mod 256`` (profile 2), and the comments that
spell them out for node 1 are rewritten with the new values. Layouts are untouched: they
come from the one DBC (``dbc/hil_pmsm.dbc``), whatever other work adds to it.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

from hil.errors import ConfigError
from hil.link.catalogue import CMD_MASK, DBC_NODE_ID, MAX_NODE_ID, NODE_ID_SHIFT, load_dbc

if TYPE_CHECKING:
    from pathlib import Path

_NODE1_ID = re.compile(r"\(0x([0-9a-fA-F]+)( \+ c)? for node " + str(DBC_NODE_ID) + r"\)")


def dbc_for_node(node_id: int, dbc_path: str | Path | None = None) -> str:
    """DBC text of ``dbc_path`` (default: the bench's) with every frame moved to ``node_id``.

    Raises
    ------
    ConfigError
        Node id out of 0..63 or an unreadable DBC.

    Examples
    --------
    >>> import cantools
    >>> db = cantools.database.load_string(dbc_for_node(5), database_format="dbc")
    >>> hex(db.get_message_by_name("Measurement").frame_id)
    '0xa1'
    """
    if not 0 <= node_id <= MAX_NODE_ID:
        raise ConfigError(f"--node-id must be 0..{MAX_NODE_ID}, got {node_id}")
    _, db = load_dbc(dbc_path)

    def moved(frame_id: int) -> int:
        return (node_id << NODE_ID_SHIFT) | (frame_id & CMD_MASK)

    def comment(text: str) -> str:
        def sub(match: re.Match[str]) -> str:
            new = moved(int(match[1], 16))
            if match[2]:  # profile 2: DataIDList[c] = (CAN ID + c) mod 256
                return f"({new & 0xFF:#04x} + c for node {node_id})"
            return f"({new:#05x} for node {node_id})"

        return _NODE1_ID.sub(sub, text)

    for msg in db.messages:
        msg.frame_id = moved(msg.frame_id)
        if isinstance(msg.comment, str):
            msg.comment = comment(msg.comment)
    text = db.as_dbc_string()
    if node_id != DBC_NODE_ID:
        text = text.replace("Identifiers are defined for node 1 and carry",
                            f"Identifiers are written for node {node_id} (`hil dbc --node-id "
                            f"{node_id}`) and carry", 1)
    return text
