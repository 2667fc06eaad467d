"""Bus factory on python-can's virtual interface, and the DBC itself."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cantools
import pytest

from firmware_model.signals import GateCommand, Measurement
from hil.errors import ConfigError, TransportError
from hil.link.bus import (
    TransportKind,
    is_virtual,
    make_message,
    open_bus,
    resolve_auto,
    socketcan_available,
)
from hil.link.catalogue import default_dbc_path, layout_hash
from hil.link.codec import Codec
from hil.link.receiver import FrameReceiver

REPO = Path(__file__).resolve().parents[2]
DBC = REPO / "dbc" / "hil_pmsm.dbc"

pytestmark = pytest.mark.timeout(60)


def test_virtual_bus_carries_codec_frames() -> None:
    codec = Codec()
    rx = FrameReceiver(codec)
    plant = open_bus("virtual", "link-test")
    firmware = open_bus("virtual", "link-test")
    try:
        plant.send(make_message(*codec.encode_measurement(Measurement(9, -5, 5, 123))))
        msg = firmware.recv(2.0)
        assert msg is not None
        frame = rx.handle_message(msg)
        assert frame is not None
        assert frame.payload == Measurement(9, -5, 5, 123)
        firmware.send(make_message(*codec.encode_command(GateCommand(9, 3)), fd=True))
        back = plant.recv(2.0)
        assert back is not None
        assert back.is_fd
        assert back.bitrate_switch
        reply = rx.handle_message(back)
        assert reply is not None
        assert reply.payload == GateCommand(9, 3)
    finally:
        plant.shutdown()
        firmware.shutdown()


def test_python_can_config_is_ignored_unless_opted_in(tmp_path: Path) -> None:
    # CAN_INTERFACE in the environment must not redirect an explicit, ignore_config bus
    env = dict(os.environ, CAN_INTERFACE="socketcan", CAN_CHANNEL="vcan9", CAN_BITRATE="125000")
    code = (
        "from hil.link.bus import open_bus\n"
        "b = open_bus('virtual', 'x', bitrate=500000)\n"
        "print(type(b).__name__); b.shutdown()\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=tmp_path,
    )
    assert out.stdout.strip() == "VirtualBus"


@pytest.mark.parametrize(
    ("interface", "channel", "virtual"),
    [
        ("virtual", "anything", True),
        ("socketcan", "vcan0", True),
        ("socketcan", "can0", False),
        ("remote", "ws://127.0.0.1:5000/", True),
        ("remote", "ws://localhost:5000/", True),
        ("remote", "ws://10.0.0.2:5000/", False),
        ("udp_multicast", "239.74.163.2", False),
        ("pcan", "PCAN_USBBUS1", False),
    ],
)
def test_is_virtual(interface: str, channel: str, virtual: bool) -> None:
    assert is_virtual(interface, channel) is virtual


def test_resolve_auto_matches_the_kernel() -> None:
    resolved = resolve_auto("auto")
    if socketcan_available():
        assert (resolved.interface, resolved.channel) == ("socketcan", "vcan0")
    else:
        assert resolved.kind is TransportKind.EMBEDDED_HUB
        assert resolved.needs_hub
        with pytest.raises(TransportError, match="embedded hub"):
            open_bus("auto", None)
    assert resolve_auto("pcan", "PCAN_USBBUS1").kind is TransportKind.EXPLICIT


def test_open_bus_errors_are_transport_errors() -> None:
    with pytest.raises(TransportError, match="nosuch"):
        open_bus("nosuch", "x")
    with pytest.raises(TransportError, match="fd is false"):
        open_bus("virtual", "x", data_bitrate=2_000_000)
    if not socketcan_available("vcan0"):
        with pytest.raises(TransportError, match="SocketCAN"):
            open_bus("socketcan", "vcan0")


def test_cantools_dump_works() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "cantools", "dump", str(DBC)],
        capture_output=True,
        text=True,
        check=True,
    )
    for name in ("Measurement", "GateCommand", "PwmCommand", "PlantHeartbeat", "BenchControl"):
        assert f"Name:           {name}" in out.stdout


def test_dbc_is_the_codecs_source_and_documented() -> None:
    assert default_dbc_path().resolve() == DBC.resolve()
    db = cantools.database.load_file(str(DBC))
    assert isinstance(db, cantools.database.can.Database)
    for msg in db.messages:
        assert msg.frame_id >> 5 == 1, msg.name  # written for node 1
        assert msg.length <= 8, msg.name  # classic CAN
        assert msg.comment, msg.name
    meas = db.get_message_by_name("Measurement")
    assert meas.get_signal_by_name("I_a").scale == 1 / 32
    assert "profile 5" in meas.comment
    assert Codec().layout_hash == layout_hash(db)


def test_codec_rejects_bad_inputs(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="node_id"):
        Codec(node_id=64)
    with pytest.raises(ConfigError, match="cannot load"):
        Codec(tmp_path / "missing.dbc")
    other = tmp_path / "node2.dbc"
    other.write_text(
        DBC.read_text().replace("BO_ 33 Measurement", "BO_ 65 Measurement").replace(" 33 ", " 65 ")
    )
    with pytest.raises(ConfigError, match="node-1"):
        Codec(other)


def test_node_ids_do_not_collide() -> None:
    ids = {n: set(Codec(node_id=n).frame_ids.values()) for n in (1, 2, 63)}
    assert not ids[1] & ids[2]
    assert not ids[2] & ids[63]
    assert max(ids[63]) <= 0x7FF
