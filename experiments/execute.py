"""One executor for many run specs: ``execute(specs, backend=...)`` yields results as they finish.

Backends
--------
``inline``
    One after the other in this process.
``processes``
    A local pool of spawned processes (``concurrent.futures``); results stream back as each task
    finishes.  A task is one spec, or a chunk of a batch group (about four chunks per worker, at
    most ``chunk`` twins), which the worker runs as one batched plant on one C thread.
``batch``
    Specs that share the plant scene, the model structure (:meth:`twin.config.TwinConfig.
    structure_key`), Ts, duration, reference and one batchable controller (see
    :attr:`experiments.spec.RunSpec.batch_key`) run as the twins of a
    :class:`twin.batch.BatchedPlant` (``mujoco.batch`` on C threads), a group of more than
    ``chunk`` specs as several plants one after the other (chunks of equal size); everything else
    runs inline.  MuJoCo's batch is bit-identical to one ``MjData`` per twin, so the rows equal the
    inline rows; a chunk in which any twin fails is re-run inline, so each case gets its own status
    and record.
``dask``
    A Dask distributed cluster: ``scheduler`` is a scheduler address (``tcp://host:8786``), a
    ``distributed.Client`` or a started ``LocalCluster``.  Workers need this package installed.
    A task is a batch of cases, not one: a chunk of a batch group (run as one batched plant), or
    up to 16 other specs run inline one after the other (about four tasks per worker).

Chunks bound the memory whatever the number of cases (a chunk's plant, controller and records
live only while it runs) and set how often results arrive: :func:`execute_chunks` yields the
results of each finished task together (a sweep writes them to its store in one write), and
:func:`execute` one by one.  With ``records=False`` the records are dropped as soon as a task is
scored (in the worker, for the pool and Dask: nothing large travels back).

Every backend gives the same rows (tested); a result's ``wall_s`` is the time of its case (for a
batched group, the chunk's time divided among its twins).
"""

from __future__ import annotations

import itertools
import math
import os
import time
from collections.abc import Iterable, Iterator
from typing import Any

from experiments.assemble import assemble
from experiments.spec import FAILURES, RunResult, RunSpec, evaluate, failed_result
from twin.errors import RehabTwinError

__all__ = [
    "BACKENDS",
    "BATCH_CHUNK",
    "DASK_WORKER_TIMEOUT_S",
    "DaskWorkerError",
    "execute",
    "execute_chunks",
    "run_one",
    "run_task",
    "run_task_detached",
]

#: Valid backend names.
BACKENDS: tuple[str, ...] = ("inline", "processes", "batch", "dask")
#: Seconds a Dask run waits without any worker before it fails (``execute(worker_timeout=)``).
DASK_WORKER_TIMEOUT_S: float = 60.0

#: Default most twins in one batched plant (a chunk): about 0.1 MB of record per twin and second
#: at Ts = 0.02 s, so a chunk of the default two-lap case holds ~40 MB, however many cases.
BATCH_CHUNK: int = 256

