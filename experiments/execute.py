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
    ``chunk`` specs as several plants one after the other (a plant as soon as ``chunk`` specs of
    its group have come in, the rest at the end); everything else runs inline.  MuJoCo's batch
    is bit-identical to one ``MjData`` per twin, so the rows equal the inline rows; a chunk in
    which any twin fails is re-run inline, so each case gets its own status and record.
``dask``
    A Dask distributed cluster: ``scheduler`` is a scheduler address (``tcp://host:8786``), a
    ``distributed.Client`` or a started ``LocalCluster``.  Workers need this package installed.
    A task is a batch of cases, not one: a chunk of a batch group (run as one batched plant), or
    up to 16 other specs run inline one after the other (about four tasks per worker).

Chunks bound the memory whatever the number of cases: the specs are read from their iterable
as the run goes (a generator is never listed; what waits is a few chunks: :func:`_tasks`), a
chunk's plant, controller and records live only while it runs, and the chunks set how often
results arrive (a group's first chunk is small, :data:`FIRST_CHUNK`, the next ones ``chunk``,
so the first rows come in seconds; on every backend a progress report moves within a chunk, from
the ticks done, :data:`Progress`): :func:`execute_chunks` yields
the results of each finished task together (a sweep writes them to its store in one write),
and :func:`execute` one by one.  With
``records=False`` the records are dropped as soon as a task is scored (in the worker, for the
pool and Dask: nothing large travels back).

Every backend gives the same rows (tested); a result's ``wall_s`` is the time of its case (for a
batched group, the chunk's time divided among its twins).
"""

from __future__ import annotations

import itertools
import math
import multiprocessing
import os
import queue
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator, Sized
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from experiments.assemble import assemble
from experiments.scoring import FAILURES, RunResult, drive, evaluate, failed_result
from experiments.self_calibration import calibrate_specs
from experiments.spec import RunSpec
from twin.batch import split_record
from twin.config import ConfigError
from twin.errors import RehabTwinError

__all__ = [
    "BACKENDS",
    "BATCH_CHUNK",
    "DASK_WORKER_TIMEOUT_S",
    "DaskWorkerError",
    "TaskTicks",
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

#: Twins in the first batched plant of each group; the next plants are full chunks (256): the
#: first rows come in a few seconds, not after a whole chunk (a 256-twin chunk of the two-lap
#: robustness case takes about a minute).  One small plant only: small plants cost CPU (a
#: plant's per-tick overhead and its C threads' waits are shared by fewer twins; a ramp 8, 16,
#: 32 ... cost 1.7x the CPU of one 64-twin plant on ``--preset robustness --mc 64``).  A twin's
#: numbers do not depend on the plant it runs in (MuJoCo's batch is bit-identical per twin), so
#: this changes only when rows arrive.
FIRST_CHUNK: int = 8

#: Most specs of a Dask task that are not batchable (run inline one after the other).
DASK_INLINE_TASK: int = 16

#: Most specs waiting in batch groups still filling, in chunks (all groups together): beyond it
#: the fullest group runs as it stands (:func:`_tasks`).
HELD_CHUNKS: int = 4

#: Tasks in flight per worker of the pool and Dask backends (one running, the next ones
#: queued): the specs a run holds are bounded by them, not by the number of cases.
TASKS_IN_FLIGHT: int = 2


#: A progress report: called with the cases' worth of work done so far in the tasks whose
#: results are not yielded yet (a float: ticks done / ticks of the run x twins, summed over
#: those tasks; one task at a time on the inline and batch backends, every task in flight on the
#: pool and Dask backends).
Progress = Callable[[float], None]

#: Seconds between two progress reports of a task running in another process (a pool or Dask
#: worker): the bar moves within a chunk without a message per tick.
REPORT_EVERY_S: float = 0.25
#: Least seconds between two looks of the pool and Dask backends at their workers' reports.
POLL_S: float = 0.1


def run_one(spec: RunSpec, progress: Progress | None = None) -> RunResult:
    """Run one spec; every expected failure (also while building) becomes a ``failed`` result.
    ``progress`` is called after every tick (:data:`Progress`)."""
    t0 = time.perf_counter()
    try:
        calibrate_specs(spec)  # a calibrate spec: its start-up calibration, told to it
        loop = assemble(spec)
    except (RehabTwinError, FloatingPointError) as exc:
        return failed_result(spec, exc, time.perf_counter() - t0)
    on_tick = None if progress is None else _per_tick(loop, progress, 1)
    return drive(spec, loop, t0, on_tick=on_tick)


def _after(progress: Progress, done: int) -> Progress:
    """``progress`` of a task whose first ``done`` specs are finished (one spec reports)."""
    return lambda cases: progress(done + cases)


def _per_tick(loop: Any, progress: Progress, n_specs: int) -> Callable[[int], None]:
    """The loop's ``on_tick``: ``n_specs x ticks done / ticks`` to ``progress``."""
    n = loop.n
    return lambda k: progress(n_specs * k / n)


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
    total: int | None = None,
    first_chunk: int | None = None,
) -> Iterator[RunResult]:
    """Run every spec on ``backend`` and yield each :class:`RunResult` as it finishes.

    Parameters
    ----------
    specs : iterable of RunSpec
        Consumed lazily, a window at a time (a generator is never listed): see
        :func:`execute_chunks`.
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
    total : int, optional
        The number of specs, when ``specs`` has no ``len`` (a generator): sizes the tasks of
        the pool and Dask backends (about four per worker).
    first_chunk : int, optional
        Twins in the first batched plant of each batch group; the next ones hold ``chunk``
        (default :data:`FIRST_CHUNK`).

    Raises
    ------
    ConfigError
        On an unknown backend, a scheduler given to another backend, or a bad ``workers`` /
        ``chunk``.
    """
    chunks = execute_chunks(
        specs,
        backend=backend,
        workers=workers,
        nthread=nthread,
        scheduler=scheduler,
        chunk=chunk,
        records=records,
        worker_timeout=worker_timeout,
        total=total,
        first_chunk=first_chunk,
    )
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
    total: int | None = None,
    first_chunk: int | None = None,
    progress: Progress | None = None,
) -> Iterator[list[RunResult]]:
    """As :func:`execute`, yielding the results of each finished task together (one list per
    batched chunk, per group of inline specs of a Dask task, or per single spec).

    ``progress`` is called with the cases' worth done in the tasks not yielded yet
    (:data:`Progress`), so a progress bar moves within a chunk: on the inline and batch
    backends after every control tick of the task that is running, on the pool and Dask
    backends as their workers report the ticks of the tasks in flight (every
    :data:`REPORT_EVERY_S` s, :class:`TaskTicks`); each backend's first tasks are small
    (``first_chunk``), so the first results come early too.

    ``specs`` is read as the run goes: the specs of a batch group wait until ``chunk`` of them
    are in (one batched plant), at most :data:`HELD_CHUNKS` chunks' worth in all groups still
    filling (beyond it the fullest one runs as it stands), and the pool and Dask backends keep
    a few tasks per worker in flight, taking the next specs as tasks finish.  So what is held
    is bounded by ``chunk``, not by the number of specs.  The arguments are checked before
    anything runs (a bad one raises here, not on iteration).
    """

    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; valid backends: {list(BACKENDS)}")
    if scheduler is not None and backend != "dask":
        raise ConfigError(f"a scheduler is for the dask backend, not {backend!r}")
    if workers is not None and (int(workers) != workers or workers < 1):
        raise ConfigError(f"workers must be a positive integer, got {workers!r}")
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ConfigError(f"chunk (twins per batched plant) must be an integer >= 1, got {chunk!r}")
    if first_chunk is None:
        first_chunk = FIRST_CHUNK
    if isinstance(first_chunk, bool) or not isinstance(first_chunk, int) or first_chunk < 1:
        raise ConfigError(
            f"first_chunk (twins in a group's first batched plant) must be an integer >= 1, "
            f"got {first_chunk!r}"
        )
    first_chunk = min(first_chunk, chunk)
    if total is None and isinstance(specs, Sized):
        total = len(specs)
    if backend == "inline":
        return ([_keep(run_one(s, progress), records)] for s in specs)
    if backend == "processes":
        return _processes(specs, workers, chunk, records, total, first_chunk, progress)
    if backend == "batch":
        return _batched(specs, nthread, chunk, records, first_chunk, progress)
    if scheduler is None:
        raise ConfigError("the dask backend needs a scheduler address (tcp://host:port)")
    if worker_timeout is not None and not (worker_timeout > 0 and math.isfinite(worker_timeout)):
        raise ConfigError(f"worker_timeout must be a positive number of s, got {worker_timeout!r}")
    return _dask(
        specs,
        scheduler,
        chunk,
        records,
        DASK_WORKER_TIMEOUT_S if worker_timeout is None else worker_timeout,
        total,
        first_chunk,
        progress,
    )


