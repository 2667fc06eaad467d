"""Bad input through the real `hil` command: exit 2, one line naming the file and key,
no traceback, nothing run (each case answers within seconds: nothing is allocated for a
duration before it is validated).

A few cases (:data:`IN_A_PROCESS`: one of each kind of input and of each subcommand) run as
their own ``hil`` process, for the exit status and stderr a shell sees; the rest run the same
command line in this process (:func:`hilcli.run_hil`, what ``hil_cli`` does): an interpreter
start-up per case would cost ~80 s of CPU for the same check of the same code."""

from __future__ import annotations

import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from hilcli import run_hil

from tests.shipped import config_text

ROOT = Path(__file__).resolve().parents[2]
BASE = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"
HIL = [sys.executable, "-m", "hil.cli.main"]
IN_A_PROCESS = frozenset({
    "non_utf8", "toml_syntax", "duration_1e9", "cli_duration_inf", "r_s_negative",
    "scenario_missing", "config_too_big", "bench_time_scale_inf", "plant_peer_timeout_inf",
    "firmware_timeout_negative", "cli_scenario_bad_key"})
"""Cases run as a ``hil`` process of their own: the file's encoding and syntax, a range, a
command-line value, a scenario file, a size limit, and each subcommand (simulate, bench,
plant, firmware)."""


def _edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


