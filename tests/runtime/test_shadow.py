"""`hil shadow`: a passive conformance node beside a firmware under test (live on the hub, and
over recordings), against an offline cross-evaluation of the two configs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can
import pytest

from firmware_model.signals import GateCommand, Measurement
from hil.config import BenchConfig
from hil.link.codec import Codec
from hil.report.outputs import trace_arrays
from hil.runtime.offline import simulate
from hil.runtime.shadow import Shadow
from tests.shipped import config_text

if TYPE_CHECKING:
    from hilcli import HilCli

HIL = [sys.executable, "-m", "hil.cli.main"]
CONFIGS = Path(__file__).resolve().parents[2] / "bench_configs"
ROOT_CONFIG = str(CONFIGS / "paper_mpc_position_designed.toml")


def _hil(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*HIL, *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def weight_off(src: Path, dst: Path) -> Path:
    """``src`` with one weight 10 % off (w3 = 5.5e-6 instead of 5e-6)."""
    text = config_text(src)
    assert text.count("\nw3 = 5e-6\n") == 1
    dst.write_text(text.replace("\nw3 = 5e-6\n", "\nw3 = 5.5e-6\n"), encoding="utf-8")
    return dst


def start_shadow(config: Path, channel: str, out: Path, *extra: str) -> subprocess.Popen[str]:
    """A `hil shadow` process on the hub, returned once it listens."""
    proc = subprocess.Popen(
        [*HIL, "shadow", str(config), "-i", "remote", "-c", channel, "--out", str(out), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stderr is not None
    line = proc.stderr.readline()
    assert "listening on remote" in line, line + proc.stderr.read()
    return proc


def offline_cross_evaluation(model: BenchConfig, under_test: BenchConfig) -> Shadow:
    """The model judging an offline run of ``under_test``: the same measurements and
    vectors, encoded with the codec but never on a bus."""
    result = simulate(under_test)
    trace = trace_arrays(under_test, result.plant, result.firmware)
    codec = Codec()
    shadow = Shadow(model, codec)
    lsb = under_test.firmware.sensors.adc_lsb
    delay = under_test.firmware.actuation_delay_steps
    n = len(trace["t"])
    for k in range(n - delay):
        meas = Measurement(
            k % 256,
            round(trace["i_a_meas"][k] / lsb),
            round(trace["i_b_meas"][k] / lsb),
            int(trace["encoder"][k]),
        )
        # the vector decided at step k is the one the plant applied over interval k + delay
        cmd = GateCommand(k % 256, int(trace["vector"][k + delay]))
        for fid, data in (codec.encode_measurement(meas), codec.encode_command(cmd)):
            shadow.handle(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    return shadow


def _json(path: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    return data


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_live_shadow_beside_a_firmware_with_one_weight_10_percent_off(
    fresh_hub: str, tmp_path: Path
) -> None:
    """Full paper cycle in lockstep on the hub: the firmware under test (`hil bench`'s
    firmware process) runs w3 10 % off. A shadow with the same config as it agrees 1.0; a
    shadow with the shipped config agrees below 1.0, within 0.1 % of the offline
    cross-evaluation of the two configs on the same measurements."""
    shipped = Path(ROOT_CONFIG)
    under_test = weight_off(shipped, tmp_path / "w3_off.toml")
    # a passive listener cannot learn a per-run key: the run's key is fixed and given
    key = ["--e2e-key", "4660"]
    same = start_shadow(under_test, fresh_hub, tmp_path / "same", *key)
    model = start_shadow(shipped, fresh_hub, tmp_path / "model", *key)
    bench = _hil(
        "bench",
        str(under_test),
        *key,
        "-i",
        "remote",
        "-c",
        fresh_hub,
        "--out",
        str(tmp_path / "bench"),
        "--no-progress",
        timeout=800,
    )
    assert bench.returncode == 0, bench.stderr
    out_same, err_same = same.communicate(timeout=300)
    _, err_model = model.communicate(timeout=300)
    steps = BenchConfig.from_toml(under_test).steps
    assert steps == 14000

    s_same = _json(tmp_path / "same" / "shadow.json")
    assert same.returncode == 0, err_same
    assert s_same["agreement"] == 1.0
    assert s_same["frames_compared"] == steps
    assert s_same["mismatches"] == 0
    assert s_same["first_divergence"] is None
    assert s_same["ended_by"] == "stop"
    assert "agreement 1.000000 over 14000 decisions" in out_same

    s_model = _json(tmp_path / "model" / "shadow.json")
    assert model.returncode == 1, err_model  # below the default --min-agreement 1.0
    assert s_model["frames_compared"] == steps
    assert 0.0 < s_model["agreement"] < 1.0
    first = s_model["first_divergence"]
    assert first["expected"] != first["got"]
    # the model's own choice is never costlier than the vector it was shown
    assert first["cost_got"] <= first["cost_expected"]
    assert s_model["disagreement_runs"]["count"] >= 1

    offline = offline_cross_evaluation(
        BenchConfig.from_toml(shipped), BenchConfig.from_toml(under_test)
    )
    assert offline.tally.compared == steps
    # lockstep reproduces the offline run bit for bit, so the two evaluations see the same
    # measurements and vectors; the issue allows 0.1 %
    assert abs(s_model["agreement"] - offline.tally.agreement) <= 1e-3
    assert s_model["mismatches"] == offline.tally.mismatches


def test_shadow_over_a_recording(
    recorded_lockstep: tuple[Path, Path], tmp_path: Path, hil_cli: HilCli
) -> None:
    config, log = recorded_lockstep
    proc = hil_cli("shadow", str(config), str(log), "--out", str(tmp_path / "same"))
    assert proc.returncode == 0, proc.stderr
    data = _json(tmp_path / "same" / "shadow.json")
    assert data["agreement"] == 1.0
    assert data["frames_compared"] == 800
    assert data["first_divergence"] is None
    assert data["ended_by"] == "stop"
    assert data["source"] == {"recording": str(log)}

    # a model whose w4 is 10 % off, judging the recorded firmware, with ties taken strictly
    other = tmp_path / "w4_off.toml"
    other.write_text(config.read_text(encoding="utf-8").replace("\nw4 = 3e-6\n", "\nw4 = 3.3e-6\n"))
    strict = hil_cli(
        "shadow",
        str(other),
        str(log),
        "--out",
        str(tmp_path / "strict"),
        "--tie-threshold",
        "0",
    )
    assert strict.returncode == 1
    s = _json(tmp_path / "strict" / "shadow.json")
    assert s["near_ties"] == 0
    assert s["mismatches"] > 0
    assert s["agreement"] == (800 - s["mismatches"]) / 800
    loose = hil_cli(
        "shadow",
        str(other),
        str(log),
        "--out",
        str(tmp_path / "loose"),
        "--tie-threshold",
        "1e-3",
    )
    assert loose.returncode in (0, 1), loose.stderr
    lo = _json(tmp_path / "loose" / "shadow.json")
    assert lo["mismatches"] < s["mismatches"]
    assert lo["near_ties"] == s["mismatches"] - lo["mismatches"]
    enough = hil_cli(
        "shadow",
        str(other),
        str(log),
        "--out",
        str(tmp_path / "enough"),
        "--tie-threshold",
        "0",
        "--min-agreement",
        f"{s['agreement']:.6f}",
    )
    assert enough.returncode == 0, enough.stderr


def test_shadow_refuses_what_it_cannot_judge(
    recorded_lockstep: tuple[Path, Path], tmp_path: Path, hil_cli: HilCli
) -> None:
    config, log = recorded_lockstep
    foc = hil_cli(
        "shadow", str(CONFIGS / "paper_foc.toml"), str(log), "--out", str(tmp_path))
    assert foc.returncode == 2
    assert "FCS-MPC" in foc.stderr
    bus = hil_cli("shadow", str(config), str(log), "--out", str(tmp_path), "-i", "virtual")
    assert bus.returncode == 2
    bad = hil_cli(
        "shadow", str(config), str(log), "--out", str(tmp_path), "--min-agreement", "2")
    assert bad.returncode == 2
    missing = hil_cli(
        "shadow", str(config), str(tmp_path / "nope.blf"), "--out", str(tmp_path))
    assert missing.returncode == 2
    assert "nope.blf" in missing.stderr


@pytest.mark.timeout(120)
def test_live_shadow_without_traffic_is_a_peer_failure(fresh_hub: str, tmp_path: Path) -> None:
    proc = _hil(
        "shadow",
        ROOT_CONFIG,
        "-i",
        "remote",
        "-c",
        fresh_hub,
        "--out",
        str(tmp_path),
        "--peer-timeout",
        "1",
    )
    assert proc.returncode == 3
    assert "no measurement within 1 s" in proc.stderr
    data = _json(tmp_path / "shadow.json")  # the outputs are kept on the failure path
    assert data["ended_by"] == "peer_lost"
    assert data["frames_compared"] == 0
