"""The ``hil`` command line (one entry point, argparse subcommands)."""
