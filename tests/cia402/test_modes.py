"""Modes of operation of `hil drive --sync-clock`, driven by a lockstep master: one SYNC at a
time, each answered by a synchronous TPDO, so the test knows the control step of every frame
(SYNC n ends at step 40 n: 0x1006 = 1 ms over T_s = 25 µs) and checks it against the plant's
true state in the run's tables."""

from __future__ import annotations

import json
import math
import struct
import time
from typing import TYPE_CHECKING

import numpy as np
import pytest

from firmware_model.ramp import RampGenerator, paper_moves
from hil.canopen import cia402 as sm
from hil.config import BenchConfig
from hil.plant import layout as lay
from hil.store.records import FIRMWARE_RECORD, PLANT_ROWS, RECORD_COLUMNS, FileTable, column
from tests.cia402.master import CONFIG, NODE, Lockstep

if TYPE_CHECKING:
    from pathlib import Path

    import canopen

pytestmark = pytest.mark.timeout(600)

COUNTS = 65536
STEPS_PER_SYNC = 40
ENABLE = sm.CW_SWITCH_ON | sm.CW_ENABLE_VOLTAGE | sm.CW_QUICK_STOP | sm.CW_ENABLE_OPERATION


def _setup(node: canopen.BaseNode402, mapping: list[int], mode: int) -> Lockstep:
    """TPDO3 = ``mapping``, synchronous (type 1), then OPERATIONAL, ``mode``, enabled."""
    node.sdo[0x1A02][0].raw = 0
    for i, word in enumerate(mapping, 1):
        node.sdo[0x1A02][i].raw = word
    node.sdo[0x1A02][0].raw = len(mapping)
    node.sdo[0x1802][2].raw = 1
    node.sdo[0x1802][1].raw = 0x380 + NODE
    node.nmt.state = "OPERATIONAL"
    node.sdo[0x6060].raw = mode
    for cw in (0x06, 0x07, ENABLE):
        node.sdo[0x6040].raw = cw
    assert node.sdo[0x6041].raw & 0x6F == 0x27
    return Lockstep(node.network, 0x380 + NODE)


def _true_counts(out: Path) -> np.ndarray:
    rows = FileTable(out / PLANT_ROWS, lay.ROW_WIDTH)
    return column(rows, lay.ROW_FIELDS.index("theta")) * COUNTS / (2 * math.pi)


def test_profile_position_one_revolution_reaches_the_target(start_drive, master) -> None:
    _network, make = master
    drive = start_drive("--sync-clock")
    node = make()
    step = _setup(node, [0x60410010, 0x60640020], mode=1)
    node.sdo[0x6081].raw = 5 * COUNTS  # 5 rev/s
    node.sdo[0x6083].raw = 160 * COUNTS  # 160 rev/s^2
    node.sdo[0x607A].raw = COUNTS  # one revolution
    node.sdo[0x6040].raw = ENABLE | sm.CW_NEW_SET_POINT
    frames = [struct.unpack("<Hi", step.sync()) for _ in range(3)]
    assert all(w & sm.SW_OP_12 for w, _ in frames)  # set-point acknowledged
    node.sdo[0x6040].raw = ENABLE
    n = 3
    while n < 1000:
        word, position = struct.unpack("<Hi", step.sync())
        n += 1
        if word & sm.SW_TARGET_REACHED:
            break
    assert word & sm.SW_TARGET_REACHED, "no target reached within 1 s"
    assert not word & sm.SW_OP_12  # acknowledge cleared with bit 4
    assert 200 < n < 300  # 0.2 s at 5 rev/s + ramps of 31 ms + the 5 ms window
    assert abs(position - COUNTS) <= 2
    step.sync()  # the row of the step the last frame reported
    code, err = drive.stop()
    assert code == 130, err
    true = _true_counts(drive.out)[n * STEPS_PER_SYNC]
    assert abs(position - true) <= 2