#: Most specs of a Dask task that are not batchable (run inline one after the other).
DASK_INLINE_TASK: int = 16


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
    chunk: int = BATCH_CHUNK,
    records: bool = True,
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
    chunk : int
        Most twins in one batched plant (``batch``, ``processes`` and ``dask`` backends).
    records : bool
        Keep each result's record (False: ``result.record`` is None, dropped after scoring).
    worker_timeout : float, optional
        Dask backend: seconds without any worker connected (at the start, or after the last one
        left) before the run fails with :class:`DaskWorkerError` (default
        :data:`DASK_WORKER_TIMEOUT_S`); the finished results were yielded already.

    Raises
    ------
    ConfigError
        On an unknown backend, a scheduler given to another backend, or a bad ``workers`` /
        ``chunk``.
    """
    chunks = execute_chunks(specs, backend=backend, workers=workers, nthread=nthread,
                            scheduler=scheduler, chunk=chunk, records=records,
                            worker_timeout=worker_timeout)  # fmt: skip
    return (r for results in chunks for r in results)


def execute_chunks(
    specs: Iterable[RunSpec],
    *,
    backend: str = "inline",
    workers: int | None = None,
    nthread: int = 0,
    scheduler: Any = None,
    chunk: int = BATCH_CHUNK,
    records: bool = True,
    worker_timeout: float | None = None,
) -> Iterator[list[RunResult]]:
    """As :func:`execute`, yielding the results of each finished task together (one list per
    batched chunk, per group of inline specs of a Dask task, or per single spec).

    The arguments are checked before anything runs (a bad one raises here, not on iteration).
    """
    from twin.config import ConfigError

    specs = list(specs)
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; valid backends: {list(BACKENDS)}")
    if scheduler is not None and backend != "dask":
        raise ConfigError(f"a scheduler is for the dask backend, not {backend!r}")
    if workers is not None and (int(workers) != workers or workers < 1):
        raise ConfigError(f"workers must be a positive integer, got {workers!r}")
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ConfigError(f"chunk (twins per batched plant) must be an integer >= 1, got {chunk!r}")
    if backend == "inline":
        return ([_keep(run_one(s), records)] for s in specs)
    if backend == "processes":
        return _processes(specs, workers, chunk, records)
    if backend == "batch":
        return _batched(specs, nthread, chunk, records)
    if scheduler is None:
        raise ConfigError("the dask backend needs a scheduler address (tcp://host:port)")
    if worker_timeout is not None and not (worker_timeout > 0 and math.isfinite(worker_timeout)):
        raise ConfigError(f"worker_timeout must be a positive number of s, got {worker_timeout!r}")
    return _dask(specs, scheduler, chunk, records,
                 DASK_WORKER_TIMEOUT_S if worker_timeout is None else worker_timeout)  # fmt: skip


def _keep(result: RunResult, records: bool) -> RunResult:
    if not records:
        result.record = None
    return result


def _split(group: list[RunSpec], size: int) -> list[list[RunSpec]]:
    """``group`` cut into the fewest chunks of at most ``size`` specs, of equal sizes (±1)."""
    n = -(-len(group) // size)
    bounds = [round(i * len(group) / n) for i in range(n + 1)]
    return [group[a:b] for a, b in itertools.pairwise(bounds)]


def run_task(task: tuple[bool, list[RunSpec]], nthread: int = 1, records: bool = True) -> list:
    """Run one task of the pool or of Dask: ``(batched, specs)``, a chunk of one batch group
    (one batched plant) or specs run inline one after the other; returns their results."""
    batched, specs = task
    if batched and len(specs) > 1:
        results = run_batch(specs, nthread=nthread)
    else:
        results = [run_one(s) for s in specs]
    return [_keep(r, records) for r in results]


def run_task_detached(
    task: tuple[bool, list[RunSpec]], nthread: int = 1, records: bool = True
) -> list[RunResult]:
    """:func:`run_task` for another process: the results without their specs (the caller holds
    them; a spec travels as its dict and is validated again on arrival, about 1 ms each), to
    be put back with :func:`_attach`."""
    results = run_task(task, nthread, records)
    for r in results:
        r.spec = None  # type: ignore[assignment]
    return results


def _attach(results: list[RunResult], task: tuple[bool, list[RunSpec]]) -> list[RunResult]:
    """Give the results of :func:`run_task_detached` their specs back (the task's, in order)."""
    specs = task[1]
    if len(results) != len(specs):
        raise RuntimeError(f"a task of {len(specs)} specs returned {len(results)} results")
    for r, s in zip(results, specs, strict=True):
        r.spec = s
    return results


# ------------------------------------------------------------------------------ processes
def _chunks(
    specs: list[RunSpec], n_workers: int, chunk: int = BATCH_CHUNK, inline_task: int = 1
) -> list[tuple[bool, list[RunSpec]]]:
    """Tasks for a pool of ``n_workers``: batch groups cut into chunks (about four per worker, at
    least four specs each so that results still stream, at most ``chunk``), the other specs in
    tasks of up to ``inline_task``."""
    batched, alone = _groups(specs)
    tasks: list[tuple[bool, list[RunSpec]]] = []
    per = max(1, min(inline_task, -(-len(alone) // (4 * n_workers)))) if alone else 1
    tasks += [(False, alone[i : i + per]) for i in range(0, len(alone), per)]
    for group in batched:
        size = min(chunk, max(4, -(-len(group) // (4 * n_workers))))
        tasks += [(True, c) for c in _split(group, size)]
    return tasks


def run_chunk(specs: list[RunSpec], nthread: int = 1) -> list[RunResult]:
    """Run a task of the process pool: one spec, or a chunk of one batch group."""
    return run_task((len(specs) > 1, specs), nthread)


def _processes(
    specs: list[RunSpec], workers: int | None, chunk: int, records: bool
) -> Iterator[list[RunResult]]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    if not specs:
        return
    n = min(workers or os.cpu_count() or 1, len(specs))
    pool = ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"))
    try:
        futures = {
            pool.submit(run_task_detached, task, 1, records): task
            for task in _chunks(specs, n, chunk)
        }
        for fut in as_completed(futures):
            yield _attach(fut.result(), futures[fut])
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


def _batched(
    specs: list[RunSpec], nthread: int, chunk: int, records: bool
) -> Iterator[list[RunResult]]:
    batched, alone = _groups(specs)
    for group in batched:
        for part in _split(group, chunk):
            yield [_keep(r, records) for r in run_batch(part, nthread=nthread)]
    for s in alone:
        yield [_keep(run_one(s), records)]


# ------------------------------------------------------------------------------ dask
class DaskWorkerError(RehabTwinError, RuntimeError):
    """A Dask cluster had no worker for longer than the stated timeout."""


def _n_workers(client: Any) -> int:
    try:
        return len(client.scheduler_info().get("workers", {}))
    except Exception:  # a scheduler that does not answer has no usable worker
        return 0


def _dask(
    specs: list[RunSpec], scheduler: Any, chunk: int, records: bool, worker_timeout: float
) -> Iterator[list[RunResult]]:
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
        tasks = _chunks(specs, max(1, _n_workers(client)), chunk, inline_task=DASK_INLINE_TASK)
        futures = client.map(run_task_detached, tasks, nthread=1, records=records, pure=False)
        task_of = dict(zip(futures, tasks, strict=True))
        pending = set(futures)
        alone_since: float | None = None
        while pending:
            try:  # distributed.wait raises on its timeout when nothing finished
                done, pending = wait(pending, timeout=min(1.0, worker_timeout),
                                     return_when="FIRST_COMPLETED")  # fmt: skip
            except TimeoutError:
                done = set()
            for fut in done:
                yield _attach(fut.result(), task_of[fut])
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