def _keep(result: RunResult, records: bool) -> RunResult:
    if not records:
        result.record = None
    return result


def _tasks(
    specs: Iterable[RunSpec],
    size: int,
    *,
    inline_task: int = 1,
    held: int | None = None,
    first: int | None = None,
) -> Iterator[tuple[bool, list[RunSpec]]]:
    """Tasks ``(batched, specs)`` from a stream of specs, as the stream goes.

    The specs of one batch group (:attr:`RunSpec.batch_key`) are collected until its next
    task's size is reached (one batched task): ``first`` specs for the group's first task
    (default ``size``; at most ``size``), ``size`` for each next one; the other specs go
    in tasks of up to ``inline_task``; at the end
    of the stream the groups still filling run as they stand (a group of one inline).  At most
    ``held`` specs (default :data:`HELD_CHUNKS` x ``size``) wait in groups still filling: beyond
    it the fullest group runs as it stands, so what waits is bounded whatever the number of
    specs or of groups.
    """
    held = HELD_CHUNKS * size if held is None else held
    groups: dict[Any, list[RunSpec]] = {}
    target: dict[Any, int] = {}  # each group's next task size (the ramp)
    alone: list[RunSpec] = []
    waiting = 0
    for s in specs:
        key = s.batch_key
        if key is None:
            alone.append(s)
            if len(alone) >= inline_task:
                yield False, alone
                alone = []
            continue
        group = groups.setdefault(key, [])
        group.append(s)
        waiting += 1
        want = target.setdefault(key, min(size, size if first is None else max(1, first)))
        if len(group) >= want:
            del groups[key]
            target[key] = size
            waiting -= len(group)
            yield len(group) > 1, group
        elif waiting > held:
            fullest = max(groups, key=lambda k: len(groups[k]))
            group = groups.pop(fullest)
            target[fullest] = size
            waiting -= len(group)
            yield len(group) > 1, group
    for group in groups.values():
        yield len(group) > 1, group
    if alone:
        yield False, alone


