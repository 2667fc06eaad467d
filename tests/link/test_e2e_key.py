"""The per-run E2E key (hil.link.e2e): folded into every DataID, drawn per `hil bench` run.

A frame protected under one key is a CRC failure under any other (CRC linearity: the key
changes only the last DataID bytes fed), key 0 is the DBC exactly as its comments define
it (cantools' own AUTOSAR helpers agree byte for byte), a bad key is refused with exit 2,
and two lockstep runs of one config get two keys and the same trace bit for bit.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cantools.autosar.end_to_end import compute_profile2_crc, compute_profile5_crc
from hilcli import run_hil

from firmware_model.drive import DriveCommand, StateCommand, VelocityMove
from firmware_model.signals import GateCommand, Measurement, PwmCommand
from hil.link.codec import BENCH_CONTROL, MEASUREMENT, PWM_COMMAND, Codec
from hil.link.e2e import E2eProfile5, keyed_data_id
from hil.link.frames import BenchCommand, BenchControl, RunMode
from hil.link.receiver import FrameReceiver
from tests.shipped import config_text

ROOT = Path(__file__).resolve().parents[2]
HIL = [sys.executable, "-m", "hil.cli.main"]
KEYS = (0, 1, 0x00FF, 0x0100, 0xBEEF, 0xFFFF)


def _frames(codec: Codec) -> list[tuple[int, bytes]]:
    """One frame of every E2E-protected message (profile 5 and 2, motion frames too)."""
    return [
        codec.encode_measurement(Measurement(7, -32, 64, 1000)),
        codec.encode_command(GateCommand(7, 5, True)),
        codec.encode_command(PwmCommand(7, 100, 2000, 4095, True)),
        codec.encode_control(BenchControl(command=BenchCommand.START, mode=RunMode.LOCKSTEP,
                                          seed=3)),
        codec.motion.encode_state_command(StateCommand(command=DriveCommand.ENABLE)),
        *codec.motion.encode_move(VelocityMove(start_step=10, omega_target=50.0, alpha=100.0)),
    ]


@pytest.mark.parametrize("key", KEYS)
def test_key_0_is_the_dbc_as_written_and_any_key_matches_cantools(key: int) -> None:
    codec = Codec(e2e_key=key)
    fid, data = codec.encode_measurement(Measurement(0x5A, -2048, 2047, 0xBEEF))
    assert compute_profile5_crc(data, fid ^ key) == data[0] | data[1] << 8
    fid, data = codec.encode_command(PwmCommand(9, 1, 2, 3, True), counter=9)
    assert compute_profile2_crc(data, (fid + 9 + key) % 256) == data[0]
    if key == 0:  # the golden bytes of tests/link/test_codec_golden.py
        assert codec.encode_measurement(Measurement(0x5A, -2048, 2047, 0xBEEF))[1].hex() \
            == "8a0f5a00f87fefbe"


@pytest.mark.parametrize(("sent", "heard"), [(0, 0xBEEF), (0xBEEF, 0), (0x1234, 0x1235),
                                             (0x0001, 0x0101), (0xFFFF, 0x7FFF)])
def test_a_frame_protected_with_another_key_is_counted_corrupt(sent: int, heard: int) -> None:
    frames = _frames(Codec(e2e_key=sent))
    rx = FrameReceiver(Codec(e2e_key=heard))
    passed = [fid for fid, data in frames if rx.handle(fid, data, 0.0) is not None]
    stats = rx.stats
    # profile 2 DataIDs are one byte: keys alike in their low byte (0x0001 / 0x0101) share
    # them (the 2^-8 of hil.link.e2e); every profile 5 frame fails under any other key
    p2 = {Codec().frame_ids[PWM_COMMAND], *(Codec().frame_ids[n] for n in
                                            ("MoveStart", "MoveVelocity", "MovePosition"))}
    expected_pass = [fid for fid, _ in frames if fid in p2] if (sent ^ heard) & 0xFF == 0 \
        else []
    assert passed == expected_pass
    assert stats.crc_errors == len(frames) - len(expected_pass)
    assert stats.corrupt == stats.crc_errors
    # the same frames under the same key all pass
    same = FrameReceiver(Codec(e2e_key=heard))
    assert all(same.handle(fid, data, 0.0) is not None for fid, data in _frames(
        Codec(e2e_key=heard)))


def test_a_different_key_changes_every_crc_of_many_payloads() -> None:
    """CRC linearity, tried: over 2000 measurements and 50 key pairs no CRC survives."""
    rng = np.random.default_rng(28)
    meas_id = Codec().frame_ids[MEASUREMENT]
    for a, b in rng.integers(0, 65536, size=(50, 2)):
        if a == b:
            continue
        pa = E2eProfile5(keyed_data_id(meas_id, int(a)))
        pb = E2eProfile5(keyed_data_id(meas_id, int(b)))
        for _ in range(40):
            payload = bytes(rng.integers(0, 256, size=8, dtype=np.uint8))
            assert pa.crc(payload) != pb.crc(payload)
    codec = Codec(e2e_key=0xA5A5)
    assert codec.e2e[BENCH_CONTROL].data_id == codec.frame_ids[BENCH_CONTROL] ^ 0xA5A5


@pytest.mark.parametrize(("edit", "expected"), [
    ("e2e_key = 65536", "e2e_key"), ("e2e_key = -1", "e2e_key"),
    ('e2e_key = "random"', "per_run"), ("e2e_key = true", "e2e_key"),
    ("e2e_key = 1.5", "e2e_key")])
def test_bad_e2e_key_in_the_config_is_refused(edit: str, expected: str, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    text = config_text(ROOT / "bench_configs" / "paper_mpc_position_designed.toml")
    assert "\n[bus]" in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace("\n[bus]", f"\n[bus]\n{edit}", 1), encoding="utf-8")
    proc = run_hil(capsys, "simulate", str(path), "--out", str(tmp_path / "o"),
                   "--no-progress")
    assert proc.returncode == 2, proc.stderr
    assert expected in proc.stderr, proc.stderr
    assert "bus.e2e_key" in proc.stderr, proc.stderr
    assert not (tmp_path / "o" / "trace.npz").exists()


@pytest.mark.parametrize("value", ["65536", "-1", "abc", "0x10000", ""])
def test_bad_e2e_key_on_the_command_line_is_refused(value: str, tmp_path: Path) -> None:
    proc = subprocess.run(
        [*HIL, "bench", "bench_configs/paper_mpc_position_designed.toml", "--out",
         str(tmp_path / "o"), "--e2e-key", value], capture_output=True, text=True,
        timeout=120, check=False) if value == "65536" else None
    if proc is None:
        from hil.cli.main import main

        with pytest.raises(SystemExit) as exc:
            main(["bench", "bench_configs/paper_mpc_position_designed.toml", "--out",
                  str(tmp_path / "o"), "--e2e-key", value])
        assert exc.value.code == 2
    else:
        assert proc.returncode == 2, proc.stderr
        assert "--e2e-key" in proc.stderr, proc.stderr
        assert "65535" in proc.stderr, proc.stderr
    assert not (tmp_path / "o").exists()


def _bench(config: str, out: Path, *extra: str) -> dict[str, object]:
    proc = subprocess.run(
        [*HIL, "bench", config, "--mode", "lockstep", "--duration", "0.005", "--out",
         str(out), "--no-progress", "--no-plots", *extra],
        capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr
    manifest: dict[str, object] = json.loads((out / "manifest.json").read_text())
    return manifest


@pytest.mark.slow
def test_two_runs_of_one_config_get_two_keys_and_the_same_trace(tmp_path: Path) -> None:
    config = "bench_configs/paper_mpc_position_designed.toml"
    first = _bench(config, tmp_path / "a", "--log", str(tmp_path / "a" / "bus.asc"))
    second = _bench(config, tmp_path / "b")
    key_a, key_b = first["e2e_key"], second["e2e_key"]
    assert isinstance(key_a, int)
    assert isinstance(key_b, int)
    assert key_a != key_b  # drawn per run: equal with probability 2^-16
    # both nodes ran with the run's key: the effective config and the node's own view
    cfg = json.loads((tmp_path / "a" / "nodes" / "firmware_config.json").read_text())
    assert cfg["config"]["bus"]["e2e_key"] == key_a
    with np.load(tmp_path / "a" / "trace.npz") as a, np.load(tmp_path / "b" / "trace.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for name in a.files:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    ma = json.loads((tmp_path / "a" / "metrics.json").read_text())
    mb = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert ma["position_error_rms_rad"] == mb["position_error_rms_rad"]
    # the recording's frames carry key_a: another key reads nothing but CRC failures (exit
    # 2 naming the manifest), the manifest's own key (found next to it) reproduces it
    log = str(tmp_path / "a" / "bus.asc")
    wrong = subprocess.run([*HIL, "replay", config, log, "--e2e-key", str(key_b)],
                           capture_output=True, text=True, timeout=300, check=False)
    assert wrong.returncode == 2, wrong.stderr
    assert "wrong --e2e-key? the run's key is in its manifest.json" in wrong.stderr
    right = subprocess.run([*HIL, "replay", config, log], capture_output=True, text=True,
                           timeout=300, check=False)
    assert right.returncode == 0, right.stderr
    assert "exact" in right.stdout
    # the other readers of a recording say the same of a wrong key
    for tool in (["shadow", config, log, "--out", str(tmp_path / "s")],
                 ["report", log, "--out", str(tmp_path / "r")]):
        proc = subprocess.run([*HIL, *tool, "--e2e-key", str(key_b)], capture_output=True,
                              text=True, timeout=300, check=False)
        assert proc.returncode == 2, (tool[0], proc.stderr)
        assert "wrong --e2e-key?" in proc.stderr, (tool[0], proc.stderr)
