"""Chunked batch groups: bounded plants, rows streamed per chunk, Ctrl-C keeps finished chunks."""

from __future__ import annotations

import json

import pytest
from result_rows import rows_by_hash as _rows

from experiments import execute as ex
from experiments.cmd_sweep import run_sweep
from experiments.execute import _chunks, execute, execute_chunks
from experiments.spec import RunSpec
from experiments.sweep_def import SweepDefinition
from twin.constants import ARTICLE_TS_ASSUMED_S as TS
from twin.errors import ConfigError


def _specs(n: int, duration: float = 0.4) -> list[RunSpec]:
    return [
        RunSpec(controller="pid", duration=duration, twin={"payload": {"mass": 0.3 * i}})
        for i in range(n)
    ]


def test_a_group_runs_in_chunks_as_its_specs_come_in() -> None:
    """One batch group: chunks of ``size`` in stream order, the rest last; specs without a
    batch (the TS plant) in inline tasks; a group of one runs inline."""
    specs = _specs(10) + [RunSpec(plant="ts", joint="q1", controller="pdc", duration=0.4)] * 3
    tasks = list(ex._tasks(specs, 4, inline_task=2))
    batched = [t for b, t in tasks if b]
    assert [len(t) for t in batched] == [4, 4, 2]
    assert [s for t in batched for s in t] == specs[:10]  # order kept
    assert [len(t) for b, t in tasks if not b] == [2, 1]
    assert list(ex._tasks(_specs(1), 4)) == [(False, _specs(1))]


def test_pool_and_dask_tasks_are_bounded_batches() -> None:
    specs = _specs(40) + [RunSpec(plant="ts", joint="q1", controller="pdc", duration=0.4)] * 5
    tasks = list(_chunks(specs, n_workers=2, chunk=8, inline_task=16))
    batched = [t for b, t in tasks if b]
    assert all(len(t) <= 8 for t in batched) and sum(map(len, batched)) == 40
    alone = [t for b, t in tasks if not b]
    assert sum(map(len, alone)) == 5 and len(alone) <= 5


def test_chunked_batch_backend_gives_the_inline_rows_and_bounds_each_plant(monkeypatch) -> None:
    specs = _specs(5)
    sizes = []
    real = ex.run_batch

    def spy(group, **kw):
        sizes.append(len(group))
        return real(group, **kw)

    monkeypatch.setattr(ex, "run_batch", spy)
    chunks = list(execute_chunks(specs, backend="batch", chunk=2))
    assert sizes == [2, 2]  # a plant as soon as two have come in; the fifth alone, inline
    assert [len(c) for c in chunks] == [2, 2, 1]
    assert _rows(r for c in chunks for r in c) == _rows(execute(specs, backend="inline"))


def test_records_dropped_unless_asked() -> None:
    specs = _specs(2)
    assert all(r.record is None for r in execute(specs, backend="batch", records=False))
    assert all(r.record is not None for r in execute(specs, backend="batch"))


@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_bad_chunk_refused(bad) -> None:
    with pytest.raises(ConfigError, match="chunk"):
        execute_chunks(_specs(1), backend="batch", chunk=bad)


def test_interrupt_keeps_the_finished_chunks(tmp_path, monkeypatch) -> None:
    """Ctrl-C during the third chunk: the two finished chunks are in the store, one write each,
    status interrupted with their count; the re-run computes only the rest."""
    definition = SweepDefinition(
        grid={"payload.mass": [0.3 * i for i in range(6)]}, controllers=["pid"], duration=0.4, Ts=TS
    )
    calls = []
    real = ex.run_batch

    def interrupting(group, **kw):
        calls.append(len(group))
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(group, **kw)

    monkeypatch.setattr(ex, "run_batch", interrupting)
    out = tmp_path / "s"
    with pytest.raises(KeyboardInterrupt):
        run_sweep(out, definition, chunk=2, progress=False)
    lines = (out / "results.jsonl").read_text().splitlines()
    assert len(lines) == 4
    status = json.loads((out / "status.json").read_text())
    assert status["status"] == "interrupted" and status["done"] == 4 and status["total"] == 6
    monkeypatch.setattr(ex, "run_batch", real)
    again = run_sweep(out, definition, chunk=2, progress=False)
    assert again["computed"] == 2 and again["skipped"] == 4
    assert len((out / "results.jsonl").read_text().splitlines()) == 6