def test_profile_velocity_and_homing_on_the_spot_and_on_the_index(start_drive,
                                                                   master) -> None:
    _network, make = master
    drive = start_drive("--sync-clock")
    node = make()
    step = _setup(node, [0x60410010, 0x606C0020], mode=3)
    node.sdo[0x6083].raw = 160 * COUNTS
    node.sdo[0x60FF].raw = 2 * COUNTS  # 2 rev/s
    for _ in range(200):
        word, velocity = struct.unpack("<Hi", step.sync())
        if word & sm.SW_TARGET_REACHED:
            break
    assert word & sm.SW_TARGET_REACHED
    assert abs(velocity - 2 * COUNTS) <= node.sdo[0x606D].raw
    node.sdo[0x60FF].raw = 0
    for _ in range(200):
        word, velocity = struct.unpack("<Hi", step.sync())
        if word & sm.SW_OP_12:  # speed = 0
            break
    assert word & sm.SW_OP_12
    # homing 37: here is home; the position actual becomes the home offset
    node.sdo[0x6060].raw = 6
    node.sdo[0x6098].raw = 37
    node.sdo[0x607C].raw = 1000
    node.sdo[0x6040].raw = ENABLE | sm.CW_NEW_SET_POINT
    word, _ = struct.unpack("<Hi", step.sync())
    position = node.sdo[0x6064].raw  # the same step: the physics waits for the next SYNC
    assert word & sm.SW_OP_12
    assert word & sm.SW_TARGET_REACHED  # homing attained
    assert abs(position - 1000) <= 5  # the rotor's standstill jitter, +-3 increments
    # homing 34: to the next index pulse (encoder count 0) in the positive direction
    node.sdo[0x6040].raw = ENABLE
    node.sdo[0x6098].raw = 34
    node.sdo[0x607C].raw = 0
    node.sdo[0x6099][2].raw = COUNTS  # 1 rev/s
    node.sdo[0x6040].raw = ENABLE | sm.CW_NEW_SET_POINT
    for _n in range(1, 1500):
        word, _ = struct.unpack("<Hi", step.sync())
        if word & sm.SW_OP_12:
            break
    position = node.sdo[0x6064].raw
    assert word & sm.SW_OP_12, "index pulse not found within 1.5 s"
    assert abs(position) <= 5
    step.sync()
    code, err = drive.stop()
    assert code == 130, err
    true = _true_counts(drive.out)
    k = len(true) - STEPS_PER_SYNC  # the step of the last frame read
    assert abs((true[k] + COUNTS / 2) % COUNTS - COUNTS / 2) <= 5  # at the index


def test_cyclic_synchronous_torque_accelerates_the_rotor_with_the_target(start_drive,
                                                                        master) -> None:
    """Mode 10: 0x6071 (‰ of 0x6076) taken at each SYNC and interpolated over the period;
    the rotor's true speed follows omega' = (T - b omega) / J, and the motor's true torque
    (k_t i_q) less the config's load (a step during the second phase) is the target."""
    _network, make = master
    drive = start_drive("--sync-clock")
    node = make()
    assert node.sdo[0x6502].raw & (1 << 9)  # cst announced
    rated = node.sdo[0x6076].raw * 1e-3  # N*m (the torque at i_max)
    step = _setup(node, [0x60410010, 0x606C0020, 0x60770010], mode=10)
    assert node.sdo[0x6061].raw == 10
    node.sdo[0x6071].raw = 100  # 10 % of the rated torque
    replies = [struct.unpack("<Hih", step.sync()) for _ in range(100)]
    node.sdo[0x6071].raw = -100
    replies += [struct.unpack("<Hih", step.sync()) for _ in range(100)]
    step.sync()
    code, err = drive.stop()
    assert code == 130, err
    assert all(w & 0x6F == 0x27 and w & sm.SW_OP_12 for w, _, _ in replies)
    motor = BenchConfig.from_toml(CONFIG).firmware.motor
    j, b = motor.j_rotor, motor.b_visc
    # the torque of each 1 ms period: the mean of its two SYNC targets (linear interpolation)
    torque = 0.1 * rated
    means = [torque] * 100 + [0.0] + [-torque] * 99
    model = [0.0]
    for tau in means:  # exact over a period of constant torque
        decay = math.exp(-b * 1e-3 / j)
        model.append((model[-1] - tau / b) * decay + tau / b)
    rows = FileTable(drive.out / PLANT_ROWS, lay.ROW_WIDTH)
    omega = column(rows, lay.ROW_FIELDS.index("omega"))
    i_q = column(rows, lay.ROW_FIELDS.index("i_q"))
    t_load = column(rows, lay.ROW_FIELDS.index("t_load"))
    # 0.2 rad/s: ten times the controller's tracking lag measured at 47 rad/s (0.02 rad/s)
    for n in (25, 50, 100, 150, 200):
        assert abs(omega[n * STEPS_PER_SYNC] - model[n]) < 0.2, n
        assert abs(replies[n - 1][1] * 2 * math.pi / COUNTS - model[n]) < 0.2, n  # 0x606C
    assert model[100] > 45.0  # it did accelerate: T / J * 0.1 s = 47.6 rad/s
    # the torque over the steady part of each phase, averaged over 80 periods: the MPC's
    # current ripple averages out to 0.1 % (measured); 2 % of the target
    for lo, hi, want in ((20, 100, torque), (120, 200, -torque)):
        span = slice(lo * STEPS_PER_SYNC, hi * STEPS_PER_SYNC)
        t_e = motor.k_t * i_q[span]
        assert (t_e - t_load[span]).mean() == pytest.approx(want, rel=0.02)
        actual = np.mean([q for _, _, q in replies[lo:hi]]) * rated * 1e-3  # 0x6077
        assert actual == pytest.approx(t_e.mean(), abs=0.02 * torque)


