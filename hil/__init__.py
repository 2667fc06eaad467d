"""HIL test bench over CAN for PMSM servo drives."""

__version__ = "0.1.0"
