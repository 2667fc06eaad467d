"""Golden fingerprints of every shipped config: what a change of any result looks like in review.

For each ``bench_configs/*.toml`` it runs the real ``hil`` command for :data:`DURATION_S`
simulated seconds, offline (``hil simulate``) and in lockstep over the embedded hub
(``hil bench --mode lockstep``), and writes ``tests/golden/<config>.json``: per mode, the
SHA-256 of every array of ``trace.npz`` and ``samples.npz`` (dtype, shape and bytes) and
the metrics of ``metrics.json`` to 6 significant digits (the wall-clock ones left out),
plus the numpy version that made them. ``tests/test_golden.py`` runs the same and
compares. Lockstep is bit-identical to offline, so both modes hold the same fingerprint.
Compiled (numba) and plain Python are bit-identical too; a different numpy build may move
bits, so under another numpy version the metrics to 6 digits decide and changed hashes
are only reported.

Regenerate on purpose only, after a change that alters results, and say why in the commit
message with the measured accuracy::

    .venv/bin/python scripts/golden.py                          # every config, both modes
    .venv/bin/python scripts/golden.py paper_foc small_24v_4pp  # some configs
    .venv/bin/python scripts/golden.py --check                  # compare only (exit 1: differs)
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "bench_configs"
GOLDEN = ROOT / "tests" / "golden"
DURATION_S = 0.02
"""Simulated seconds per fingerprint (the ramp's start, a few hundred control periods)."""
MODES = ("offline", "lockstep")
ARRAY_FILES = ("trace.npz", "samples.npz")
WALL_CLOCK_METRICS = frozenset({"loop_wall_s", "firmware_step_median_us", "bus"})
"""Metrics that measure the machine, not the result (``bus`` counts wall-clock heartbeats)."""
HIL = [sys.executable, "-m", "hil.cli.main"]


def shipped_configs() -> list[Path]:
    """Every shipped bench config."""
    return sorted(CONFIGS.glob("*.toml"))


def array_hash(array: np.ndarray[Any, Any]) -> str:
    """SHA-256 of an array's dtype, shape and bytes (C order)."""
    digest = hashlib.sha256(f"{array.dtype.str} {array.shape}\n".encode())
    digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


def six_digits(value: Any) -> Any:
    """A metric to 6 significant digits (floats as text: ``repr`` rounding stays out)."""
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, dict):
        return {k: six_digits(v) for k, v in value.items()}
    if isinstance(value, list):
        return [six_digits(v) for v in value]
    return value


def fingerprint(out: Path) -> dict[str, Any]:
    """The fingerprint of one run's output folder."""
    arrays: dict[str, str] = {}
    for name in ARRAY_FILES:
        with np.load(out / name) as data:
            for key in data.files:
                arrays[f"{name.removesuffix('.npz')}/{key}"] = array_hash(data[key])
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    return {"arrays": arrays,
            "metrics": {k: six_digits(v) for k, v in sorted(metrics.items())
                        if k not in WALL_CLOCK_METRICS}}


def run(config: Path, mode: str, out: Path) -> dict[str, Any]:
    """Run ``config`` in ``mode`` for :data:`DURATION_S` through the real ``hil`` command;
    its fingerprint."""
    if mode == "offline":
        cmd = [*HIL, "simulate", str(config), "--out", str(out), "--no-progress"]
    else:
        cmd = [*HIL, "bench", str(config), "--mode", mode, "--out", str(out), "--no-progress",
               "--no-plots"]
    cmd += ["--duration", str(DURATION_S)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    if not (out / "metrics.json").exists():
        raise RuntimeError(f"{' '.join(cmd)} wrote no metrics (exit {proc.returncode}):\n"
                           f"{proc.stderr}")
    return fingerprint(out)


def golden_path(config: Path) -> Path:
    """Where ``config``'s golden fingerprint lives."""
    return GOLDEN / f"{config.stem}.json"


def differences(expected: dict[str, Any], actual: dict[str, Any]) -> list[str]:
    """What differs between two fingerprints of one mode, metrics first (they decide when
    only bits moved), then the arrays whose bytes changed."""
    out = [f"metric {k}: golden {expected['metrics'].get(k)!r}, now {actual['metrics'].get(k)!r}"
           for k in sorted(set(expected["metrics"]) | set(actual["metrics"]))
           if expected["metrics"].get(k) != actual["metrics"].get(k)]
    out += [f"array {k} changed" for k in sorted(set(expected["arrays"]) | set(actual["arrays"]))
            if expected["arrays"].get(k) != actual["arrays"].get(k)]
    return out


def main(argv: list[str] | None = None) -> int:
    """Regenerate (or ``--check``) the golden fingerprints."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("configs", nargs="*", metavar="NAME",
                        help="config stems (default: every bench_configs/*.toml)")
    parser.add_argument("--check", action="store_true",
                        help="compare with tests/golden/ instead of writing")
    args = parser.parse_args(argv)
    known = {p.stem: p for p in shipped_configs()}
    unknown = [n for n in args.configs if n not in known]
    if unknown:
        parser.error(f"not a shipped config: {', '.join(unknown)} (known: {', '.join(known)})")
    chosen = [known[n] for n in args.configs] if args.configs else list(known.values())
    status = 0
    with tempfile.TemporaryDirectory(prefix="hil-golden-") as tmp:
        for config in chosen:
            prints = {mode: run(config, mode, Path(tmp) / f"{config.stem}-{mode}")
                      for mode in MODES}
            path = golden_path(config)
            if args.check:
                stored = json.loads(path.read_text(encoding="utf-8"))
                diff = [f"{m}: {d}" for m in MODES for d in differences(stored[m], prints[m])]
                print(f"{config.stem}: {'same' if not diff else 'DIFFERS'}")
                for line in diff:
                    print(f"  {line}")
                status |= bool(diff)
                continue
            GOLDEN.mkdir(parents=True, exist_ok=True)
            doc = {"config": f"bench_configs/{config.name}", "duration_s": DURATION_S,
                   "numpy": np.__version__,
                   "regenerate": "python scripts/golden.py " + config.stem, **prints}
            path.write_text(json.dumps(doc, indent=1, sort_keys=False) + "\n", encoding="utf-8")
            same = prints["offline"] == prints["lockstep"]
            print(f"{path.relative_to(ROOT)}: written (lockstep "
                  f"{'bit-identical to' if same else 'DIFFERS from'} offline)")
    return status


if __name__ == "__main__":
    sys.exit(main())
