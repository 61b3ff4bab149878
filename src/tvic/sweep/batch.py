r"""Batched runs of a sweep: threads over scenarios through the one compiled engine.

The compiled loop releases the GIL (docs/engine.md), so runs in several threads proceed in
parallel; each thread builds its run (the scenario loader, then :func:`tvic.simulation.
simulate`, the public path) and runs it with its windows' metrics accumulated as it proceeds
(:mod:`tvic.simulation.streaming`: folded in the engine's loop), its log one row that each
sample overwrites unless the run is marked ``keep``. Only the metrics leave the thread, plus
the signals of the kept runs.

:func:`run_batch` runs a list of :class:`~tvic.sweep.spec.RunSpec` and returns their
:class:`RunRecord`; it is the unit of work of every backend (the thread pool of
:func:`tvic.sweep.run_sweep`, a Dask task).
"""
from __future__ import annotations

import contextlib
import copy
import os
import queue
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..metrics import jsonable

__all__ = ["RunRecord", "run_one", "run_batch", "one_blas_thread"]


@dataclass
class RunRecord:
    """The outcome of one run: what the ledger stores.

    Attributes
    ----------
    index, key, point, draw, controller, params
        As in :class:`~tvic.sweep.spec.RunSpec`.
    seed : int
        The scenario's seed.
    status : str
        ``"ok"``, ``"diverged"``, ``"failed"``, ``"interrupted"`` or ``"error"`` (the build
        raised: ``message`` says what).
    message : str
    metrics : dict
        ``{window: metric dict}`` (:func:`tvic.metrics.window_metrics`'s names and units).
    final_rho_hat : list
    wall : float
        Seconds of the run (build, engine, metrics).
    worker : str
        Host and process that ran it.
    signals : dict or None
        Every logged signal, for runs marked ``keep``.
    meta : dict or None
        The run's metadata (:attr:`tvic.simulation.SimulationResult.meta`), for kept runs.
    """

    index: int
    key: str
    point: int
    draw: int
    controller: str
    params: dict
    seed: int = 0
    status: str = "ok"
    message: str = ""
    metrics: dict = field(default_factory=dict)
    final_rho_hat: list = field(default_factory=list)
    wall: float = 0.0
    worker: str = ""
    signals: dict | None = None
    n_steps: int = 0
    meta: dict | None = None


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}:{threading.current_thread().name}"


def build(run, base_dir):
    """The :class:`tvic.scenario.Scenario` of ``run`` (one controller): the one built when
    the sweep was validated in this process (:func:`tvic.sweep.spec.take_built`), else built
    from ``run.raw`` (a Dask worker, a resumed sweep)."""
    from ..scenario import parse_scenario
    from .spec import take_built

    sc = take_built(run.key, base_dir)
    if sc is not None:
        return sc
    return parse_scenario(copy.deepcopy(run.raw), base_dir=base_dir, default_name="sweep")


def run_one(run, base_dir, stop: threading.Event | None = None) -> RunRecord:
    """Build and run one :class:`~tvic.sweep.spec.RunSpec`, return its :class:`RunRecord`.

    ``stop`` (set by the caller, e.g. on Ctrl-C) interrupts the run at its next chunk
    (status ``"interrupted"``; such a record is not written to a ledger).
    """
    from ..simulation import simulate

    t0 = time.perf_counter()
    rec = RunRecord(run.index, run.key, run.point, run.draw, run.controller, dict(run.params),
                    worker=_worker_name())
    try:
        sc = build(run, base_dir)
        rec.seed = int(sc.seed)
        ctrl = sc.controllers[run.controller]

        def progress(k, n):
            if stop is not None and stop.is_set():
                raise KeyboardInterrupt

        # metrics accumulated along the run; the log is kept only for runs marked keep
        res = simulate(sc.plant, ctrl, sc.task, sc.load, q0=sc.q0, dq0=sc.dq0,
                       rho0=sc.rho0.get(run.controller), plant_params=sc.plant_params,
                       progress=progress, windows=sc.windows, keep_signals=bool(run.keep),
                       **{k: v for k, v in sc.sim.items() if v is not None})
    except (ValueError, TypeError, ArithmeticError) as exc:
        rec.status, rec.message = "error", f"{type(exc).__name__}: {exc}"
        rec.wall = time.perf_counter() - t0
        return rec
    rec.status, rec.message = res.status, res.message
    rec.n_steps = int(res.meta.get("n_steps", 0))
    if res.signals["t"].size:
        rec.metrics = res.meta["window_metrics"]
        rec.final_rho_hat = jsonable(res.signals["rho_hat"][-1]) \
            if res.signals["rho_hat"].size else []
    if run.keep:
        rec.signals = {k: np.array(v) for k, v in res.signals.items()}
        rec.meta = copy.deepcopy(res.meta)
    rec.wall = time.perf_counter() - t0
    return rec


