"""What crosses vcan0 is what the DBC says: a candump -L capture decodes with dbc/hil_pmsm.dbc."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import pytest

from .conftest import Candump, start_peer

if TYPE_CHECKING:
    from collections.abc import Callable
    from types import ModuleType

pytestmark = pytest.mark.vcan

ROUNDS = 30  # every DBC message 30 times
PERIOD = 0.001  # 1 kHz, a control period


def test_candump_capture_decodes_with_the_dbc(  # noqa: PLR0917
    candump: Callable[[str], Candump],
    hil_dbc: Any,
    hil_dbc_path: Any,
    vcan_channel: str,
    vcan_peer: ModuleType,
    timing_slack: float,
) -> None:
    expected = vcan_peer.dbc_frames(hil_dbc, ROUNDS)
    with candump("dbc-run") as cap:
        sender = start_peer(
            ["dbc-send", vcan_channel, str(hil_dbc_path), str(ROUNDS), str(PERIOD)],
            ready_timeout=120 * timing_slack,
        )
        out, err = sender.communicate(timeout=120 * timing_slack)
        assert sender.returncode == 0, err
        assert out.strip() == f"SENT {len(expected)}"
    frames = cap.stop()

    # candump's own text format, as can-utils writes it
    assert all(line.startswith("(") and f") {vcan_channel} " in line for line in cap.lines)
    assert len(frames) == len(expected), (len(frames), len(expected))
    for k, (msg, (frame_id, data, values)) in enumerate(zip(frames, expected, strict=False)):
        assert (msg.arbitration_id, msg.is_extended_id, bytes(msg.data)) == (
            frame_id,
            False,
            data,
        ), f"frame {k}"
        dbc_msg = hil_dbc.get_message_by_frame_id(msg.arbitration_id)
        assert msg.dlc == dbc_msg.length
        assert dbc_msg.decode(msg.data, scaling=False, decode_choices=False) == values
        hil_dbc.decode_message(msg.arbitration_id, msg.data)  # scaled, choices: must not raise
    # every DBC message was on the bus, and each one's Counter ran without a gap
    ids = [m.arbitration_id for m in frames]
    assert set(ids) == {m.frame_id for m in hil_dbc.messages}
    for dbc_msg in hil_dbc.messages:
        if "Counter" in [s.name for s in dbc_msg.signals]:
            width = 1 << dbc_msg.get_signal_by_name("Counter").length
            cnt = [
                dbc_msg.decode(m.data, decode_choices=False)["Counter"]
                for m in frames
                if m.arbitration_id == dbc_msg.frame_id
            ]
            assert cnt == [k % width for k in range(ROUNDS)], dbc_msg.name
    stamps = [m.timestamp for m in frames]
    assert stamps == sorted(stamps)
