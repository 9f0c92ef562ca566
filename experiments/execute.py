"""One executor for many run specs: ``execute(specs, backend=...)`` yields results as they finish.

Backends
--------
``inline``
    One after the other in this process.
``processes``
    A local pool of spawned processes (``concurrent.futures``); results stream back as each task
    finishes.  A task is one spec, or a chunk of a batch group (about four chunks per worker),
    which the worker runs as one batched plant on one C thread.
``batch``
    Specs that share the plant scene, the model structure (:meth:`twin.config.TwinConfig.
    structure_key`), Ts, duration, reference and one batchable controller (see
    :attr:`experiments.spec.RunSpec.batch_key`) run as the twins of ONE
    :class:`twin.batch.BatchedPlant` (``mujoco.batch`` on C threads); everything else runs inline.
    MuJoCo's batch is bit-identical to one ``MjData`` per twin, so the rows equal the inline rows;
    a group in which any twin fails is re-run inline, so each case gets its own status and record.
``dask``
    A Dask distributed cluster: ``scheduler`` is a scheduler address (``tcp://host:8786``), a
    ``distributed.Client`` or a started ``LocalCluster``.  Workers need this package installed.

Every backend gives the same rows (tested); a result's ``wall_s`` is the time of its case (for a
batched group, the group's time divided among its twins).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterable, Iterator
from typing import Any

from experiments.assemble import assemble
from experiments.spec import FAILURES, RunResult, RunSpec, evaluate, failed_result
from twin.errors import RehabTwinError

__all__ = ["BACKENDS", "DASK_WORKER_TIMEOUT_S", "DaskWorkerError", "execute", "run_one"]

#: Valid backend names.
BACKENDS: tuple[str, ...] = ("inline", "processes", "batch", "dask")
#: Seconds a Dask run waits without any worker before it fails (``execute(worker_timeout=)``).
DASK_WORKER_TIMEOUT_S: float = 60.0


def run_one(spec: RunSpec) -> RunResult:
    """Run one spec; every expected failure (also while building) becomes a ``failed`` result."""
    t0 = time.perf_counter()
    try:
        loop = assemble(spec)
    except (RehabTwinError, FloatingPointError) as exc:
        return failed_result(spec, exc, time.perf_counter() - t0)
    return spec._drive(loop, t0)


def execute(
    specs: Iterable[RunSpec],
    *,
    backend: str = "inline",
    workers: int | None = None,
    nthread: int = 0,
    scheduler: Any = None,
    worker_timeout: float | None = None,
) -> Iterator[RunResult]:
    """Run every spec on ``backend`` and yield each :class:`RunResult` as it finishes.

    Parameters
    ----------
    specs : iterable of RunSpec
    backend : {"inline", "processes", "batch", "dask"}
    workers : int, optional
        Processes of the ``processes`` backend (default: one per CPU).
    nthread : int
        C threads of a batched plant (0: one per CPU).
    scheduler : str or distributed.Client or distributed.LocalCluster, optional
        The Dask cluster (``dask`` backend only).
    worker_timeout : float, optional
        Dask backend: seconds without any worker connected (at the start, or after the last one
        left) before the run fails with :class:`DaskWorkerError` (default
        :data:`DASK_WORKER_TIMEOUT_S`); the finished results were yielded already.

    Raises
    ------
    ConfigError
        On an unknown backend, or a scheduler given to another backend.
    """
    from twin.config import ConfigError

    specs = list(specs)
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; valid backends: {list(BACKENDS)}")
    if scheduler is not None and backend != "dask":
        raise ConfigError(f"a scheduler is for the dask backend, not {backend!r}")
    if workers is not None and (int(workers) != workers or workers < 1):
        raise ConfigError(f"workers must be a positive integer, got {workers!r}")
    if backend == "inline":
        return (run_one(s) for s in specs)
    if backend == "processes":
        return _processes(specs, workers)
    if backend == "batch":
        return _batched(specs, nthread)
    if scheduler is None:
        raise ConfigError("the dask backend needs a scheduler address (tcp://host:port)")
    if worker_timeout is not None and not (worker_timeout > 0 and math.isfinite(worker_timeout)):
        raise ConfigError(f"worker_timeout must be a positive number of s, got {worker_timeout!r}")
    return _dask(
        specs, scheduler, DASK_WORKER_TIMEOUT_S if worker_timeout is None else worker_timeout
    )


# ------------------------------------------------------------------------------ processes
def _chunks(specs: list[RunSpec], n_workers: int) -> list[list[RunSpec]]:
    """Tasks for the pool: batch groups cut into chunks (about four per worker, at least four
    specs each, so results still stream), every other spec alone."""
    batched, alone = _groups(specs)
    tasks: list[list[RunSpec]] = [[s] for s in alone]
    for group in batched:
        size = max(4, -(-len(group) // (4 * n_workers)))
        tasks += [group[i : i + size] for i in range(0, len(group), size)]
    return tasks


def run_chunk(specs: list[RunSpec], nthread: int = 1) -> list[RunResult]:
    """Run a task of the process pool: one spec, or a chunk of one batch group."""
    if len(specs) == 1:
        return [run_one(specs[0])]
    return run_batch(specs, nthread=nthread)


def _processes(specs: list[RunSpec], workers: int | None) -> Iterator[RunResult]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    if not specs:
        return
    n = min(workers or os.cpu_count() or 1, len(specs))
    pool = ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"))
    try:
        futures = [pool.submit(run_chunk, task, 1) for task in _chunks(specs, n)]
        for fut in as_completed(futures):
            yield from fut.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


# ------------------------------------------------------------------------------ batch
def _groups(specs: list[RunSpec]) -> tuple[list[list[RunSpec]], list[RunSpec]]:
    groups: dict[Any, list[RunSpec]] = {}
    alone: list[RunSpec] = []
    for s in specs:
        key = s.batch_key
        if key is None:
            alone.append(s)
        else:
            groups.setdefault(key, []).append(s)
    batched = [g for g in groups.values() if len(g) > 1]
    alone += [g[0] for g in groups.values() if len(g) == 1]
    return batched, alone


def run_batch(specs: list[RunSpec], *, nthread: int = 0) -> list[RunResult]:
    """Run specs of one batch group as the twins of one :class:`twin.batch.BatchedPlant`.

    A failure of any twin (a MuJoCo warning, a non-finite state) re-runs the group inline.
    The loop comes from the one assembly (:func:`experiments.assemble.assemble`): every twin's
    controller is told the twin its spec says (per twin, :meth:`RunSpec.told_config`).
    """
    from twin.batch import split_record

    t0 = time.perf_counter()
    try:
        record = assemble(specs, nthread=nthread).run()
    except FAILURES:
        return [run_one(s) for s in specs]
    records = split_record(record, len(specs))
    wall = (time.perf_counter() - t0) / len(specs)
    out = []
    for s, rec in zip(specs, records, strict=True):
        rec.meta.pop("batch_size", None)
        out.append(evaluate(s, rec, wall_s=wall))
    return out


def _batched(specs: list[RunSpec], nthread: int) -> Iterator[RunResult]:
    batched, alone = _groups(specs)
    for group in batched:
        yield from run_batch(group, nthread=nthread)
    for s in alone:
        yield run_one(s)


# ------------------------------------------------------------------------------ dask
class DaskWorkerError(RehabTwinError, RuntimeError):
    """A Dask cluster had no worker for longer than the stated timeout."""


def _n_workers(client: Any) -> int:
    try:
        return len(client.scheduler_info().get("workers", {}))
    except Exception:  # a scheduler that does not answer has no usable worker
        return 0


def _dask(specs: list[RunSpec], scheduler: Any, worker_timeout: float) -> Iterator[RunResult]:
    from distributed import Client, wait

    own = not isinstance(scheduler, Client)
    client = Client(scheduler, timeout=worker_timeout) if own else scheduler
    address = getattr(client.scheduler, "address", scheduler)

    def no_workers(since: float) -> DaskWorkerError:
        return DaskWorkerError(
            f"no Dask worker connected to the scheduler {address} for {worker_timeout:g} s "
            f"(since {time.monotonic() - since:.0f} s ago); start workers (dask worker "
            f"{address}) and re-run: finished cases are kept"
        )

    futures: list[Any] = []
    try:
        if not specs:
            return
        try:
            client.wait_for_workers(1, timeout=worker_timeout)
        except TimeoutError:
            raise no_workers(time.monotonic() - worker_timeout) from None
        futures = client.map(run_one, specs, pure=False)
        pending = set(futures)
        alone_since: float | None = None
        while pending:
            try:  # distributed.wait raises on its timeout when nothing finished
                done, pending = wait(pending, timeout=min(1.0, worker_timeout),
                                     return_when="FIRST_COMPLETED")  # fmt: skip
            except TimeoutError:
                done = set()
            for fut in done:
                yield fut.result()
            if done or _n_workers(client) > 0:
                alone_since = None
            elif alone_since is None:
                alone_since = time.monotonic()
            elif time.monotonic() - alone_since > worker_timeout:
                raise no_workers(alone_since)
    finally:
        for fut in futures:
            fut.cancel()
        if own:
            client.close()
