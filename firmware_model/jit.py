"""Optional compilation of the hot kernels with numba: one source, two ways to run it.

Every hot-path function of the firmware model and of the plant is plain Python over
floats, ints, tuples and flat buffers, decorated with :func:`kernel`. When numba is
installed and not switched off, ``kernel`` compiles it (nopython mode, cached on disk,
*no* fastmath, so every operation is the IEEE double operation the interpreter does and
both runs give the same bits); otherwise it returns the function unchanged and the
product runs as plain Python, only slower.

Switch (read once, at import):

==============================  ===================================================
``HIL_JIT=0``                   plain Python; numba is not even imported
``NUMBA_DISABLE_JIT=1``         the same (numba's own switch)
``HIL_JIT=1``                   compile; an error if numba is missing
unset                           compile when numba is importable, except under
                                ``HIL_IN_VM=1`` (the CI VM runs under software
                                emulation: ``import numba`` alone takes 23-65 s
                                there and the host's cache does not fit its CPU)
==============================  ===================================================

Buffers. Kernels keep their state in flat buffers indexed by named offsets: numpy
arrays when compiled, Python lists when not (indexing a list yields Python floats,
which the interpreter computes with fastest). :func:`float_buffer` and
:func:`int_buffer` make the right kind.

Cache. numba keys its on-disk cache by the source file of each function only, so a
kernel compiled against an older version of a kernel it calls in another file would be
reused. The cache therefore lives in a directory named after a digest of every kernel
source file (``HIL_JIT_CACHE_DIR`` overrides the parent directory; default
``$XDG_CACHE_HOME/pmsm-hil-bench/numba``).

Examples
--------
>>> @kernel
... def add(a: float, b: float) -> float:
...     return a + b
>>> add(1.0, 2.0)
3.0
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable

    from numpy.typing import NDArray

F = TypeVar("F", bound="Callable[..., Any]")

FloatBuffer = Any
"""A flat float buffer: ``NDArray[np.float64]`` when compiled, ``list[float]`` when not."""
IntBuffer = Any
"""A flat int buffer: ``NDArray[np.int64]`` when compiled, ``list[int]`` when not."""

_KERNEL_SOURCES = ("firmware_model", "hil/plant", "hil/runtime/offline.py")
"""Files (relative to the source root) whose kernels call each other: the cache digest."""
_KEEP_CACHES = 4


def _wanted() -> bool:
    flag = os.environ.get("HIL_JIT", "").strip().lower()
    if flag in ("0", "false", "no", "off"):
        return False
    if os.environ.get("NUMBA_DISABLE_JIT", "0").strip() not in ("", "0"):
        return False
    if flag in ("1", "true", "yes", "on"):
        return True
    if not sys.platform.startswith(("linux", "darwin")):
        return False  # the compiled loop's clock is POSIX clock_gettime
    return os.environ.get("HIL_IN_VM") != "1"


def _source_digest(root: Path) -> str:
    h = hashlib.sha256()
    h.update(sys.version.encode())
    for entry in _KERNEL_SOURCES:
        path = root / entry
        files = sorted(path.glob("*.py")) if path.is_dir() else [path]
        for file in files:
            try:
                st = file.stat()
            except OSError:
                continue
            h.update(f"{file.relative_to(root)}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]


def _cache_dir(version: str) -> Path:
    base = os.environ.get("HIL_JIT_CACHE_DIR")
    if base:
        parent = Path(base)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        parent = Path(xdg) / "pmsm-hil-bench" / "numba"
    root = Path(__file__).resolve().parents[1]
    path = parent / f"{version}-{_source_digest(root)}"
    if not path.exists():
        path.mkdir(parents=True, exist_ok=True)
        # prune the oldest caches of earlier sources (best effort)
        try:
            old = sorted((p for p in parent.iterdir() if p.is_dir() and p != path),
                         key=lambda p: p.stat().st_mtime)
            for stale in old[: max(0, len(old) - (_KEEP_CACHES - 1))]:
                shutil.rmtree(stale, ignore_errors=True)
        except OSError:
            pass
    return path


def _setup() -> tuple[bool, Any, str]:
    if not _wanted():
        return False, None, ""
    forced = os.environ.get("HIL_JIT", "").strip().lower() in ("1", "true", "yes", "on")
    try:
        import numba  # noqa: PLC0415  (optional dependency, imported only when wanted)
    except ImportError:
        if forced:
            raise
        return False, None, ""
    try:
        cache = str(_cache_dir(numba.__version__))
    except (OSError, RuntimeError):  # no writable (or no) home: compile without a disk cache
        cache = ""
    return True, numba, cache


_t0 = time.perf_counter()
JIT, _numba, _CACHE = _setup()
IMPORT_S = time.perf_counter() - _t0
"""Seconds spent importing numba (0 when plain Python)."""
del _t0


def kernel(fn: F) -> F:
    """Compile ``fn`` with numba (nopython, cached, IEEE-exact) when :data:`JIT` is on.

    Without numba's reference counting (``_nrt=False``): kernels work on buffers they are
    handed and allocate nothing, so the atomic increments and decrements numba otherwise
    wraps around every buffer passed between kernels (~1/6 of the plant step's time)
    are dead weight; a kernel that allocates fails to compile ("NRT required").
    """
    if not JIT:
        return fn
    config = _numba.config
    old = config.CACHE_DIR
    config.CACHE_DIR = _CACHE
    options = {"fastmath": False, "error_model": "python", "_nrt": False}
    try:
        compiled: F = _numba.njit(cache=bool(_CACHE), **options)(fn)
    except RuntimeError:  # no source file to key a cache on (an interactive definition)
        compiled = _numba.njit(cache=False, **options)(fn)
    finally:
        config.CACHE_DIR = old
    return compiled


def float_buffer(values: int | Iterable[float]) -> FloatBuffer:
    """A flat float buffer of ``values`` (or of that many zeros)."""
    if isinstance(values, int):
        return np.zeros(values) if JIT else [0.0] * values
    if JIT:
        return np.array(list(values), dtype=np.float64)
    return [float(v) for v in values]


def int_buffer(values: int | Iterable[int]) -> IntBuffer:
    """A flat int buffer of ``values`` (or of that many zeros)."""
    if isinstance(values, int):
        return np.zeros(values, dtype=np.int64) if JIT else [0] * values
    if JIT:
        return np.array(list(values), dtype=np.int64)
    return [int(v) for v in values]


def grown(buffer: FloatBuffer, size: int) -> FloatBuffer:
    """``buffer`` extended with zeros to at least ``size`` entries (a new buffer if it grew)."""
    n = len(buffer)
    if n >= size:
        return buffer
    if isinstance(buffer, list):
        return buffer + [0.0] * (size - n)
    out = np.zeros(size, dtype=buffer.dtype)
    out[:n] = buffer
    return out


def to_list(buffer: FloatBuffer, start: int, stop: int) -> list[Any]:
    """Entries ``start:stop`` as Python numbers."""
    part = buffer[start:stop]
    return part if isinstance(part, list) else part.tolist()


def as_array(buffer: FloatBuffer, dtype: type = np.float64) -> NDArray[Any]:
    """The buffer as a numpy array (no copy when it already is one of that dtype)."""
    return np.asarray(buffer, dtype=dtype)


if JIT:
    import ctypes  # noqa: F401  (keeps ctypes loaded for numba's ``arr.ctypes``)

    _clock_gettime = _numba.types.ExternalFunction(
        "clock_gettime", _numba.types.int32(_numba.types.int32, _numba.types.intp))
    _CLOCK_MONOTONIC = time.CLOCK_MONOTONIC

    @kernel
    def monotonic_ns(scratch: IntBuffer) -> int:
        """CLOCK_MONOTONIC in ns (the clock of ``time.perf_counter_ns``); ``scratch``: 2 ints."""
        _clock_gettime(_CLOCK_MONOTONIC, scratch.ctypes.data)
        return int(scratch[0] * 1_000_000_000 + scratch[1])

else:

    def monotonic_ns(scratch: IntBuffer) -> int:
        """CLOCK_MONOTONIC in ns (the clock of ``time.perf_counter_ns``); ``scratch`` unused."""
        return time.perf_counter_ns()
