"""HIL test bench over CAN for PMSM servo drives."""

import os
import sys

if os.environ.get("HIL_IN_VM"):
    # python-can's can.io imports asammdf (and pandas) whenever it is installed: seconds per
    # process in the emulated CI VM, where nothing writes .mf4 (``hil`` itself does the same
    # unless a command names an .mf4, see hil.cli.main)
    sys.modules.setdefault("asammdf", None)  # type: ignore[arg-type]

__version__ = "0.1.0"
