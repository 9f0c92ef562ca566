"""One executor, several backends: the same rows from each."""

from __future__ import annotations

import pytest
from result_rows import rows_by_hash as _rows

from experiments.execute import execute, run_one
from experiments.spec import RunSpec
from twin.errors import ConfigError


def _specs():
    coupled = [
        RunSpec(controller="pid", duration=1.5, twin={"payload": {"mass": m}})
        for m in (0.0, 1.5, 3.0)
    ]
    bench = [RunSpec(plant="bench", joint=j, controller="pid", duration=1.5) for j in ("q1", "q12")]
    return [
        *coupled,
        *bench,
        RunSpec(plant="ts", joint="q12", controller="pdc", duration=1.5),
        *(RunSpec(controller="pdc", duration=1.0, twin={"payload": {"mass": m}}) for m in (0, 1.5)),
    ]


@pytest.fixture(scope="module")
def inline_rows():
    return _rows(execute(_specs(), backend="inline"))


def test_inline_rows_are_complete(inline_rows):
    assert len(inline_rows) == len(_specs())
    assert all(r["status"] == "ok" for r in inline_rows.values())


@pytest.mark.slow
def test_dask_takes_an_address_a_client_and_the_cli_flag(inline_rows, tmp_path):
    """The scheduler as an address or a started client, and ``--scheduler`` on the command line
    (which selects the dask backend); their rows are the inline rows (every backend's records:
    tests/test_determinism.py)."""
    distributed = pytest.importorskip("distributed")
    import json

    from experiments.cli import main

    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        specs = _specs()[:2]
        with distributed.Client(cluster) as client:  # a started client is accepted too
            assert _rows(execute(specs, backend="dask", scheduler=client)) == {
                s.hash: inline_rows[s.hash] for s in specs
            }
        rows = {}
        for name, extra in (("dask", ["--scheduler", address]), ("inline", [])):
            out = tmp_path / name
            argv = [
                "sweep",
                "--out",
                str(out),
                "--grid",
                "payload.mass=0,1.5",
                "--duration",
                "1.0",
                "--no-progress",
                *extra,
            ]
            assert main(argv) == 0
            lines = (out / "results.jsonl").read_text().splitlines()
            rows[name] = {r["hash"]: r | {"wall_s": None} for r in map(json.loads, lines)}
            if extra:
                assert json.loads((out / "sweep.json").read_text())["backend"] == "dask"
        assert rows["dask"] == rows["inline"]


def test_build_failure_is_a_failed_row_and_bad_backends_are_refused():
    bad = RunSpec(controller="pid", Ts=0.0123, duration=1.0)  # not a multiple of 0.5 ms
    result = run_one(bad)
    assert result.status == "failed" and "whole multiple" in result.reason
    assert result.record is None
    with pytest.raises(ConfigError, match="valid backends"):
        list(execute([bad], backend="gpu"))
    with pytest.raises(ConfigError, match="scheduler"):
        list(execute([bad], backend="dask"))