def run_task(
    task: tuple[bool, list[RunSpec]],
    nthread: int = 1,
    records: bool = True,
    progress: Progress | None = None,
) -> list:
    """Run one task of the pool or of Dask: ``(batched, specs)``, a chunk of one batch group
    (one batched plant) or specs run inline one after the other; returns their results.
    ``progress``: the cases' worth of the task done, after every tick (:data:`Progress`)."""
    batched, specs = task
    if batched and len(specs) > 1:
        if progress is None:
            results = run_batch(specs, nthread=nthread)
        else:
            results = run_batch(specs, nthread=nthread, progress=progress)
    elif progress is None:
        results = [run_one(s) for s in specs]
    else:
        results = [run_one(s, _after(progress, i)) for i, s in enumerate(specs)]
    return [_keep(r, records) for r in results]


def run_task_detached(
    task: tuple[bool, list[RunSpec]],
    nthread: int = 1,
    records: bool = True,
    ticks: Progress | None = None,
) -> list[RunResult]:
    """:func:`run_task` for another process: the results without their specs (the caller holds
    them; a spec travels as its dict and is validated again on arrival, about 1 ms each), to
    be put back with :func:`_attach`.  ``ticks``: the task's progress report back to the caller
    (:class:`TaskTicks`), None: none."""
    results = run_task(task, nthread, records, ticks)
    for r in results:
        r.spec = None
    return results