def _paper_positions(seconds: float) -> list[int]:
    """The paper cycle (0.35 s) repeated, as encoder counts every 1 ms."""
    gen = RampGenerator(paper_moves())
    end = gen.reference(0.35)[0]
    out = []
    for n in range(1, round(seconds * 1000) + 1):
        t = n * 1e-3
        cycles, within = divmod(t, 0.35)
        theta = cycles * end + gen.reference(within)[0]
        out.append(round(theta * COUNTS / (2 * math.pi)))
    return out


def _csp_run(start_drive, master, positions: list[int], name: str) -> tuple[Path, list]:
    _network, make = master
    drive = start_drive("--sync-clock", name=name)
    node = make()
    # the paper's ramps need 38 A of the 40 A limit; with the scenario's 0.2 N*m load left
    # on, the repeated cycles fall up to ~3500 increments (0.34 rad) behind: no window
    node.sdo[0x6065].raw = 0xFFFFFFFF
    step = _setup(node, [0x60410010, 0x60F40020], mode=8)
    replies = []
    for target in positions:
        frame = struct.pack("<Hi", ENABLE, target)
        replies.append(struct.unpack("<Hi", step.sync((0x200 + NODE, frame))))
    step.sync((0x200 + NODE, struct.pack("<Hi", ENABLE, positions[-1])))
    code, err = drive.stop()
    assert code == 130, err
    node.network.nodes.pop(NODE, None)
    return drive.out, replies


@pytest.mark.slow
def test_cyclic_synchronous_position_paper_cycle_deterministic_and_replayed(
        start_drive, master, hil_cli, tmp_path: Path) -> None:
    positions = _paper_positions(2.35)  # the paper cycle, then 2 s of repeated cycles
    out_a, replies = _csp_run(start_drive, master, positions, "a")
    true = _true_counts(out_a)
    for n, (word, fe) in enumerate(replies, 1):
        assert word & 0x6F == 0x27
        assert word & sm.SW_OP_12
        k = n * STEPS_PER_SYNC
        true_fe = positions[n - 1] - true[k]  # demand at SYNC n's end = that SYNC's target
        assert abs(fe - true_fe) <= 1, (n, fe, true_fe)
    assert max(abs(fe) for _, fe in replies) > 10  # the error is not trivially zero
    out_b, _ = _csp_run(start_drive, master, positions, "b")
    _assert_same_trace(out_a, out_b)
    for out in (out_a, out_b):
        again = tmp_path / f"replay-{out.name}"
        p = hil_cli("drive", str(CONFIG), "--replay", str(out), "--out", str(again))
        assert p.returncode == 0, p.stderr
        _assert_same_trace(out, again)


