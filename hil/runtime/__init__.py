"""Run loops: the offline closed loop, the bus processes and their orchestration."""
