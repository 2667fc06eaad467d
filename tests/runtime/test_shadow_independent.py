"""The shadow's verdicts against something that shares none of its code: the gate commands
of a recorded lockstep bench run, decoded by cantools from the DBC, compared with the
vectors of an offline ``hil simulate`` (its ``trace.npz``) of a config and seed.

The firmware under test runs the shipped designed MPC with one weight changed (w3 10 %
high, 5.5e-6 instead of 5e-6), 20 ms of the paper cycle in lockstep, recorded.

- A shadow with the firmware's own config agrees at every step, and so do the recorded
  commands and ``hil simulate`` of that config: the two per-step verdicts are equal.
- A shadow with the shipped config flags the deviation first at the step where the
  recorded commands first differ from ``hil simulate`` of the shipped config (up to that
  step both runs saw the same measurements), which is also where the two offline runs first
  part; it names the vector the firmware sent and the one the shipped weights choose.
  The decisions a 10 % change of w3 alters here are near-ties (relative cost difference
  ~4e-7, below the default ``--tie-threshold`` 1e-6, which counts them as agreement), so
  the shadow runs with ``--tie-threshold 0``; with the default it counts exactly those as
  near-ties.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np
import pytest

from tests.shipped import config_text

ROOT = Path(__file__).resolve().parents[2]
HIL = [sys.executable, "-m", "hil.cli.main"]
DBC = ROOT / "dbc" / "hil_pmsm.dbc"
STEPS = 800  # 20 ms of 25 us periods
DELAY = 0  # the designed config's actuation_delay_steps: the vector acts in its own period


def _hil(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=300,
                          check=False)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("shadow_independent")
    text = config_text(ROOT / "bench_configs" / "paper_mpc_position_designed.toml")
    assert "duration = 0.35" in text
    assert text.count("\nw3 = 5e-6\n") == 1
    assert f"actuation_delay_steps = {DELAY} " in text
    text = text.replace("duration = 0.35", "duration = 0.02")
    shipped, deviant = tmp / "shipped.toml", tmp / "w3_off.toml"
    shipped.write_text(text, encoding="utf-8")
    deviant.write_text(text.replace("\nw3 = 5e-6\n", "\nw3 = 5.5e-6\n"), encoding="utf-8")
    log = tmp / "bench" / "bus.blf"  # next to the run's manifest.json (its E2E key)
    bench = _hil("bench", str(deviant), "--mode", "lockstep", "--log", str(log), "--out",
                 str(tmp / "bench"), "--no-progress", "--no-plots")
    assert bench.returncode == 0, bench.stderr
    out: dict[str, Any] = {"log": log, "shipped": shipped, "deviant": deviant, "tmp": tmp}
    for name, config in (("sim_shipped", shipped), ("sim_deviant", deviant)):
        proc = _hil("simulate", str(config), "--out", str(tmp / name), "--no-progress")
        assert proc.returncode == 0, proc.stderr
        with np.load(tmp / name / "trace.npz") as trace:
            out[name] = trace["vector"].astype(int)
    out["recorded"] = _recorded_vectors(log)
    return out


def _recorded_vectors(log: Path) -> np.ndarray[Any, Any]:
    """The vector of each GateCommand in the recording, decoded with cantools (the i-th
    command answers measurement i in lockstep: its MeasCounter says so)."""
    gate = cantools.database.load_file(str(DBC)).get_message_by_name("GateCommand")
    vectors: list[int] = []
    for msg in can.LogReader(str(log)):
        if msg.arbitration_id != gate.frame_id:
            continue
        sig = gate.decode(msg.data, decode_choices=False)
        assert sig["MeasCounter"] == len(vectors) % 256
        vectors.append(int(sig["S_a"]) << 2 | int(sig["S_b"]) << 1 | int(sig["S_c"]))
    return np.array(vectors)


def _shadow(runs: dict[str, Any], config: str, name: str, *extra: str,
            ) -> tuple[int, dict[str, Any]]:
    out = runs["tmp"] / name
    proc = _hil("shadow", str(runs[config]), str(runs["log"]), "--out", str(out), *extra)
    data: dict[str, Any] = json.loads((out / "shadow.json").read_text(encoding="utf-8"))
    return proc.returncode, data


def _first_difference(a: np.ndarray[Any, Any], b: np.ndarray[Any, Any]) -> int | None:
    differ = np.nonzero(a != b)[0]
    return int(differ[0]) if differ.size else None


@pytest.mark.timeout(600)
def test_same_config_shadow_and_offline_comparison_agree_at_every_step(
    runs: dict[str, Any],
) -> None:
    recorded, offline = runs["recorded"], runs["sim_deviant"]
    assert recorded.size == STEPS
    # the independent verdict: recorded commands against hil simulate, step by step
    offline_agrees = recorded[: STEPS - DELAY] == offline[DELAY:STEPS]
    code, shadow = _shadow(runs, "deviant", "same", "--tie-threshold", "0")
    assert code == 0
    assert shadow["frames_compared"] == STEPS
    shadow_agrees = np.ones(STEPS, dtype=bool)
    for run in shadow["disagreement_runs"]["listed"]:
        shadow_agrees[run["start_step"]: run["start_step"] + run["length"]] = False
    assert shadow["disagreement_runs"]["count"] == len(shadow["disagreement_runs"]["listed"])
    assert np.array_equal(shadow_agrees[: STEPS - DELAY], offline_agrees)
    assert offline_agrees.all()


@pytest.mark.timeout(600)
def test_a_changed_weight_is_flagged_at_the_first_step_it_decides_otherwise(
    runs: dict[str, Any],
) -> None:
    recorded, shipped, deviant = runs["recorded"], runs["sim_shipped"], runs["sim_deviant"]
    # where the firmware under test first decided otherwise, by two comparisons that share
    # no code with the shadow: the recording against the shipped config offline, and the
    # two configs offline against each other (same measurements up to that step)
    first = _first_difference(recorded[: STEPS - DELAY], shipped[DELAY:STEPS])
    assert first is not None
    assert first == _first_difference(shipped, deviant)
    code, shadow = _shadow(runs, "shipped", "model", "--tie-threshold", "0")
    assert code == 1  # below the default --min-agreement 1.0
    divergence = shadow["first_divergence"]
    assert divergence["step"] == first
    assert shadow["disagreement_runs"]["listed"][0]["start_step"] == first
    assert divergence["expected"] == recorded[first]  # what the firmware under test sent
    assert divergence["got"] == shipped[first + DELAY]  # what the shipped weights choose
    assert divergence["cost_got"] <= divergence["cost_expected"]
    # under the default tie threshold the same decisions count as near-ties, not agreement
    # by equality: the shadow still sees every one of them
    code_default, default = _shadow(runs, "shipped", "model_default")
    assert code_default == 0
    assert default["near_ties"] == shadow["mismatches"] > 0
    assert default["equal"] == shadow["equal"]
