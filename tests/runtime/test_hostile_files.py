"""Hostile input files through the real ``hil`` command: refused with exit 2, at once.

Every TOML input (the config, the scenario file it names, a ``--faults`` file) is opened
only if it is a regular file and read with a cap (1 MiB; fault files 4 MiB): ``/dev/zero``
(endless), a FIFO with no writer (would block a plain open), a FIFO *with* a writer that
never stops, and a file one byte over its cap. Each must end in exit 2 with a message
naming the file, within seconds (the timeout of each call is the hang detector), never a
MemoryError or a hang; the ``--out`` folder is not created.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from typing import TYPE_CHECKING

import pytest

from hil.inputs import MAX_FAULT_FILE_BYTES, MAX_TOML_BYTES

if TYPE_CHECKING:
    from pathlib import Path

HIL = [sys.executable, "-m", "hil.cli.main"]
KINDS = ("dev_zero", "fifo", "fifo_writer", "oversize")


def _hostile(tmp: Path, kind: str, cap: int) -> tuple[Path, threading.Event]:
    """A hostile file of ``kind`` (``cap``: the size a file must stay under)."""
    done = threading.Event()
    if kind == "dev_zero":  # named like a TOML file, endless zeros behind it
        os.symlink("/dev/zero", tmp / "zero.toml")
        return tmp / "zero.toml", done
    path = tmp / f"{kind}.toml"
    if kind == "oversize":  # valid TOML but one byte too many: a comment
        path.write_bytes(b"# " + b"x" * (cap - 3) + b"\n" + b"#")
        assert path.stat().st_size == cap + 1
        return path, done
    os.mkfifo(path)
    if kind == "fifo_writer":  # a writer that keeps the pipe full until the test ends
        def feed() -> None:
            fd = os.open(path, os.O_WRONLY)
            try:
                while not done.is_set():
                    os.write(fd, b"# junk\n" * 512)
            except BrokenPipeError:
                pass
            finally:
                os.close(fd)

        threading.Thread(target=feed, daemon=True).start()
    return path, done


def _run(argv: list[str], done: threading.Event, tmp: Path) -> subprocess.CompletedProcess[str]:
    try:
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=120, check=False)
    finally:
        done.set()
        fifo = [p for p in tmp.iterdir() if p.name == "fifo_writer.toml"]
        if fifo:  # release a writer still blocked in open()
            try:
                os.close(os.open(fifo[0], os.O_RDONLY | os.O_NONBLOCK))
            except OSError:
                pass
    return proc


def _config(tmp: Path, scenario: Path | None = None) -> Path:
    from tests.runtime.conftest import CONFIG_DIR

    text = (CONFIG_DIR / "paper_mpc_position_designed.toml").read_text(encoding="utf-8")
    scen = (CONFIG_DIR / "scenarios" / "paper_cycle.toml") if scenario is None else scenario
    text = text.replace('scenario = "scenarios/paper_cycle.toml"', f'scenario = "{scen}"')
    path = tmp / "config.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _assert_refused(proc: subprocess.CompletedProcess[str], name: str, out: Path) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert name in proc.stderr, proc.stderr
    assert "MemoryError" not in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    assert not out.exists()


@pytest.mark.timeout(300)
@pytest.mark.parametrize("kind", KINDS)
def test_a_hostile_config_is_refused(tmp_path: Path, kind: str) -> None:
    path, done = _hostile(tmp_path, kind, MAX_TOML_BYTES)
    out = tmp_path / "out"
    proc = _run([*HIL, "simulate", str(path), "--out", str(out), "--no-progress"], done,
                tmp_path)
    _assert_refused(proc, path.name, out)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("kind", KINDS)
def test_a_hostile_scenario_file_is_refused(tmp_path: Path, kind: str) -> None:
    path, done = _hostile(tmp_path, kind, MAX_TOML_BYTES)
    config = _config(tmp_path, path)
    out = tmp_path / "out"
    proc = _run([*HIL, "simulate", str(config), "--out", str(out), "--no-progress"], done,
                tmp_path)
    _assert_refused(proc, path.name, out)
    assert "scenario" in proc.stderr


@pytest.mark.timeout(300)
@pytest.mark.parametrize("kind", KINDS)
def test_a_hostile_fault_file_is_refused(tmp_path: Path, kind: str) -> None:
    path, done = _hostile(tmp_path, kind, MAX_FAULT_FILE_BYTES)
    config = _config(tmp_path)
    out = tmp_path / "out"
    proc = _run([*HIL, "simulate", str(config), "--out", str(out), "--no-progress",
                 "--faults", str(path)], done, tmp_path)
    _assert_refused(proc, path.name, out)
    assert "fault file" in proc.stderr


@pytest.mark.timeout(120)
def test_a_config_at_its_cap_is_still_read(tmp_path: Path) -> None:
    """The cap refuses only what is over it: a config padded to exactly 1 MiB loads."""
    config = _config(tmp_path)
    text = config.read_bytes()
    pad = MAX_TOML_BYTES - len(text) - 3
    config.write_bytes(text + b"\n# " + b"x" * pad)
    assert config.stat().st_size == MAX_TOML_BYTES
    proc = subprocess.run([*HIL, "check", str(config)], capture_output=True, text=True,
                          timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
