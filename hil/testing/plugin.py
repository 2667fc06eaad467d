"""The pytest plugin (entry point ``pytest11``: ``hil = "hil.testing.plugin"``).

Options::

    --hil-mode offline|lockstep|realtime   where runs go (default offline)
    --hil-interface / --hil-channel / --hil-bitrate / --hil-fd / --hil-data-bitrate /
    --hil-node-id                          the python-can bus of lockstep / real-time runs
                                           (default: the config's [bus], "auto" = vcan0 or
                                           a fresh embedded hub on a free port)
    --hil-arm                              allow energising a physical bus
    --hil-artifacts DIR                    per-test artefacts under DIR/<test>/<run>/
                                           (default: each test's tmp_path)
    --hil-no-plots, --hil-no-record        skip the run.png figure / the bus recording

Fixtures: ``hil_drive`` (``hil_drive(CONFIG, node_id=5, sync_clock=True)`` starts
``hil drive``, a virtual CiA 402 drive on CANopen, on the session's bus or a fresh
embedded hub; stopped when the test ends), ``hil_bench`` (a
:class:`~hil.testing.runner.HilBench`; ``hil_bench.run(CONFIG, scenario=...,
duration=...)`` starts a fresh bench and returns a :class:`~hil.testing.result.BenchRun`),
``hil_bench_factory`` (more than one bench in a test: ``hil_bench_factory("name")``),
``hil_bench_module`` (runs shared by a module's tests) with ``hil_record(run)`` (link a
shared run to a test's report), ``hil_options``, ``hil_mode``.

Marker: ``@pytest.mark.hil_modes("offline", "lockstep")`` runs a test only in those modes
(skipped, with the reason, in the others).

Every artefact of a run is recorded with ``record_property`` (``hil_artifacts_<run>`` and
one ``hil_<run>_<file>`` per file), so JUnit XML (``--junitxml``) links them.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from hil.testing.runner import HilBench, HilMode, HilOptions

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    from hil.testing.drive import DriveFactory
    from hil.testing.result import BenchRun


def pytest_addoption(parser: pytest.Parser) -> None:
    """The ``--hil-*`` options."""
    group = parser.getgroup("hil", "PMSM HIL bench")
    group.addoption("--hil-mode", choices=[m.value for m in HilMode], default="offline",
                    help="where bench runs go: offline (no bus), lockstep or realtime "
                         "(plant + firmware processes on a bus); default offline")
    group.addoption("--hil-interface", default=None,
                    help="python-can interface of bus runs (default: the config's [bus])")
    group.addoption("--hil-channel", default=None, help="python-can channel of bus runs")
    group.addoption("--hil-bitrate", type=int, default=None, help="bit rate, bit/s")
    group.addoption("--hil-fd", action="store_true", default=False, help="CAN FD frames")
    group.addoption("--hil-data-bitrate", type=int, default=None,
                    help="CAN FD data bit rate, bit/s")
    group.addoption("--hil-node-id", type=int, default=None, help="axis node id 0..63")
    group.addoption("--hil-arm", action="store_true", default=False,
                    help="allow sending on a physical (non-virtual) bus")
    group.addoption("--hil-artifacts", default=None, metavar="DIR",
                    help="write each test's runs to DIR/<test>/<run>/ (default: tmp_path)")
    group.addoption("--hil-no-plots", action="store_true", default=False,
                    help="do not draw run.png for each run")
    group.addoption("--hil-no-record", action="store_true", default=False,
                    help="do not record bus runs to bus.log")


def pytest_configure(config: pytest.Config) -> None:
    """Register the ``hil_modes`` marker."""
    config.addinivalue_line(
        "markers", "hil_modes(*modes): run this test only in these --hil-mode values "
                   "(offline, lockstep, realtime)")


def _options(config: pytest.Config) -> HilOptions:
    art = config.getoption("--hil-artifacts")
    return HilOptions(
        mode=HilMode(config.getoption("--hil-mode")),
        interface=config.getoption("--hil-interface"),
        channel=config.getoption("--hil-channel"),
        bitrate=config.getoption("--hil-bitrate"),
        fd=bool(config.getoption("--hil-fd")),
        data_bitrate=config.getoption("--hil-data-bitrate"),
        node_id=config.getoption("--hil-node-id"),
        arm=bool(config.getoption("--hil-arm")),
        artifacts=Path(art).resolve() if art else None,
        record=not config.getoption("--hil-no-record"),
        plots=not config.getoption("--hil-no-plots"),
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Skip tests whose ``hil_modes`` marker excludes the session's mode."""
    mode = config.getoption("--hil-mode")
    for item in items:
        marker = item.get_closest_marker("hil_modes")
        if marker is None:
            continue
        modes = [str(m) for m in marker.args]
        unknown = [m for m in modes if m not in {x.value for x in HilMode}]
        if unknown:
            raise pytest.UsageError(f"{item.nodeid}: hil_modes: unknown mode(s) {unknown}")
        if mode not in modes:
            item.add_marker(pytest.mark.skip(
                reason=f"declared for --hil-mode {', '.join(modes)}; this session is {mode}"))