def run_batch(runs, base_dir, threads: int = 1, stop: threading.Event | None = None,
              on_record=None, commit=None) -> list:
    """Run ``runs`` on ``threads`` threads; ``commit(record)``, when given, is called in the
    thread that ran the record as it finishes (the ledger's write: the workers commit their
    own runs), then ``on_record(record)`` in the calling thread (counters, a progress bar).
    Returns the records in run order.

    A KeyboardInterrupt in the calling thread sets ``stop`` (the running runs stop at their
    next chunk), waits for the threads and re-raises; every run that finished before it,
    or while stopping, has been passed to ``commit`` and to ``on_record``.

    The commit is the workers' because the calling thread's work per run took the GIL at
    the moments a worker came back from its compiled loop: with the ledger written from the
    calling thread, a paper-2R run waited about 0.3 ms per 6.6 ms run for the GIL, with no
    ledger about 0.1 ms.

    While it runs, the BLAS libraries use one thread (``threadpoolctl``): the runs' own
    BLAS calls are small (Cholesky and eigenvalue checks of a few matrices), and OpenBLAS's
    worker threads, which keep spinning after each call, otherwise took the cores the runs'
    threads need (the Panda sweep on 2 threads: 1.4x the serial rate with them, 1.85x
    without).
    """
    with one_blas_thread():
        return _run_batch(runs, base_dir, threads, stop, on_record, commit)


@contextlib.contextmanager
def one_blas_thread():
    """The BLAS libraries limited to one thread inside the block (``threadpoolctl``; the
    previous limits are restored on exit).

    A sweep's BLAS calls are all small (the scenarios' checks while a sweep is validated,
    the runs' Cholesky and eigenvalue checks). With more threads, OpenBLAS hands them to its
    worker threads, which then spin for about 0.1 s after each call: after validating the
    Panda sweep of ``benchmarks/bench_sweep.py``, its worker burned 90-110 ms of CPU in the
    next 0.3 s, and the sweep's first runs lost 20-50 ms each waiting for a core.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


def _run_batch(runs, base_dir, threads, stop, on_record, commit):
    runs = list(runs)
    base_dir = Path(base_dir)
    stop = stop if stop is not None else threading.Event()
    threads = max(1, min(int(threads), len(runs) or 1))
    if threads == 1 and on_record is None:
        out = []
        for r in runs:
            if stop.is_set():
                break
            rec = run_one(r, base_dir, stop)
            if commit is not None:
                commit(rec)
            out.append(rec)
        return out
    todo: queue.Queue = queue.Queue()
    for r in runs:
        todo.put(r)
    done: queue.Queue = queue.Queue()

    def work():
        while not stop.is_set():
            try:
                r = todo.get_nowait()
            except queue.Empty:
                return
            try:
                rec = run_one(r, base_dir, stop)
                if commit is not None:
                    commit(rec)
                done.put(rec)
            except BaseException as exc:  # noqa: BLE001 - handed to the caller
                done.put(exc)

    pool = [threading.Thread(target=work, name=f"sweep-{i}", daemon=True)
            for i in range(threads)]
    for t in pool:
        t.start()
    out = []
    try:
        while len(out) < len(runs):
            try:
                item = done.get(timeout=0.05)
            except queue.Empty:
                if not any(t.is_alive() for t in pool) and done.empty():
                    break
                continue
            if isinstance(item, BaseException):
                raise item
            out.append(item)
            if on_record is not None:
                on_record(item)
    except BaseException:
        stop.set()
        for t in pool:
            t.join()
        while not done.empty():  # runs that finished while stopping are still complete
            item = done.get()
            if isinstance(item, RunRecord) and on_record is not None:
                out.append(item)
                on_record(item)
        raise
    for t in pool:
        t.join()
    return sorted(out, key=lambda r: r.index)
