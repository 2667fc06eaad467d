"""`hil dbc --node-id N`: generic tools decode node N's frames with no masks."""

from __future__ import annotations

import subprocess
import sys
from typing import TYPE_CHECKING

import cantools
import pytest

from firmware_model.signals import GateCommand, Measurement, PwmCommand
from hil.link.catalogue import default_dbc_path
from hil.link.codec import Codec
from hil.link.frames import BenchCommand, BenchControl

if TYPE_CHECKING:
    from pathlib import Path

HIL = [sys.executable, "-m", "hil.cli.main"]


def _frames(codec: Codec) -> list[tuple[int, bytes]]:
    return [
        codec.encode_measurement(Measurement(counter=7, i_a_code=-32, i_b_code=2047,
                                             encoder_count=65535)),
        codec.encode_command(GateCommand(counter=7, vector=5)),
        codec.encode_command(PwmCommand(counter=7, duty_a_code=1, duty_b_code=2000,
                                        duty_c_code=4095), counter=3),
        codec.encode_control(BenchControl(command=BenchCommand.STOP, seed=99)),
    ]


@pytest.mark.parametrize("node_id", [0, 5, 63])
def test_generated_dbc_decodes_that_node_without_masks(node_id: int, tmp_path: Path) -> None:
    out = tmp_path / f"node{node_id}.dbc"
    proc = subprocess.run([*HIL, "dbc", "--node-id", str(node_id), "--out", str(out)],
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr
    db = cantools.database.load_file(str(out), strict=True)
    ref = cantools.database.load_file(str(default_dbc_path()), strict=True)
    node, one = Codec(node_id=node_id), Codec(node_id=1)
    for (fid, data), (fid1, data1) in zip(_frames(node), _frames(one), strict=True):
        assert fid >> 5 == node_id
        decoded = db.decode_message(fid, data)  # the raw node-N id, no mask
        expected = ref.decode_message(fid1, data1)
        # same values; only the E2E CRC differs (its DataID is the CAN ID)
        assert {k: v for k, v in decoded.items() if k != "CRC"} == \
            {k: v for k, v in expected.items() if k != "CRC"}
        assert node.decode(fid, data, 0.0).payload == one.decode(fid1, data1, 0.0).payload
    text = out.read_text()
    if node_id != 1:
        assert "for node 1)" not in text  # the DataID comments moved with the ids
    assert f"({(node_id << 5) | 1:#05x} for node {node_id})" in text


def test_node_id_out_of_range_is_refused() -> None:
    proc = subprocess.run([*HIL, "dbc", "--node-id", "64"], capture_output=True, text=True,
                          timeout=60, check=False)
    assert proc.returncode == 2
    assert "--node-id must be 0..63" in proc.stderr