@pytest.fixture(scope="session")
def hil_options(pytestconfig: pytest.Config) -> HilOptions:
    """The session's ``--hil-*`` options."""
    return _options(pytestconfig)


@pytest.fixture(scope="session")
def hil_mode(hil_options: HilOptions) -> HilMode:
    """The session's mode."""
    return hil_options.mode


def _test_dir(request: pytest.FixtureRequest, options: HilOptions,
              tmp_path: Path) -> Path:
    if options.artifacts is None:
        return tmp_path / "hil"
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", request.node.nodeid).strip("_")
    return options.artifacts / name[-150:]


@pytest.fixture
def hil_bench_factory(request: pytest.FixtureRequest, hil_options: HilOptions,
                      tmp_path: Path) -> Callable[[str], HilBench]:
    """``hil_bench_factory(name)``: one more bench for this test (artefacts in ``name/``)."""
    root = _test_dir(request, hil_options, tmp_path)
    base = Path(str(request.node.path)).parent

    def record(key: str, value: str) -> None:
        request.node.user_properties.append((key, value))

    def make(name: str = "") -> HilBench:
        folder = root / name if name else root
        folder.mkdir(parents=True, exist_ok=True)
        return HilBench(hil_options, folder, base, on_artifact=record)

    return make


@pytest.fixture
def hil_bench(hil_bench_factory: Callable[[str], HilBench]) -> HilBench:
    """A fresh bench for this test: ``hil_bench.run(CONFIG, scenario=..., duration=...)``."""
    return hil_bench_factory("")


@pytest.fixture(scope="module")
def hil_bench_module(request: pytest.FixtureRequest, hil_options: HilOptions,
                     tmp_path_factory: pytest.TempPathFactory) -> HilBench:
    """A bench shared by the tests of one module (runs reused across its tests, e.g. the
    paper's full cycle). Link a shared run to a test's report with ``hil_record(run)``."""
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", request.node.nodeid).strip("_")[-150:]
    root = (hil_options.artifacts / name if hil_options.artifacts is not None
            else tmp_path_factory.mktemp("hil_module"))
    root.mkdir(parents=True, exist_ok=True)
    return HilBench(hil_options, root, Path(str(request.node.path)).parent)


@pytest.fixture
def hil_record(request: pytest.FixtureRequest) -> Callable[[BenchRun], BenchRun]:
    """``hil_record(run)``: add a run's artefacts to this test's report (JUnit XML)."""

    def record(run: BenchRun) -> BenchRun:
        request.node.user_properties.append((f"hil_artifacts_{run.name}", str(run.artifacts)))
        for file in sorted(run.artifacts.iterdir()):
            if file.is_file():
                request.node.user_properties.append((f"hil_{run.name}_{file.name}", str(file)))
        return run

    return record


@pytest.fixture
def hil_drive(request: pytest.FixtureRequest, hil_options: HilOptions,
              tmp_path: Path) -> Iterator[DriveFactory]:
    """Start ``hil drive`` processes (CiA 402 on CANopen) for this test; all stopped after."""
    from hil.testing.drive import DriveFactory  # noqa: PLC0415  (canopen only when used)

    factory = DriveFactory(hil_options, _test_dir(request, hil_options, tmp_path))
    yield factory
    factory.close()
