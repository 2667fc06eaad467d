"""The pytest plugin as users meet it: options, markers, artefacts in JUnit XML, and what a
failing check says (shown through pytester, an inner pytest session)."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "bench_configs" / "paper_mpc_position_designed.toml"
SCENARIO = ROOT / "examples" / "scenarios" / "short_move.toml"

USER_TESTS = f'''
import pytest

CONFIG = r"{CONFIG}"
SCENARIO = r"{SCENARIO}"


def test_too_strict_window(hil_bench):
    run = hil_bench.run(CONFIG, scenario=SCENARIO, duration=0.012)
    # 1e-5 rad (a tenth of an encoder count) cannot hold during the acceleration
    run.stays_within("position_error", tol=1e-5, start=0.003)


def test_passes(hil_bench):
    run = hil_bench.run(CONFIG, scenario=SCENARIO, duration=0.012)
    run.stays_within("position_error", tol=3e-3)
    assert run.mode == "offline"
    assert run.trace["theta"].size == run.metrics["steps"] == 480


@pytest.mark.hil_modes("lockstep", "realtime")
def test_only_on_a_bus(hil_bench):
    raise AssertionError("must not run offline")
'''


@pytest.mark.not_real_time  # an offline session; the realtime-only test is skipped
def test_a_failing_check_says_expected_measured_when_and_where(
        pytester: pytest.Pytester, tmp_path: Path) -> None:
    pytester.makepyfile(test_user=USER_TESTS)
    art = tmp_path / "art"
    junit = tmp_path / "junit.xml"
    result = pytester.runpytest("--hil-mode", "offline", "--hil-artifacts", str(art),
                                f"--junitxml={junit}", "--hil-no-plots", "-rs", "-p",
                                "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=1, skipped=1)
    out = result.stdout.str()
    print(out)
    result.stdout.fnmatch_lines([
        "*HilAssertionError: stays_within(position_error) failed (offline, *short_move)*",
        "*expected: |position_error| <= 1e-05 rad for 0.0030 s <= t <= *",
        "*measured: position_error = * rad at t = * s (worst); * of * steps outside*",
        "*when:     first outside at t = 0.00* s*",
        f"*artefacts: {art}*test_too_strict_window*short_move*",
    ])
    assert "declared for --hil-mode lockstep, realtime; this session is offline" in out
    # every run's artefacts are linked from the JUnit XML of its test
    cases = {c.get("name"): c for c in ET.parse(junit).getroot().iter("testcase")}
    props = {p.get("name"): p.get("value")
             for p in cases["test_too_strict_window"].iter("property")}
    folder = Path(props["hil_artifacts_paper_mpc_position_designed-short_move"])
    assert folder.is_dir()
    assert folder.is_relative_to(art)
    for name in ("metrics.json", "trace.npz", "drive.json"):
        assert Path(props[f"hil_paper_mpc_position_designed-short_move_{name}"]).is_file()


def test_unknown_mode_in_a_marker_is_a_usage_error(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_bad='''
import pytest

@pytest.mark.hil_modes("ofline")
def test_x():
    pass
''')
    result = pytester.runpytest("-p", "no:cacheprovider")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    assert re.search(r"hil_modes: unknown mode\(s\) \['ofline'\]", result.stderr.str())
