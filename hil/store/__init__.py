"""The floor of a run's files and records, below runtime, timing and report.

:mod:`hil.store.records` holds the in-memory records, the node file names, the table writers
(the background writer included) and readers, the status files and the link counters;
:mod:`hil.store.files` the output folder (its ``--out`` lock), atomic writes, JSON and
streamed ``.npz`` files. Nothing here knows a bus, a process or a config.
"""
