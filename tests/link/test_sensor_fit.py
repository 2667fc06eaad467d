"""The config's sensor model and the DBC's Measurement must be the same model."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from hil.config import BenchConfig
from hil.errors import ConfigError
from hil.link.catalogue import check_sensors_fit
from hil.link.codec import Codec
from tests.shipped import config_text

ROOT = Path(__file__).resolve().parents[2]
HIL = [sys.executable, "-m", "hil.cli.main"]
SHIPPED = sorted((ROOT / "bench_configs").glob("*.toml"))


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_configs_fit_the_dbc(path: Path) -> None:
    check_sensors_fit(BenchConfig.from_toml(path), Codec())


def test_codec_takes_code_ranges_from_the_dbc() -> None:
    layout = Codec().sensor_layout
    assert (layout.adc_bits, layout.adc_lsb) == (12, 1 / 32)
    assert (layout.adc_code_min, layout.adc_code_max) == (-2048, 2047)
    assert layout.encoder_counts == 65536


def _misfit(tmp_path: Path, *sensors: str) -> Path:
    text = config_text(ROOT / "bench_configs" / "paper_foc.toml")
    for line in sensors:
        key = line.split(" = ", maxsplit=1)[0]
        text, n = re.subn(rf"^{key} = .*$", line, text, count=1, flags=re.MULTILINE)
        assert n == 1, key
    path = tmp_path / "misfit.toml"
    path.write_text(text, encoding="utf-8")
    return path


MISFITS = [
    ("adc_bits = 14", "adc_bits = 14, but the DBC hil_pmsm.dbc has Measurement.I_a/I_b as "
                      "12-bit codes"),
    ("adc_lsb = 0.01", "adc_lsb = 0.01 A, but the DBC hil_pmsm.dbc scales"),
    ("encoder_counts = 4096", "encoder_counts = 4096, but the DBC hil_pmsm.dbc has "
                              "Measurement.Encoder for 65536 counts"),
]


@pytest.mark.parametrize(("sensors", "needle"), MISFITS)
def test_a_sensor_model_the_dbc_cannot_carry_is_refused(sensors: str, needle: str,
                                                        tmp_path: Path) -> None:
    path = _misfit(tmp_path, sensors)
    with pytest.raises(ConfigError, match="does not fit the bus") as refused:
        check_sensors_fit(BenchConfig.from_toml(path), Codec())
    assert needle in str(refused.value)
    # each of the other two fits (the config is paper_foc's but for this one key)
    assert all(other not in str(refused.value) for _, other in MISFITS if other != needle)


def test_every_command_refuses_a_sensor_model_the_dbc_cannot_carry(tmp_path: Path) -> None:
    """Each command that opens the bus refuses, as its own process, before it runs; one
    config with all three misfits (each found alone above) serves the four commands, whose
    message must name every one (12 interpreter start-ups were 4)."""
    path = _misfit(tmp_path, *(sensors for sensors, _ in MISFITS))
    for sub in ("bench", "plant", "firmware", "check"):
        args = [sub, str(path)] + ([] if sub == "check" else ["--out", str(tmp_path / sub)])
        if sub in {"plant", "firmware"}:
            args += ["-i", "remote", "-c", "ws://127.0.0.1:1/"]
        proc = subprocess.run([*HIL, *args], capture_output=True, text=True, timeout=60,
                              check=False)
        assert proc.returncode == 2, (sub, proc.stderr)
        assert f"{path}: [sensors] does not fit the bus" in proc.stderr, sub
        for _, needle in MISFITS:
            assert needle in proc.stderr, (sub, needle)
        assert not (tmp_path / sub).exists() or not any((tmp_path / sub).iterdir()), sub