def _attach(results: list[RunResult], task: tuple[bool, list[RunSpec]]) -> list[RunResult]:
    """Give the results of :func:`run_task_detached` their specs back (the task's, in order)."""
    specs = task[1]
    if len(results) != len(specs):
        raise RuntimeError(f"a task of {len(specs)} specs returned {len(results)} results")
    for r, s in zip(results, specs, strict=True):
        r.spec = s
    return results


# ------------------------------------------------------------------ ticks of other processes
#: The pool worker's channel back to the parent (set by :func:`_init_pool_worker`), None
#: elsewhere.
_POOL_TICKS: Any = None


def _init_pool_worker(channel: Any) -> None:
    """Pool initializer: the queue a worker's :class:`TaskTicks` report on (None: no report)."""
    global _POOL_TICKS
    _POOL_TICKS = channel


class TaskTicks:
    """A task's progress report from a worker (picklable; :data:`Progress`): ``(task, cases
    done)`` back to the process that submitted it, at most every :data:`REPORT_EVERY_S` s.

    Parameters
    ----------
    task : int
        The task's number in its run.
    topic : str or None
        None: a process-pool worker, reporting on the queue its initializer was handed; else a
        Dask worker, reporting as an event of this topic (``Worker.log_event``), which the
        client is subscribed to.
    every : float
        Least seconds between two reports (default :data:`REPORT_EVERY_S` of the submitting
        process).
    """

    def __init__(self, task: int, topic: str | None = None, every: float | None = None) -> None:
        self.task = task
        self.topic = topic
        self.every = REPORT_EVERY_S if every is None else every
        self._last = -math.inf

    def __call__(self, cases: float) -> None:
        now = time.monotonic()
        if now - self._last < self.every:
            return
        self._last = now
        if self.topic is None:
            if _POOL_TICKS is not None:
                _POOL_TICKS.put((self.task, float(cases)))
            return
        from distributed import get_worker

        get_worker().log_event(self.topic, (self.task, float(cases)))


class _InFlight:
    """The cases' worth done in each task in flight, as its worker reports it (from any thread:
    a Dask client's event handler), summed into one :data:`Progress` report by the thread that
    runs the backend's loop."""

    def __init__(self, progress: Progress) -> None:
        self.progress = progress
        self._done: dict[int, float] = {}
        self._lock = threading.Lock()
        self._shown = 0.0

    def tick(self, task: int, cases: float) -> None:
        """Task ``task`` has ``cases`` cases' worth done (a report of its worker)."""
        with self._lock:
            if task in self._done:
                self._done[task] = max(self._done[task], cases)

    def start(self, task: int) -> None:
        """Task ``task`` was submitted."""
        with self._lock:
            self._done[task] = 0.0

    def finish(self, task: int) -> None:
        """Task ``task``'s results are in (its reports no longer count)."""
        with self._lock:
            self._done.pop(task, None)

    def drain(self, channel: Any) -> None:
        """Take every report waiting on a pool's queue."""
        while True:
            try:
                task, cases = channel.get_nowait()
            except (queue.Empty, OSError, ValueError):
                return
            self.tick(task, cases)

    def report(self) -> None:
        """Call the progress report with the sum, when it changed."""
        with self._lock:
            total = sum(self._done.values())
        if total != self._shown:
            self._shown = total
            self.progress(total)