def test_a_worker_imports_nothing_heavy_before_its_first_case() -> None:
    """What a pool or Dask worker imports to take a task (run_task) stays light: no numba,
    scipy, matplotlib, python-control or distributed until a case needs them."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import experiments.execute\n"
        "from experiments.spec import RunSpec\n"
        "heavy = ('numba', 'scipy', 'matplotlib', 'control', 'distributed')\n"
        "print(sorted(m for m in heavy if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_a_group_starts_with_a_small_first_chunk() -> None:
    """First task ``first`` specs, then ``size`` each: 2, 8, 8, then the 7 left (2 + 8 + 8 + 7
    = 25), in stream order."""
    specs = _specs(25)
    tasks = list(ex._tasks(specs, 8, first=2))
    assert [len(t) for _, t in tasks] == [2, 8, 8, 7]
    assert all(b for b, _ in tasks)
    assert [s for _, t in tasks for s in t] == specs


def test_progress_moves_within_a_chunk() -> None:
    """One batched plant of 3 twins, n ticks (0.4 s at the assumed Ts: 16): the report after tick
    k is 3 k / n cases, every tick, all before the chunk's results come back."""
    seen: list[float] = []
    chunks = execute_chunks(_specs(3), backend="batch", first_chunk=3, progress=seen.append)
    first = next(iter(chunks))
    assert len(first) == 3
    n = round(0.4 / TS)
    assert seen == [3 * k / n for k in range(1, n + 1)]


@pytest.mark.parametrize("backend", ["processes", "dask"])
def test_pool_and_dask_progress_moves_within_a_chunk(backend, monkeypatch) -> None:
    """One task of 3 twins on one worker (another process, or a Dask worker): its ticks come
    back while it runs (reports strictly between 0 and 3 cases before its results), not only
    when it is done."""
    monkeypatch.setattr(ex, "REPORT_EVERY_S", 0.0)  # every tick reports (taken at submit)
    seen: list[float] = []
    kw = {"chunk": 3, "first_chunk": 3, "progress": seen.append}
    specs = _specs(3, duration=6.0)  # 240 ticks: the task outlasts a look at the reports
    if backend == "processes":
        chunks = execute_chunks(specs, backend="processes", workers=1, **kw)
        first, before = next(iter(chunks)), list(seen)
        chunks.close()  # type: ignore[attr-defined]
    else:
        distributed = pytest.importorskip("distributed")
        with distributed.LocalCluster(
            n_workers=1,
            processes=False,
            threads_per_worker=1,
            dashboard_address="127.0.0.1:0",  # in-process (inproc://): the HTTP server local
        ) as cluster:
            chunks = execute_chunks(specs, backend="dask", scheduler=cluster, **kw)
            first, before = next(iter(chunks)), list(seen)
            chunks.close()  # type: ignore[attr-defined]
    assert len(first) == 3
    assert any(0.0 < x < 3.0 for x in before), before


def test_first_rows_written_before_the_big_chunks_and_kept_on_interrupt(
    tmp_path, monkeypatch
) -> None:
    """chunk = 4 but the first plant has 2 twins: its rows are in the store before the second
    plant starts; a Ctrl-C in the middle of the second (after some ticks) keeps them."""
    definition = SweepDefinition(
        grid={"payload.mass": [0.3 * i for i in range(6)]}, controllers=["pid"], duration=0.4, Ts=TS
    )
    monkeypatch.setattr(ex, "FIRST_CHUNK", 2)
    out = tmp_path / "s"
    rows_at_start: list[int] = []
    real = ex.run_batch

    def interrupting(group, **kw):
        rows = out / "results.jsonl"
        rows_at_start.append(len(rows.read_text().splitlines()) if rows.exists() else 0)
        if len(rows_at_start) == 2:
            kw["progress"](1.5)  # the bar moved within this chunk
            raise KeyboardInterrupt
        return real(group, **kw)

    monkeypatch.setattr(ex, "run_batch", interrupting)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(out, definition, chunk=4, progress=True)
    assert rows_at_start == [0, 2]
    assert len((out / "results.jsonl").read_text().splitlines()) == 2
    status = json.loads((out / "status.json").read_text())
    assert status["status"] == "interrupted" and status["done"] == 2