# (id, TOML edit (old, new) or raw bytes or None, command line after CONFIG, expected text)
EDITS: list[tuple[str, tuple[str, str] | bytes | None, list[str], str]] = [
    ("non_utf8", b"[motor]\nr_s = 0.12 # \xff\xfe caf\xe9\n", [], "not UTF-8"),
    ("binary", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", [], "not UTF-8"),
    ("nul_bytes", b"[motor]\x00\nr_s = 1\n", [], "NUL"),
    ("toml_syntax", ("[motor]", "[motor"), [], "not valid TOML"),
    ("duration_1e9", ("duration = 0.35", "duration = 1e9"), [], "scenario.duration"),
    ("duration_zero", ("duration = 0.35", "duration = 0.0"), [], "scenario.duration"),
    ("duration_string", ("duration = 0.35", 'duration = "10"'), [], "scenario.duration"),
    ("cli_duration_inf", None, ["--duration", "inf"], "--duration"),
    ("cli_duration_tiny", None, ["--duration", "1e-9"], "--duration"),
    ("cli_duration_nan", None, ["--duration", "nan"], "--duration"),
    ("cli_duration_negative", None, ["--duration", "-1"], "--duration"),
    ("cli_duration_huge", None, ["--duration", "1e7"], "limit"),
    ("cli_seed_negative", None, ["--seed", "-1"], "--seed"),
    ("cli_seed_huge", None, ["--seed", str(2**40)], "--seed"),
    ("nan_load_torque", ("load_steps = [[0.15, 0.4], [0.30, 0.2]]",
                         "load_steps = [[0.15, nan], [0.30, 0.2]]"), [], "load_steps[0][1]"),
    ("inf_load_time", ("load_steps = [[0.15, 0.4], [0.30, 0.2]]",
                       "load_steps = [[inf, 0.4]]"), [], "load_steps[0][0]"),
    ("nan_initial_load", ("t_load_initial = 0.0", "t_load_initial = nan"), [],
     "scenario.t_load_initial"),
    ("j_rotor_tiny", ("j_rotor = 5.88e-4", "j_rotor = 1e-300"), [], "motor.j_rotor"),
    ("u_dc_huge", ("u_dc = 48.0", "u_dc = 1e300"), [], "inverter.u_dc"),
    ("r_s_negative", ("r_s = 0.12", "r_s = -0.12"), [], "motor.r_s"),
    ("l_d_zero", ("l_d = 0.33e-3", "l_d = 0.0"), [], "motor.l_d"),
    ("poles_zero", ("p = 5", "p = 0"), [], "motor.p"),
    ("poles_float", ("p = 5", "p = 5.5"), [], "motor.p"),
    ("adc_bits_40", ("adc_bits = 12", "adc_bits = 40"), [], "sensors.adc_bits"),
    ("t_s_string", ("t_s = 25e-6", 't_s = "fast"'), [], "controller.t_s"),
    ("i_max_inf", ("i_max = 40.0", "i_max = inf"), [], "controller.i_max"),
    ("unknown_key", ("r_s = 0.12", "r_s = 0.12\nresistance = 3"), [], "motor.resistance"),
    ("unknown_controller", ('kind = "mpc_position"', 'kind = "pid"'), [], "controller.kind"),
    ("seed_negative_toml", ("seed = 1", "seed = -5"), [], "scenario.seed"),
    ("alpha_zero", ("alpha = 4500.0", "alpha = 0.0"), [], "alpha"),
    ("omega_n_nan", ("omega_n = 350.0", "omega_n = nan"), [], "controller.mpc.omega_n"),
    ("ekf_tiny", ("[controller.mpc]", "[controller.ekf]\nq_i = 1e-300\n\n[controller.mpc]"), [],
     "controller.ekf.q_i"),
    # load ramps and tables of the scenario (issue 13)
    *[(f"load_{case}", ("load_steps = [[0.15, 0.4], [0.30, 0.2]]", text), [], key)
      for case, text, key in (
          ("ramp_short", "load_ramps = [[0.1, 0.2]]", "scenario.load_ramps[0]"),
          ("ramp_backwards", "load_ramps = [[0.2, 0.1, 0.4]]", "scenario.load_ramps"),
          ("ramp_torque_nan", "load_ramps = [[0.1, 0.2, nan]]", "scenario.load_ramps[0][2]"),
          ("ramps_overlap", "load_ramps = [[0.1, 0.3, 0.4], [0.2, 0.4, 0.0]]",
           "scenario.load_ramps"),
          ("step_inside_ramp", "load_steps = [[0.15, 0.4]]\nload_ramps = [[0.1, 0.2, 0.0]]",
           "scenario.load_ramps"),
          ("table_not_increasing", "load_table = [[0.2, 0.1], [0.1, 0.2]]",
           "scenario.load_table"),
          ("table_and_steps", "load_steps = [[0.15, 0.4]]\nload_table = [[0.1, 0.2]]",
           "scenario.load_table"),
          ("table_string", 'load_table = "ramp"', "scenario.load_table"),
      )],
    # the DC-link model (issue 13): every key, and the thresholds' order against the supply
    *[(f"dc_link_{case}", ("[controller]\n", f"[dc_link]\n{body}\n\n[controller]\n"), [], key)
      for case, body, key in (
          ("capacitance_missing", "r_source = 0.05", "dc_link.capacitance"),
          ("capacitance_negative", "capacitance = -1e-3\nr_source = 0.05",
           "dc_link.capacitance"),
          ("r_source_nan", "capacitance = 1e-3\nr_source = nan", "dc_link.r_source"),
          ("rectifier_string", 'capacitance = 1e-3\nr_source = 0.05\nrectifier = "yes"',
           "dc_link.rectifier"),
          ("u_trip_below_supply", "capacitance = 1e-3\nr_source = 0.05\nu_trip = 40.0",
           "dc_link.u_trip"),
          ("chopper_without_resistor",
           "capacitance = 1e-3\nr_source = 0.05\nu_chopper = 60.0", "dc_link.r_chopper"),
          ("resistor_without_chopper",
           "capacitance = 1e-3\nr_source = 0.05\nr_chopper = 2.0", "dc_link.r_chopper"),
          ("chopper_above_trip", "capacitance = 1e-3\nr_source = 0.05\nu_trip = 55.0\n"
           "u_chopper = 60.0\nr_chopper = 2.0", "dc_link.u_chopper"),
          ("unknown_key", "capacitance = 1e-3\nr_source = 0.05\nvoltage = 3",
           "dc_link.voltage"),
      )],
    # issue 14's keys: moves, drive commands, the quick stop
    ("move_kind", ("[[scenario.moves]]\n", '[[scenario.moves]]\nkind = "jerk"\n'), [],
     "scenario.moves[0].kind"),
    ("position_target_nan", ("[[scenario.moves]]\nstart = 0.005\nomega_target = 200.0\n",
                             '[[scenario.moves]]\nkind = "position"\nstart = 0.005\n'
                             "theta_target = nan\nomega_max = 50.0\n"), [],
     "scenario.moves[0].theta_target"),
    ("position_omega_max_zero", ("[[scenario.moves]]\nstart = 0.005\nomega_target = 200.0\n",
                                 '[[scenario.moves]]\nkind = "position"\nstart = 0.005\n'
                                 "theta_target = 1.0\nomega_max = 0.0\n"), [],
     "scenario.moves[0].omega_max"),
    ("position_omega_max_beyond_dbc", ("[[scenario.moves]]\nstart = 0.005\nomega_target = 200.0\n",
                                       '[[scenario.moves]]\nkind = "position"\nstart = 0.005\n'
                                       "theta_target = 1.0\nomega_max = 5000.0\n"), [],
     "moves[0]: omega_max"),
    ("command_unknown", ("[[scenario.moves]]\n", '[[scenario.commands]]\nat = 0.0\n'
                         'command = "engage"\n\n[[scenario.moves]]\n'), [],
     "scenario.commands[0].command"),
    ("command_at_negative", ("[[scenario.moves]]\n", '[[scenario.commands]]\nat = -1.0\n'
                             'command = "enable"\n\n[[scenario.moves]]\n'), [],
     "scenario.commands[0].at"),
    ("command_unknown_key", ("[[scenario.moves]]\n", '[[scenario.commands]]\nat = 0.0\n'
                             'command = "enable"\nwhen = 1\n\n[[scenario.moves]]\n'), [],
     "scenario.commands[0].when"),
    ("quick_stop_alpha_zero", ("i_max = 40.0", "i_max = 40.0\nquick_stop_alpha = 0.0"), [],
     "controller.quick_stop_alpha"),
]

# a config naming a scenario file (scenario = "NAME.toml"): (id, the file's text or None for a
# missing file, expected text: the scenario file and the key)
SCENARIO_FILES: list[tuple[str, str | bytes | None, str]] = [
    ("scenario_missing", None, "scenario_missing.toml: cannot read scenario file"),
    ("scenario_not_utf8", b"duration = 0.01 # \xff\n", "is not UTF-8"),
    ("scenario_syntax", "duration = \n", "not valid TOML"),
    ("scenario_unknown_key", "duration = 0.01\nspeed = 3\n", "scenario_unknown_key.toml: "
     "unknown key(s): speed"),
    ("scenario_duration_inf", "duration = inf\n", "scenario_duration_inf.toml: duration"),
    ("scenario_position_alpha", 'duration = 0.01\n[[moves]]\nkind = "position"\nstart = 0.0\n'
     "theta_target = 1.0\nomega_max = 10.0\nalpha = -5.0\n",
     "scenario_position_alpha.toml: moves[0].alpha"),
    ("scenario_command_order", 'duration = 0.01\n[[commands]]\nat = 0.005\ncommand = "enable"'
     '\n[[commands]]\nat = 0.001\ncommand = "disable"\n',
     "scenario_command_order.toml: commands"),
    ("scenario_fault_kind", 'duration = 0.01\n[[faults]]\nkind = "gremlin"\nstart_s = 0.0\n',
     "scenario_fault_kind.toml: faults"),
]


def _config_text() -> str:
    return config_text(BASE)  # the scenario file pasted in: the same run, editable as text


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=120,
                          check=False, cwd=cwd)


