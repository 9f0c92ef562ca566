"""What a sweep holds is bounded by its chunk, not by its number of cases.

Counted, not timed: the specs alive at any moment (every :class:`RunSpec` built is put in a
``weakref.WeakSet`` as it is created, and the set is read while each chunk runs), how far the
executor has read its stream of specs when the first results come back, and that the store's
rows are read back from its file.  A sweep of 4x the cases must hold no more specs than the
small one; going back to listing every spec up front (``list(specs)`` in the executor, or the
sweep's ``definition.cases()``) makes the live count grow with the cases and fails here.
"""

from __future__ import annotations

import json
import weakref

import pytest
from result_rows import rows_by_hash

from experiments import execute as ex
from experiments.cmd_sweep import run_sweep, write_summary
from experiments.execute import HELD_CHUNKS, execute, execute_chunks
from experiments.reports import csv_table, markdown_table, summary_table
from experiments.spec import RunSpec
from experiments.store import ResultStore
from experiments.sweep_def import SweepDefinition
from twin.constants import ARTICLE_TS_ASSUMED_S

DURATION_S = 0.1


@pytest.fixture
def live_specs(monkeypatch):
    """A WeakSet of every RunSpec built while the test runs."""
    alive: weakref.WeakSet = weakref.WeakSet()
    real = RunSpec.__post_init__

    def tracked(self) -> None:
        real(self)
        alive.add(self)

    monkeypatch.setattr(RunSpec, "__post_init__", tracked)
    return alive


def _peak_while_running(monkeypatch, alive, run) -> int:
    """Run ``run()``, returning the most specs alive at the start of any batched chunk."""
    import gc

    peak = [0]
    real = ex.run_batch

    def counting(group, **kw):
        gc.collect()
        peak[0] = max(peak[0], len(alive))
        return real(group, **kw)

    monkeypatch.setattr(ex, "run_batch", counting)
    run()
    return peak[0]


def _definition(n: int) -> SweepDefinition:
    return SweepDefinition(
        grid={},
        controllers=["pid"],
        mc=n,
        seed=7,
        draws={"payload.mass": "uniform:0,2", "friction.coulomb": "uniform:0.5,0.7"},
        duration=DURATION_S,
        Ts=ARTICLE_TS_ASSUMED_S,
    )


def test_a_sweep_holds_a_few_chunks_of_specs_whatever_its_cases(tmp_path, monkeypatch, live_specs):
    chunk = 4
    peaks = {}
    for n in (12, 48):
        out = tmp_path / f"n{n}"
        peaks[n] = _peak_while_running(
            monkeypatch,
            live_specs,
            lambda out=out, n=n: run_sweep(out, _definition(n), chunk=chunk, progress=False),
        )
        rows = (out / "results.jsonl").read_text().splitlines()
        assert len(rows) == n
    # the chunk running, the groups filling (HELD_CHUNKS chunks at most) and the one spec
    # being read: never the whole sweep
    bound = (HELD_CHUNKS + 2) * chunk
    assert 0 < peaks[48] <= bound, peaks
    assert peaks[48] <= peaks[12] + chunk, peaks


def test_the_executor_reads_its_specs_as_it_goes():
    """The first chunk comes back before the stream is read much beyond it."""
    read = []

    def stream(n):
        for i in range(n):
            read.append(i)
            yield RunSpec(
                controller="pid", duration=DURATION_S, twin={"payload": {"mass": 0.1 * i}}
            )

    chunks = execute_chunks(stream(40), backend="batch", chunk=4, records=False)
    first = next(chunks)
    assert len(first) == 4
    assert len(read) <= 5  # the chunk and the spec that closed it, not the 40
    rest = [r for c in chunks for r in c]
    assert len(read) == 40 and len(rest) == 36


