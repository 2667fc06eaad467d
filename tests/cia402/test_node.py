"""`hil drive` as a CANopen node: SDO, NMT, PDOs, the CiA 402 state machine, faults, with
canopen's BaseNode402 as the master over the embedded hub (the drive is its own process)."""

from __future__ import annotations

import json
import struct
import time
from typing import TYPE_CHECKING

import can
import canopen
import pytest
from canopen.sdo import SdoAbortedError

from hil.canopen import cia402 as sm
from hil.canopen.objects import RUNTIME
from tests.cia402.master import CONFIG, EDS, NODE, Lockstep

if TYPE_CHECKING:
    from pathlib import Path

pytestmark = pytest.mark.timeout(300)


def _walk(node: canopen.BaseNode402, target: str) -> int:
    node.state = target
    assert node.state == target
    return int(node.statusword)


def _constant_entries(od: canopen.ObjectDictionary) -> list[tuple[int, int, object]]:
    out = []
    for obj in od.values():
        subs = list(obj.values()) if hasattr(obj, "subindices") else [obj]
        for var in subs:
            if obj.index in RUNTIME or var.default is None:
                continue
            out.append((obj.index, var.subindex if hasattr(obj, "subindices") else 0,
                        var.default))
    return out


def test_sdo_reads_every_constant_object_as_the_eds_default_and_refuses_read_only(
        start_drive, master) -> None:
    _network, make = master
    start_drive()
    node = make()
    od = canopen.import_od(str(EDS), NODE)
    entries = _constant_entries(od)
    assert len(entries) > 80  # every parameter of the EDS, PDO parameters included
    for index, sub, default in entries:
        var = node.sdo[index] if sub == 0 and not hasattr(od[index], "subindices") \
            else node.sdo[index][sub]
        assert var.raw == default, f"0x{index:04X}:{sub}"
    assert node.sdo[0x1000].raw == 0x00020192
    # rated torque: the config's k_t * i_max (0.07 N*m/A * 40 A), mN*m
    assert node.sdo[0x6076].raw == 2800
    with pytest.raises(SdoAbortedError) as err:
        node.sdo[0x6041].raw = 0x27
    assert err.value.code == 0x06010002
    with pytest.raises(SdoAbortedError) as err:
        node.sdo[0x1018][1].raw = 1
    assert err.value.code == 0x06010002


def test_tpdo1_remapped_in_pre_operational_changes_the_frames(start_drive, master) -> None:
    network, make = master
    start_drive()
    node = make()
    frames: list[bytes] = []
    network.subscribe(0x180 + NODE, lambda _i, data, _t: frames.append(bytes(data)))
    node.nmt.state = "OPERATIONAL"
    time.sleep(0.5)
    assert frames
    assert all(len(f) == 6 for f in frames)
    with pytest.raises(SdoAbortedError) as err:  # not while OPERATIONAL (CiA 301)
        node.sdo[0x1A00][0].raw = 0
    assert err.value.code == 0x08000022
    node.nmt.state = "PRE-OPERATIONAL"
    time.sleep(0.2)
    node.sdo[0x1A00][0].raw = 0
    node.sdo[0x1A00][1].raw = 0x60410010
    node.sdo[0x1A00][2].raw = 0x60610008  # modes of operation display
    node.sdo[0x1A00][0].raw = 2
    with pytest.raises(SdoAbortedError) as err:  # a non-mappable object
        node.sdo[0x1A00][3].raw = 0x10000020
    assert err.value.code == 0x06040041
    node.sdo[0x6060].raw = 1
    frames.clear()
    node.nmt.state = "OPERATIONAL"
    time.sleep(0.5)
    assert frames
    assert all(len(f) == 3 for f in frames)
    assert struct.unpack("<Hb", frames[-1]) == (0x240, 1)  # SWITCH ON DISABLED, remote; pp


def test_base_node_402_walks_every_state_with_the_standard_statusword(start_drive,
                                                                       master) -> None:
    _network, make = master
    start_drive()
    node = make()
    node.setup_402_state_machine()
    node.nmt.state = "OPERATIONAL"
    node.check_statusword(timeout=2.0)
    assert node.state == "SWITCH ON DISABLED"
    seen = {}
    for target in ("READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED", "SWITCHED ON",
                   "READY TO SWITCH ON", "SWITCH ON DISABLED", "OPERATION ENABLED",
                   "QUICK STOP ACTIVE"):
        seen[target] = _walk(node, target)
    # voltage enabled from READY TO SWITCH ON on, remote always, quick stop bit per state
    assert seen["SWITCH ON DISABLED"] & 0x6F | sm.SW_REMOTE == 0x240 | sm.SW_REMOTE
    assert seen["READY TO SWITCH ON"] & 0x27F == 0x231
    assert seen["SWITCHED ON"] & 0x27F == 0x233
    assert seen["OPERATION ENABLED"] & 0x27F == 0x237
    assert seen["QUICK STOP ACTIVE"] & 0x6F == 0x07
    # 605A = 2 (default): the quick stop ends in SWITCH ON DISABLED by itself
    for _ in range(100):  # 0.1 s of SYNCs: the ramp from standstill is over at once
        node.network.send_message(0x80, b"")
        time.sleep(0.002)
    deadline = time.monotonic() + 10
    while node.state != "SWITCH ON DISABLED" and time.monotonic() < deadline:
        node.check_statusword(timeout=1.0)
    assert node.state == "SWITCH ON DISABLED"
    # 605A = 6: stays in QUICK STOP ACTIVE, and enable operation goes back (transition 16)
    node.sdo[0x605A].raw = 6
    _walk(node, "OPERATION ENABLED")
    _walk(node, "QUICK STOP ACTIVE")
    time.sleep(0.3)
    node.check_statusword(timeout=1.0)
    assert node.state == "QUICK STOP ACTIVE"
    node.controlword = sm.CW_SWITCH_ON | sm.CW_ENABLE_VOLTAGE | sm.CW_QUICK_STOP | \
        sm.CW_ENABLE_OPERATION
    deadline = time.monotonic() + 5
    while node.state != "OPERATION ENABLED" and time.monotonic() < deadline:
        node.check_statusword(timeout=1.0)
    assert node.state == "OPERATION ENABLED"
    with pytest.raises(ValueError, match="cannot be entered"):
        node.state = "FAULT"


