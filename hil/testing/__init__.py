"""Test drives with pytest: the ``hil`` plugin (fixtures, options, markers), the run result
and assertion helpers in physical units.

The plugin is registered through the ``pytest11`` entry point, so installing the package
is enough; see :mod:`hil.testing.plugin` for the options and fixtures,
:mod:`hil.testing.checks` for the assertions, ``examples/`` for a user's suite.

========================  =====================================================
``HilBench``              the ``hil_bench`` fixture: ``run(CONFIG, scenario=...)``
``BenchRun``              one run: trace, metrics, timing, drive reactions, checks
``HilAssertionError``     a failed check (expected, measured, when, artefacts)
========================  =====================================================
"""

from hil.testing.checks import HilAssertionError
from hil.testing.result import BenchRun
from hil.testing.runner import BenchRunError, HilBench, HilMode, HilOptions

__all__ = ["BenchRun", "BenchRunError", "HilAssertionError", "HilBench", "HilMode",
           "HilOptions"]