@pytest.mark.parametrize("backend", ["inline", "batch", "processes", "dask"])
def test_a_stream_of_specs_gives_the_rows_of_the_listed_specs(backend):
    """A generator (no len: tasks sized without the total) gives the rows a list gives inline."""
    specs = [
        RunSpec(controller=c, duration=DURATION_S, twin={"driver": {"deadzone": dz}})
        for c in ("pid", "pdc")
        for dz in (0.0, 6.0, 12.0)
    ]

    expected = rows_by_hash(execute(specs, backend="inline"))
    stream = (s for s in specs)
    if backend == "dask":
        distributed = pytest.importorskip("distributed")
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                                      dashboard_address=None) as cluster:  # fmt: skip
            got = rows_by_hash(
                execute(stream, backend="dask", chunk=2, scheduler=cluster.scheduler_address)
            )
    else:
        kw = {"workers": 2} if backend == "processes" else {}
        got = rows_by_hash(execute(stream, backend=backend, chunk=2, **kw))
    assert got == expected


def test_the_store_reads_rows_back_from_its_file(tmp_path):
    """The store keeps where each row is, not the row: what it returns is what the file says,
    the later line of a hash written twice."""
    store = ResultStore(tmp_path)
    store.append({"hash": "a", "status": "ok", "x": 1})
    store.append({"hash": "b", "status": "failed", "x": 2})
    store.append({"hash": "a", "status": "ok", "x": 3})  # a re-run of a
    assert [r["x"] for r in store.iter_rows(["b", "a", "zz"])] == [2, 3]
    assert [r["hash"] for r in store.rows()] == ["a", "b"]
    again = ResultStore(tmp_path)
    assert again.rows(["a", "b"]) == store.rows(["a", "b"])
    assert again.keep_only(["a"]) == 1
    lines = [json.loads(x) for x in (tmp_path / "results.jsonl").read_text().splitlines()]
    assert lines == [{"hash": "a", "status": "ok", "x": 3}]
    assert again.rows() == lines and "b" not in again


def test_rows_written_in_one_chunk_read_back_each_its_own(tmp_path):
    """A chunk's rows go in as one write: each row is found at its own place in it."""

    class Result:  # what ResultStore.add_many reads of a RunResult
        record = None

        def __init__(self, h: str, x: int) -> None:
            self.h, self.x = h, x

        def row(self, *, case, record):
            return {"hash": self.h, "status": "ok", "x": self.x, "case": case}

    store = ResultStore(tmp_path)
    store.add_many([Result("a", 1), Result("b", 2), Result("c", 3)], [{"k": 1}, None, {"k": 3}])
    store.add_many([Result("d", 4), Result("b", 5)], [None, None])
    expected = {"a": 1, "b": 5, "c": 3, "d": 4}
    for fresh in (store, ResultStore(tmp_path)):  # in memory, and read again from the file
        assert {r["hash"]: r["x"] for r in fresh.iter_rows()} == expected
        assert [r["x"] for r in fresh.iter_rows(["d", "c", "b", "a"])] == [4, 3, 5, 1]


def test_the_summary_written_a_row_at_a_time_equals_the_whole_table(tmp_path):
    """summary.md / .csv written line by line from a re-readable source are the tables the
    list-based builders give for the same rows."""
    out = tmp_path / "s"
    definition = SweepDefinition(grid={"payload.mass": [0.0, 1.0]}, controllers=["pid", "pdc"],
                                 duration=DURATION_S, Ts=ARTICLE_TS_ASSUMED_S)  # fmt: skip
    result = run_sweep(out, definition, progress=False)
    rows = result["store"].rows(result["hashes"])
    header, cells, raw = summary_table(rows, definition.parameters)
    assert (out / "summary.md").read_text() == markdown_table(header, cells)
    assert (out / "summary.csv").read_text() == csv_table(header, raw)
    assert result["n_rows"] == 4 and result["bad"] == sum(r["status"] != "ok" for r in rows)
    again = tmp_path / "again"
    again.mkdir()
    written = write_summary(again, rows, definition.parameters)  # a list works too
    assert (again / "summary.md").read_text() == (out / "summary.md").read_text()
    assert written.n_rows == 4
