"""`hil COMMAND` imports only COMMAND's modules: one node process does not pay for the
other eighteen subcommands' imports (under the CI VM's emulation each module costs a
fraction of a second: `hil drive --help` took 7 min there with all of them)."""

from __future__ import annotations

import json
import subprocess
import sys

SCRIPT = """
import contextlib, json, sys
from hil.cli.main import main
with contextlib.redirect_stdout(sys.stderr), contextlib.suppress(SystemExit):
    main(sys.argv[1:])
print(json.dumps(sorted(m for m in sys.modules if m.startswith("hil.cli."))))
"""


def _cli_modules(*argv: str) -> list[str]:
    p = subprocess.run([sys.executable, "-c", SCRIPT, *argv], capture_output=True, text=True,
                       timeout=120, check=True)
    return json.loads(p.stdout.splitlines()[-1])


def test_a_named_command_imports_only_its_own_cli_module() -> None:
    drive = _cli_modules("-q", "drive", "--help")
    assert "hil.cli.drive" in drive
    assert not {"hil.cli.campaign", "hil.cli.dashboard", "hil.cli.sweep",
                "hil.cli.report"} & set(drive)
    # without a command (or an unknown one) every subcommand is registered, for the help
    assert {"hil.cli.campaign", "hil.cli.drive"} <= set(_cli_modules("--help"))
    assert {"hil.cli.campaign", "hil.cli.drive"} <= set(_cli_modules("nosuch"))