def _check(case: str, proc: subprocess.CompletedProcess[str], expected: str) -> None:
    err = proc.stderr
    assert proc.returncode == 2, (case, proc.returncode, err)
    assert "Traceback" not in err, (case, err)
    lines = [line for line in err.strip().splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith(("error:", "hil ")) or ": error:" in line]
    assert errors, (case, err)
    assert expected in err, (case, expected, err)


@pytest.mark.not_real_time  # its one --mode realtime case is refused before any run
@pytest.mark.timeout(900)
def test_bad_config_and_options_exit_2_with_one_line(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]
                                                     ) -> None:
    text = _config_text()
    jobs: list[tuple[str, list[str], str, bool]] = []
    for case, edit, extra, expected in EDITS:
        path = tmp_path / f"{case}.toml"
        if isinstance(edit, bytes):
            path.write_bytes(edit)
        elif edit is None:
            path.write_text(text, encoding="utf-8")
        else:
            path.write_text(_edit(text, *edit), encoding="utf-8")
        jobs.append((case, ["simulate", str(path), "--out", str(tmp_path / f"out_{case}"),
                            "--no-progress", *extra], expected, True))
    shipped = BASE.read_text(encoding="utf-8")
    ref = 'scenario = "scenarios/paper_cycle.toml"'
    assert ref in shipped
    for case, scenario, expected in SCENARIO_FILES:
        if isinstance(scenario, bytes):
            (tmp_path / f"{case}.toml").write_bytes(scenario)
        elif scenario is not None:
            (tmp_path / f"{case}.toml").write_text(scenario, encoding="utf-8")
        config = tmp_path / f"cfg_{case}.toml"
        config.write_text(shipped.replace(ref, f'scenario = "{case}.toml"'), encoding="utf-8")
        jobs.append((case, ["simulate", str(config), "--out", str(tmp_path / f"out_{case}"),
                            "--no-progress"], expected, True))
    good = tmp_path / "good.toml"
    good.write_text(text, encoding="utf-8")
    a_file = tmp_path / "a_file"
    a_file.write_text("x", encoding="utf-8")
    big = tmp_path / "big.toml"
    big.write_text(text + "# " + "x" * (2 << 20) + "\n", encoding="utf-8")
    jobs += [
        ("missing_config", ["simulate", str(tmp_path / "nope.toml"), "--out",
                            str(tmp_path / "o1")], "nope.toml", True),
        ("config_is_dir", ["simulate", str(tmp_path), "--out", str(tmp_path / "o2")],
         str(tmp_path), True),
        ("config_too_big", ["simulate", str(big), "--out", str(tmp_path / "o3")],
         "larger than", True),
        ("out_is_file", ["simulate", str(good), "--out", str(a_file)], "not a directory", True),
        ("out_below_file", ["simulate", str(good), "--out", str(a_file / "sub")], "--out", True),
        ("bench_time_scale_inf", ["bench", str(good), "--out", str(tmp_path / "o4"),
                                  "--mode", "realtime", "--time-scale", "inf"], "--time-scale",
         True),
        ("bench_time_scale_zero", ["bench", str(good), "--out", str(tmp_path / "o5"),
                                   "--time-scale", "0"], "--time-scale", True),
        ("bench_log_below_a_file", ["bench", str(good), "--out", str(tmp_path / "o6"),
                                    "--log", str(a_file / "bus.asc")], "--log", True),
        ("bench_node_id", ["bench", str(good), "--out", str(tmp_path / "o7"),
                           "--node-id", "99"], "--node-id", True),
        ("plant_peer_timeout_inf", ["plant", str(good), "--out", str(tmp_path / "o8"),
                                    "--peer-timeout", "inf"], "--peer-timeout", False),
        ("firmware_timeout_negative", ["firmware", str(good), "--out", str(tmp_path / "o9"),
                                       "--measurement-timeout", "-1"], "--measurement-timeout",
         False),
        ("cli_scenario_missing", ["simulate", str(good), "--out", str(tmp_path / "o10"),
                                  "--scenario", str(tmp_path / "none.toml")], "--scenario",
         True),
        ("cli_scenario_bad_key", ["bench", str(good), "--out", str(tmp_path / "o11"),
                                  "--scenario", str(tmp_path / "scenario_unknown_key.toml")],
         "scenario_unknown_key.toml: unknown key(s): speed", True),
    ]
    assert len(jobs) >= 30

    def one(job: tuple[str, list[str], str, bool]) -> tuple[str, subprocess.CompletedProcess[
            str], str, bool]:
        case, args, expected, single = job
        return case, _run(args, tmp_path), expected, single

    assert IN_A_PROCESS <= {job[0] for job in jobs}
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(one, [job for job in jobs if job[0] in IN_A_PROCESS]))
    for case, args, expected, single in jobs:
        if case not in IN_A_PROCESS:
            results.append((case, run_hil(capsys, *args), expected, single))
    for case, proc, expected, single in results:
        _check(case, proc, expected)
        if single:  # our own messages are one line; argparse adds its usage line
            lines = [line for line in proc.stderr.strip().splitlines() if line.strip()]
            assert len(lines) == 1, (case, proc.stderr)
        # nothing ran: no outputs written
        assert not list(tmp_path.glob(f"out_{case}/*.npz")), case