# ------------------------------------------------------------------------------ processes
def _chunks(
    specs: Iterable[RunSpec],
    n_workers: int,
    chunk: int = BATCH_CHUNK,
    inline_task: int = 1,
    total: int | None = None,
    first: int | None = None,
) -> Iterator[tuple[bool, list[RunSpec]]]:
    """Tasks for a pool of ``n_workers``, as ``specs`` stream in (:func:`_tasks`): batch groups
    in chunks of about ``total / (4 n_workers)`` specs (about four tasks per worker; at least
    four specs, so that results still stream; at most ``chunk``), the first ones of each group
    smaller (``first``), the other specs in tasks of up to ``inline_task``.
    ``total`` defaults to ``len(specs)``; unknown, chunks are ``chunk`` specs."""
    if total is None and isinstance(specs, Sized):
        total = len(specs)
    quarter = -(-total // (4 * n_workers)) if total else chunk
    size = min(chunk, max(4, quarter))
    per = max(1, min(inline_task, quarter))
    return _tasks(specs, size, inline_task=per, first=first)


def _processes(
    specs: Iterable[RunSpec],
    workers: int | None,
    chunk: int,
    records: bool,
    total: int | None,
    first_chunk: int,
    progress: Progress | None = None,
) -> Iterator[list[RunResult]]:

    stream = iter(specs)
    first = next(stream, None)
    if first is None:
        return
    n = workers or os.cpu_count() or 1
    if total is not None:
        n = max(1, min(n, total))
    tasks = _chunks(itertools.chain([first], stream), n, chunk, total=total, first=first_chunk)
    context = multiprocessing.get_context("spawn")
    channel = None if progress is None else context.Queue()
    flight = None if progress is None else _InFlight(progress)
    pool = ProcessPoolExecutor(
        max_workers=n,
        mp_context=context,
        initializer=_init_pool_worker,
        initargs=(channel,),
    )
    inflight: dict[Future[list[RunResult]], tuple[int, tuple[bool, list[RunSpec]]]] = {}
    numbers = itertools.count()
    try:
        while True:
            while len(inflight) < TASKS_IN_FLIGHT * n:  # the next tasks, as workers free up
                task = next(tasks, None)
                if task is None:
                    break
                number = next(numbers)
                ticks = None if flight is None else TaskTicks(number)
                if flight is not None:
                    flight.start(number)
                inflight[pool.submit(run_task_detached, task, 1, records, ticks)] = (number, task)
            if not inflight:
                return
            poll = None if flight is None else max(REPORT_EVERY_S, POLL_S)
            done, _ = wait(inflight, timeout=poll, return_when=FIRST_COMPLETED)
            if flight is not None:
                flight.drain(channel)
                for fut in done:
                    flight.finish(inflight[fut][0])
                flight.report()
            for fut in done:
                yield _attach(fut.result(), inflight.pop(fut)[1])
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        if channel is not None:
            channel.close()
            channel.cancel_join_thread()


# ------------------------------------------------------------------------------ batch
def run_batch(
    specs: list[RunSpec], *, nthread: int = 0, progress: Progress | None = None
) -> list[RunResult]:
    """Run specs of one batch group as the twins of one :class:`twin.batch.BatchedPlant`.

    A failure of any twin (a MuJoCo warning, a non-finite state) re-runs the group inline.
    ``progress``: the cases' worth done, after every tick (:data:`Progress`).
    The loop comes from the one assembly (:func:`experiments.assemble.assemble`): every twin's
    controller is told the twin its spec says (per twin, :meth:`RunSpec.told_config`).
    """

    t0 = time.perf_counter()
    try:
        calibrate_specs(specs)  # calibrate specs: their start-up calibrations, told to them
        loop = assemble(specs, nthread=nthread)
        if progress is None:
            record = loop.run()
        else:
            record = loop.run(on_tick=_per_tick(loop, progress, len(specs)))
    except FAILURES:
        if progress is None:
            return [run_one(s) for s in specs]
        return [run_one(s, _after(progress, i)) for i, s in enumerate(specs)]
    records = split_record(record, len(specs))
    wall = (time.perf_counter() - t0) / len(specs)
    out = []
    for s, rec in zip(specs, records, strict=True):
        rec.meta.pop("batch_size", None)
        out.append(evaluate(s, rec, wall_s=wall))
    return out


def _batched(
    specs: Iterable[RunSpec],
    nthread: int,
    chunk: int,
    records: bool,
    first_chunk: int,
    progress: Progress | None,
) -> Iterator[list[RunResult]]:
    for task in _tasks(specs, chunk, first=first_chunk):
        yield run_task(task, nthread, records, progress)


# ------------------------------------------------------------------------------ dask
class DaskWorkerError(RehabTwinError, RuntimeError):
    """A Dask cluster had no worker for longer than the stated timeout."""


def _n_workers(client: Any) -> int:
    try:
        return len(client.scheduler_info().get("workers", {}))
    except Exception:  # a scheduler that does not answer has no usable worker
        return 0


def _dask(
    specs: Iterable[RunSpec],
    scheduler: Any,
    chunk: int,
    records: bool,
    worker_timeout: float,
    total: int | None,
    first_chunk: int,
    progress: Progress | None = None,
) -> Iterator[list[RunResult]]:
    from distributed import Client, wait

    own = not isinstance(scheduler, Client)
    client = Client(scheduler, timeout=worker_timeout) if own else scheduler
    address = getattr(client.scheduler, "address", scheduler)
    flight = None if progress is None else _InFlight(progress)
    topic = f"rehabtwin-ticks-{uuid.uuid4().hex}"  # this run's progress events
    if flight is not None:
        client.subscribe_topic(topic, lambda event: flight.tick(*event[1]))

    def no_workers(since: float) -> DaskWorkerError:
        return DaskWorkerError(
            f"no Dask worker connected to the scheduler {address} for {worker_timeout:g} s "
            f"(since {time.monotonic() - since:.0f} s ago); start workers (dask worker "
            f"{address}) and re-run: finished cases are kept"
        )

    task_of: dict[Any, tuple[int, tuple[bool, list[RunSpec]]]] = {}
    numbers = itertools.count()
    try:
        stream = iter(specs)
        first = next(stream, None)
        if first is None:
            return
        try:
            client.wait_for_workers(1, timeout=worker_timeout)
        except TimeoutError:
            raise no_workers(time.monotonic() - worker_timeout) from None
        n_workers = max(1, _n_workers(client))
        tasks = _chunks(
            itertools.chain([first], stream),
            n_workers,
            chunk,
            inline_task=DASK_INLINE_TASK,
            total=total,
            first=first_chunk,
        )
        more = True
        alone_since: float | None = None
        while True:
            while more and len(task_of) < TASKS_IN_FLIGHT * n_workers:  # the next tasks
                task = next(tasks, None)
                if task is None:
                    more = False
                    break
                number = next(numbers)
                ticks = None if flight is None else TaskTicks(number, topic)
                if flight is not None:
                    flight.start(number)
                fut = client.submit(
                    run_task_detached, task, nthread=1, records=records, ticks=ticks, pure=False
                )
                task_of[fut] = (number, task)
            if not task_of:
                return
            poll = min(1.0 if flight is None else max(REPORT_EVERY_S, POLL_S), worker_timeout)
            try:  # distributed.wait raises on its timeout when nothing finished
                done, _ = wait(list(task_of), timeout=poll, return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = set()
            if flight is not None:
                for fut in done:
                    flight.finish(task_of[fut][0])
                flight.report()
            for fut in done:
                yield _attach(fut.result(), task_of.pop(fut)[1])
            workers_now = _n_workers(client)
            n_workers = max(1, workers_now)  # workers that join get tasks too
            if done or workers_now > 0:
                alone_since = None
            elif alone_since is None:
                alone_since = time.monotonic()
            elif time.monotonic() - alone_since > worker_timeout:
                raise no_workers(alone_since)
    finally:
        for fut in task_of:
            fut.cancel()
        if flight is not None:
            client.unsubscribe_topic(topic)
        if own:
            client.close()
