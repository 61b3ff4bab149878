"""A sweep on a real Dask cluster (a scheduler and two worker processes), one worker killed
mid-sweep: every run is in the ledger exactly once, with the metrics of a serial run."""
from __future__ import annotations

import copy
import os
import signal
from pathlib import Path

import pytest

from tvic.sweep import Ledger, parse_sweep, run_batch, run_sweep

distributed = pytest.importorskip("dask.distributed")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_dask_sweep_survives_a_killed_worker(tmp_path):
    raw = {"sweep": {"name": "d", "base": "paper.toml", "controllers": ["mrac"], "batch": 1},
           "set": {"simulation.horizon": 5.0, "metrics.windows": []},
           "vary": [{"key": "controllers.mrac.gamma", "values": [0.02, 0.04, 0.08]},
                    {"key": "controllers.mrac.Gamma", "values": [10.0, 40.0, 80.0, 160.0]}]}
    spec = parse_sweep(copy.deepcopy(raw), base_dir=EXAMPLES)
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None)
    client = distributed.Client(cluster)
    killed = []
    try:
        pids = client.run(os.getpid)          # {worker address: pid}, processes we started
        assert len(pids) == 2 and os.getpid() not in pids.values()

        def kill_one(done, total, rec):
            if not killed:
                # the worker holding the most tasks (running or queued on it): its tasks
                # are lost with it and must run again elsewhere
                proc = client.processing()
                addr = max(pids, key=lambda a: len(proc.get(a, ())))
                os.kill(pids[addr], signal.SIGKILL)
                killed.append((addr, pids[addr], done, len(proc.get(addr, ()))))

        res = run_sweep(spec, tmp_path, scheduler=cluster.scheduler_address, progress=kill_one)
    finally:
        client.close()
        cluster.close()
    assert killed and killed[0][2] < spec.n_runs        # the kill came mid-sweep
    assert killed[0][3] >= 1                            # and took tasks with it
    assert res.status == "ok"
    with Ledger(tmp_path) as led:
        rows = led.rows()
        counts = led.count_by_key()
        assert led.status()["missing"] == 0
    assert sorted(counts) == sorted(r.key for r in spec.runs)
    assert set(counts.values()) == {1}
    serial = {r.key: r for r in run_batch(spec.runs, spec.base_dir)}
    for row in rows:
        s = serial[row["key"]]
        assert row["status"] == s.status
        assert row["metrics"] == s.metrics                # the same numbers, bit for bit
