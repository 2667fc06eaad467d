"""Test campaigns: configs x scenarios x fault schedules x seeds x grids, judged by the
checks of :mod:`hil.testing.checks`, run on a process pool or a Dask cluster, resumable.

=================  ==============================================================
``grid``           dotted TOML keys and the Cartesian product (shared with sweep)
``spec``           the campaign file (``hil campaign CAMPAIGN.toml``)
``criteria``       pass criteria: the pytest plugin's checks on one run
``cells``          the Cartesian cells and their content-addressed ids
``worker``         one cell, self-contained (config + seed -> row), on any worker
``executors``      the executor seam: local process pool or Dask distributed
``engine``         tasks on an executor: progress, retries, Ctrl-C
``store``          finished rows on disk (resumability) and the result tables
``summary``        summary.md: pass matrix, worst cases, reproducing commands
=================  ==============================================================
"""
