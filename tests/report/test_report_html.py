"""`hil report` as a person sees it: index.html opened in headless Chromium (Debian's chromium
and chromium-driver, driven by selenium), from run directories and a recording alone."""

from __future__ import annotations

import io
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

HIL = [sys.executable, "-m", "hil.cli.main"]
CONFIG = Path(__file__).resolve().parents[2] / "bench_configs" / "paper_mpc_position_designed.toml"
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--window-size=1200,1000",
)


def _hil(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*HIL, *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def _browser_paths() -> tuple[str, str]:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if chromium is None or driver is None:
        reason = "Debian's chromium and chromium-driver are not installed (scripts/setup.sh)"
        if os.environ.get("CI"):
            pytest.fail(reason + ": CI must run the browser test")
        pytest.skip(reason)
    return chromium, driver


def open_in_chromium(page: Path, profile: Path) -> dict[str, Any]:
    """What a person would see: a screenshot, every image's state, the console errors."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    chromium, driver_path = _browser_paths()
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in (*CHROMIUM_FLAGS, f"--user-data-dir={profile}"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(executable_path=driver_path), options=options)
    try:
        driver.get(page.as_uri())
        images = driver.execute_script(
            "return Array.from(document.images).map("
            "i => ({complete: i.complete, width: i.naturalWidth, height: i.naturalHeight}))"
        )
        title = driver.title
        png = driver.get_screenshot_as_png()
        console = [e for e in driver.get_log("browser") if e.get("level") == "SEVERE"]
    finally:
        driver.quit()
    return {"images": images, "title": title, "png": png, "console_errors": console}


def not_blank(png: bytes) -> float:
    """Share of screenshot pixels that are not (near) the background colour."""
    import matplotlib.image as mpimg

    pixels = np.asarray(mpimg.imread(io.BytesIO(png), format="png"))[..., :3]
    background = np.median(pixels.reshape(-1, 3), axis=0)
    differs = np.abs(pixels - background).max(axis=-1) > 0.1
    return float(differs.mean())


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """An offline run, a lockstep bench run and its recording (20 ms of the paper cycle)."""
    root = tmp_path_factory.mktemp("report_runs")
    sim = _hil("simulate", str(CONFIG), "--out", str(root / "sim"), "--duration", "0.02")
    assert sim.returncode == 0, sim.stderr
    log = root / "bench" / "bus.asc"  # next to the run's manifest.json (its E2E key)
    bench = _hil(
        "bench",
        str(CONFIG),
        "--out",
        str(root / "bench"),
        "--duration",
        "0.02",
        "--no-progress",
        "--log",
        str(log),
    )
    assert bench.returncode == 0, bench.stderr
    return {"sim": root / "sim", "bench": root / "bench", "recording": log}


@pytest.mark.timeout(600)
def test_report_renders_in_headless_chromium(runs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "report"
    proc = _hil(
        "report", str(runs["sim"]), str(runs["bench"]), str(runs["recording"]), "--out", str(out)
    )
    assert proc.returncode == 0, proc.stderr
    page = out / "index.html"
    text = page.read_text(encoding="utf-8")
    # self-contained: every image is a data URI, nothing is fetched from anywhere
    sources = re.findall(r"""src=['"]([^'"]*)['"]""", text)
    assert sources
    assert all(s.startswith("data:image/png;base64,") for s in sources)
    assert not re.search(r"""(href|src)=['"](https?:|//|file:)""", text)
    for section in ("Summary", "Tracking", "Timing", "Faults"):
        assert f">{section}</h2>" in text
    # three runs overlaid: each one's legend label is in the figures' source data, and each
    # has its row in the summary table
    for label in ("sim", "bench", "bus.asc"):
        assert f"<td>{label}</td>" in text

    seen = open_in_chromium(page, tmp_path / "profile")
    assert seen["title"].startswith("HIL bench report")
    assert len(seen["images"]) >= 6  # position, speed, currents, load, latency, f_sw
    for image in seen["images"]:
        assert image["complete"]
        assert image["width"] > 0
        assert image["height"] > 0
    assert seen["console_errors"] == []
    assert not_blank(seen["png"]) > 0.02  # text, tables and plots, not an empty page


def test_the_browser_checks_catch_a_broken_page(tmp_path: Path) -> None:
    """The same checks on a page with a broken image and a script error do fail."""
    page = tmp_path / "broken.html"
    page.write_text(
        "<!DOCTYPE html><html><head><title>broken</title>"
        "<link rel='icon' href='data:,'></head><body>"
        "<img src='data:image/png;base64,AAAA'>"
        "<script>console.error('broken on purpose')</script></body></html>",
        encoding="utf-8",
    )
    seen = open_in_chromium(page, tmp_path / "profile")
    assert [i["width"] for i in seen["images"]] == [0]
    assert any("broken on purpose" in e["message"] for e in seen["console_errors"])
    assert not_blank(seen["png"]) < 0.01


@pytest.mark.timeout(300)
def test_report_from_a_recording_alone(runs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "rec"
    proc = _hil("report", str(runs["recording"]), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    text = (out / "index.html").read_text(encoding="utf-8")
    # T_s read off the recording: 40 measurements per 1 ms telemetry group at 25 µs
    assert "T_s = 25.0 µs read off the telemetry spacing" in text
    # its summary row: 800 steps (20 ms), tracking errors from the 1 kHz frames
    row = re.search(r"<tr><td>bus\.asc</td>(.*?)</tr>", text)
    assert row is not None
    assert "<td>800</td>" in row.group(1)


def test_unreadable_inputs_exit_2(runs: dict[str, Path], tmp_path: Path) -> None:
    empty_dir = tmp_path / "empty"
    empty_dir.mkdir()
    garbage = tmp_path / "garbage.blf"
    garbage.write_bytes(b"\x00garbage" * 50)
    for bad in (tmp_path / "missing", empty_dir, garbage):
        proc = _hil("report", str(runs["sim"]), str(bad), "--out", str(tmp_path / "r"))
        assert proc.returncode == 2, (bad, proc.stderr)
        assert str(bad) in proc.stderr
        assert "Traceback" not in proc.stderr
    assert not (tmp_path / "r" / "index.html").exists()