def _assert_same_trace(a: Path, b: Path) -> None:
    """Plant rows and the firmware record bit for bit (all but the record's wall time per
    step, ``step_ns``, which is the host's)."""
    assert (a / PLANT_ROWS).read_bytes() == (b / PLANT_ROWS).read_bytes()
    width = len(RECORD_COLUMNS)
    ra = np.fromfile(a / FIRMWARE_RECORD).reshape(-1, width)[:, :-1]
    rb = np.fromfile(b / FIRMWARE_RECORD).reshape(-1, width)[:, :-1]
    assert ra.shape == rb.shape
    assert ra.tobytes() == rb.tobytes()


def test_following_error_window_faults_with_emcy_8611(start_drive, master) -> None:
    network, make = master
    drive = start_drive("--sync-clock", "--fault", "stall@0.05")  # the rotor locks at 50 ms
    node = make()
    emcy: list[bytes] = []
    network.subscribe(0x80 + NODE, lambda _i, data, _t: emcy.append(bytes(data)))
    step = _setup(node, [0x60410010, 0x60F40020], mode=1)
    node.sdo[0x6065].raw = 3000  # increments (0.29 rad)
    node.sdo[0x6066].raw = 10  # ms
    node.sdo[0x607A].raw = 10 * COUNTS
    node.sdo[0x6040].raw = ENABLE | sm.CW_NEW_SET_POINT
    words = []
    for _ in range(300):
        word, fe = struct.unpack("<Hi", step.sync())
        words.append((word, fe))
        if word & 0x4F == 0x08:
            break
    assert words[-1][0] & 0x4F == 0x08, "no FAULT"
    over = next(i for i, (_, fe) in enumerate(words) if abs(fe) > 3000)
    faulted = next(i for i, (w, _) in enumerate(words) if w & 0x4F in (0x0F, 0x08))
    assert 9 <= faulted - over <= 11  # 10 ms over the window (one SYNC = 1 ms)
    assert any(w & sm.SW_OP_13 for w, _ in words[over:faulted])  # following error bit
    deadline = time.monotonic() + 5
    while not emcy and time.monotonic() < deadline:
        time.sleep(0.05)
    assert struct.unpack_from("<HB", emcy[0]) == (0x8611, 0x01)
    assert node.sdo[0x603F].raw == 0x8611
    drive.stop()


def test_master_heartbeat_lost_emcy_8130_and_the_configured_reaction(start_drive,
                                                                     master) -> None:
    network, make = master
    # the consumer runs on the wall clock in both modes; --sync-clock keeps the drive's
    # physics off the host's CPUs, so the check is not queued behind it on a loaded host
    drive = start_drive("--sync-clock")
    node = make()
    emcy: list[tuple[float, bytes]] = []
    network.subscribe(0x80 + NODE, lambda _i, data, _t: emcy.append((time.monotonic(),
                                                                      bytes(data))))
    node.sdo[0x6007].raw = 3  # abort connection option: quick stop
    node.sdo[0x605A].raw = 6  # ... and stay in QUICK STOP ACTIVE
    node.sdo[0x1016][1].raw = (0x7F << 16) | 100  # master node 127, 100 ms
    node.nmt.state = "OPERATIONAL"
    for cw in (0x06, 0x07, ENABLE):
        node.sdo[0x6040].raw = cw
    for _ in range(15):  # the master's heartbeat for 0.3 s
        network.send_message(0x700 + 0x7F, b"\x05")
        time.sleep(0.02)
    assert not emcy
    stopped = time.monotonic()
    deadline = stopped + 5
    while not emcy and time.monotonic() < deadline:
        time.sleep(0.005)
    assert emcy, "no EMCY after the heartbeat stopped"
    at, data = emcy[0]
    assert struct.unpack_from("<HB", data) == (0x8130, 0x11)
    # consumer time 100 ms + one 1 ms SYNC period; + 60 ms for the drive's 1 ms ticker and
    # the hub's hops on a host shared by other processes (measured up to ~30 ms under load)
    assert at - stopped <= 0.100 + 0.001 + 0.060
    assert node.sdo[0x6041].raw & 0x6F == 0x07  # QUICK STOP ACTIVE (6007 = 3)
    drive.stop()
    report = json.loads((drive.out / "canopen.json").read_text())
    assert report["emcy"][0]["code"] == 0x8130
