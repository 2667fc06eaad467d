"""The same campaign on the process pool and on a real Dask LocalCluster; lost workers."""

from __future__ import annotations

import os
import signal
from typing import TYPE_CHECKING

import psutil
import pytest

from tests.campaign.conftest import (
    campaign_text,
    comparable,
    finished_runs,
    hil,
    read_csv,
    read_jsonl,
    start_hil,
    wait_for_runs,
    write_campaign,
)

if TYPE_CHECKING:
    from pathlib import Path

distributed = pytest.importorskip("distributed", reason="the cluster extra (in dev)")

pytestmark = pytest.mark.timeout(900)  # 2-4 campaign commands each: seconds alone, more on a
                                       # shared CI runner


def test_pool_and_dask_local_cluster_give_the_same_tables(tmp_path: Path) -> None:
    campaign = write_campaign(tmp_path, campaign_text())
    pool = hil("campaign", str(campaign), "--out", str(tmp_path / "pool"), "--workers", "2",
               "--no-progress")
    assert pool.returncode == 0, pool.stderr
    dask = hil("campaign", str(campaign), "--out", str(tmp_path / "dask"), "--dask-local", "2",
               "--no-progress")
    assert dask.returncode == 0, dask.stderr
    assert "Dask LocalCluster" in dask.stderr
    for name in ("results.jsonl", "results.csv"):
        a = (read_jsonl if name.endswith("jsonl") else read_csv)(tmp_path / "pool" / name)
        b = (read_jsonl if name.endswith("jsonl") else read_csv)(tmp_path / "dask" / name)
        assert len(a) == len(b) == 24
        assert comparable(a) == comparable(b), name
    rows = read_jsonl(tmp_path / "dask" / "results.jsonl")
    workers = {r["worker"] for r in rows}
    assert len(workers) >= 2, workers
    assert all(w.startswith("tcp://") for w in workers), workers
    pool_workers = {r["worker"] for r in read_jsonl(tmp_path / "pool" / "results.jsonl")}
    assert not any(w.startswith("tcp://") for w in pool_workers)
    # every metrics.json key is a column, nested ones joined by dots
    header = set(read_csv(tmp_path / "pool" / "results.csv")[0])
    assert {"cell", "config", "scenario", "faults", "seed", "mode", "passed", "message",
            "worker", "position_error_rms_rad", "fault_schedule.0.kind",
            "faults.0.kind"} <= header
    junit = (tmp_path / "dask" / "junit.xml").read_text(encoding="utf-8")
    assert junit.count("<testcase ") == 24


def test_a_dask_worker_killed_mid_campaign_is_rescheduled_every_run_once(
        tmp_path: Path) -> None:
    # runs of 40 ms simulated time (~0.3 s each): the kill lands while runs are in flight
    campaign = write_campaign(tmp_path, campaign_text(duration_s=0.04))
    out = tmp_path / "out"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cluster, \
            distributed.Client(cluster) as client:
        pids = client.run(os.getpid)
        assert len(pids) == 2
        proc = start_hil("campaign", str(campaign), "--out", str(out), "--scheduler",
                         cluster.scheduler_address, "--no-progress")
        wait_for_runs(out, 2, proc)
        victim = next(iter(pids.values()))
        os.kill(victim, signal.SIGKILL)
        _stdout, stderr = proc.communicate(timeout=900)
    assert proc.returncode == 0, stderr
    rows = read_jsonl(out / "results.jsonl")
    cells = [r["cell"] for r in rows]
    assert len(cells) == 24
    assert len(set(cells)) == 24
    assert all(r["status"] == "passed" for r in rows)
    assert len(finished_runs(out)) == 24


def _pool_worker(pid: int) -> psutil.Process:
    children = psutil.Process(pid).children(recursive=True)
    assert children, "the pool has no worker processes"
    return children[0]


def test_a_killed_pool_worker_loses_runs_then_the_rerun_completes_them(tmp_path: Path) -> None:
    campaign = write_campaign(tmp_path, campaign_text(duration_s=0.04))
    out = tmp_path / "out"
    cmd = ("campaign", str(campaign), "--out", str(out), "--workers", "2", "--retries", "0",
           "--no-progress")
    proc = start_hil(*cmd)
    wait_for_runs(out, 2, proc)
    _pool_worker(proc.pid).kill()
    stdout, stderr = proc.communicate(timeout=900)
    assert proc.returncode == 3, stderr
    rows = read_jsonl(out / "results.jsonl")
    lost = [r for r in rows if r["status"] == "infrastructure"]
    done = [r for r in rows if r["status"] == "passed"]
    assert lost, stdout
    assert done, stdout
    assert len(rows) == 24
    assert all("BrokenProcessPool" in r["message"] for r in lost)
    assert all(r["passed"] is False for r in lost)
    again = hil(*cmd)
    assert again.returncode == 0, again.stderr
    assert f"{len(done)} already finished, {len(lost)} to run" in again.stderr
    rows = read_jsonl(out / "results.jsonl")
    assert len(rows) == 24
    assert all(r["status"] == "passed" for r in rows)
    # the runs finished before the kill were kept, not run again
    kept = {r["cell"]: r["worker"] for r in done}
    assert {r["cell"]: r["worker"] for r in rows if r["cell"] in kept} == kept


def test_local_cluster_workers_allocate_memory_as_pool_workers(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # Dask's default MALLOC_TRIM_THRESHOLD_=65536 fixes glibc's mmap threshold: a run's
    # arrays were faulted in afresh, +15-25 % CPU per run; --dask-local unsets it
    from hil.campaign.executors import make_seam

    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)  # not this process's either
    seam = make_seam(workers=None, dask_local=1, scheduler=None)
    try:
        environ = seam.executor().submit(dict, os.environ).result(timeout=120)
    finally:
        seam.close(interrupted=False)
    assert "MALLOC_TRIM_THRESHOLD_" not in environ
    assert environ["OMP_NUM_THREADS"] == "1"  # Dask's other worker settings stay
    assert "MALLOC_TRIM_THRESHOLD_" not in os.environ  # the nanny did not set it here