def _safety_config(tmp_path: Path) -> Path:
    """The paper config with a 20 A over-current trip of the power stage."""
    text = CONFIG.read_text().replace('scenario = "scenarios/',
                                      f'scenario = "{CONFIG.parent}/scenarios/')
    path = tmp_path / "tripping.toml"
    path.write_text(text + "\n[safety]\ni_trip = 20.0\n")
    return path


def test_scheduled_over_current_gives_fault_reaction_fault_emcy_and_reset(
        start_drive, master, tmp_path: Path) -> None:
    network, make = master
    # a 2.5 N*m load impulse at 0.1 s: the controller's answer exceeds the 20 A trip
    drive = start_drive("--sync-clock", "--fault", "load_impulse@0.1+0.01:torque=2.5",
                        config=_safety_config(tmp_path))
    node = make()
    emcy: list[bytes] = []
    network.subscribe(0x80 + NODE, lambda _i, data, _t: emcy.append(bytes(data)))
    statuswords: list[int] = []
    network.subscribe(0x180 + NODE,
                      lambda _i, data, _t: statuswords.append(int.from_bytes(data[:2], "little")))
    node.sdo[0x1802][2].raw = 1  # TPDO3: one frame per SYNC (the lockstep's answer)
    node.sdo[0x1A02][0].raw = 0
    node.sdo[0x1A02][1].raw = 0x60410010
    node.sdo[0x1A02][0].raw = 1
    node.sdo[0x1802][1].raw = 0x380 + NODE
    node.setup_402_state_machine()
    node.nmt.state = "OPERATIONAL"
    node.check_statusword(timeout=2.0)
    node.op_mode = "PROFILED POSITION"
    node.state = "OPERATION ENABLED"
    step = Lockstep(network, 0x380 + NODE)
    words = [int.from_bytes(step.sync(), "little") for _ in range(200)]  # 0.2 s
    states = [sm.state_of(w) for w in words]
    assert sm.State.FAULT in states
    first_fault = states.index(sm.State.FAULT)
    assert states[first_fault - 1] is sm.State.FAULT_REACTION_ACTIVE
    assert all(s is sm.State.OPERATION_ENABLED for s in states[:90])  # before 0.1 s
    assert any(sm.state_of(w) is sm.State.FAULT_REACTION_ACTIVE for w in statuswords)
    code, register = struct.unpack_from("<HB", emcy[0])
    assert (code, register) == (0x2310, 0x03)
    assert node.sdo[0x603F].raw == 0x2310
    assert node.sdo[0x1001].raw == 0x03
    node.controlword = sm.CW_FAULT_RESET
    node.check_statusword(timeout=2.0)
    deadline = time.monotonic() + 5
    while node.state != "SWITCH ON DISABLED" and time.monotonic() < deadline:
        node.check_statusword(timeout=1.0)
    assert node.state == "SWITCH ON DISABLED"
    assert node.sdo[0x603F].raw == 0
    assert struct.unpack_from("<HB", emcy[-1]) == (0, 0)  # error reset
    code, err = drive.stop()
    assert code == 130, err
    report = json.loads((drive.out / "canopen.json").read_text())
    path = [t["to"] for t in report["transitions"]]
    assert path[-3:] == ["FAULT_REACTION_ACTIVE", "FAULT", "SWITCH_ON_DISABLED"]
    assert report["emcy"][0]["code"] == 0x2310


def test_plain_python_can_sees_the_cia301_cob_ids_and_bytes(start_drive, fresh_hub) -> None:
    bus = can.Bus(interface="remote", channel=fresh_hub)
    try:
        start_drive()
        deadline = time.monotonic() + 120
        boot = None
        while time.monotonic() < deadline:
            msg = bus.recv(0.5)
            if msg is not None and msg.arbitration_id == 0x700 + NODE:
                boot = msg
                break
        assert boot is not None
        assert bytes(boot.data) in (b"\x00", b"\x7f")
        bus.send(can.Message(arbitration_id=0x000, data=[0x01, NODE], is_extended_id=False))
        # RPDO1 (0x200 + N): controlword 0x0006 (shutdown) + target position 1234
        bus.send(can.Message(arbitration_id=0x200 + NODE,
                             data=struct.pack("<Hi", 0x0006, 1234), is_extended_id=False))
        tpdo1 = []
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            msg = bus.recv(0.5)
            if msg is not None and msg.arbitration_id == 0x180 + NODE:
                tpdo1.append(bytes(msg.data))
                if struct.unpack("<H", tpdo1[-1][:2])[0] & 0x6F == 0x21:
                    break
        assert tpdo1, "no TPDO1 on 0x180 + N"
        status, position = struct.unpack("<Hi", tpdo1[-1])
        assert status & 0x6F == 0x21
        assert status & sm.SW_VOLTAGE_ENABLED
        assert abs(position) < 100  # the rotor at rest near 0
        assert len(tpdo1[-1]) == 6
    finally:
        bus.shutdown()
