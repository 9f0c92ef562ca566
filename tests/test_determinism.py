"""One determinism test: the same specs (and seeds) give identical records on every backend and
on a repeated run, over every kind of run parameter.

Every backend builds its loops in :mod:`experiments.assemble` on the one plant class
(:class:`twin.batch.BatchedPlant`; a single run is a batch of one): ``inline`` runs each spec
alone, ``batch`` the specs of one :attr:`~experiments.spec.RunSpec.batch_key` as the twins of one
plant, ``processes`` and ``dask`` chunks of them in workers.  The cases vary every parameter a
spec carries, each kind where a backend could mix twins up: the payload, every twin section
(motor, friction, driver, encoder), what the controller is told (``controller_twin``), the
sensing and command path (encoder noise with its seed, duty resolution, delay, jitter), every
controller, every fault kind with the supervisor (category-0 and category-1 stops), the
patient's arm (profiles, strength, seed, its faults), the compliant mode (both force sources),
the bench and the TS model.  The comparison is of every record channel, bit for bit, and of the
result rows less their wall time.  The test can fail: the cases differ from each other (checked),
and any twin given another's value, seed or state changes a channel.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from typing import Any

import numpy as np
import pytest
from result_rows import rows_by_hash

from experiments.execute import execute
from experiments.registry import CONTROLLERS
from experiments.spec import RunSpec
from twin.faults import FAULT_KINDS

D = 0.6  # s per run: 30 ticks


def _faults(n: int, kind: str, extra: dict[str, Any]) -> dict[str, Any]:
    return {"kind": kind, "start": 0.2 + 0.0037 * n, **extra}


#: Per robot fault kind: its parameters (the patient's kinds need the arm: below).
ROBOT_FAULTS: dict[str, dict[str, Any]] = {
    "encoder_frozen": {"joint": "q1"},
    "encoder_jump": {"joint": "q12"},
    "encoder_noise": {"joint": "q1", "duration": 0.2},
    "encoder_sign": {"joint": "q12"},
    "driver_stuck": {"joint": "q1"},
    "phase_open": {"joint": "q12"},
    "winding_short": {"joint": "q1"},
    "supply_sag": {},
    "supply_loss": {"duration": 0.1},
    "overrun": {},
    "payload_drop": {},
}
#: Every section of the twin varied (values only, or a new structure: own batch groups).
SECTIONS: list[dict[str, Any]] = [
    {"payload": {"mass": 2.5}},
    {
        "motor": {
            "resistance": 3.0,
            "gear_ratio": 40.0,
            "rotor_inertia": 7e-5,
            "motor_constant": 0.05,
            "inductance": 4e-4,
            "thermal_resistance": 3.0,
            "thermal_timeconst": 40.0,
            "tempcoef": 0.004,
            "ambient_temperature": 35.0,
        }
    },
    {
        "friction": {
            "coulomb": 0.4,
            "static": 0.5,
            "stribeck": 0.2,
            "viscous": 0.2,
            "bristle_stiffness": 900.0,
            "bristle_damping": 2.0,
        }
    },
    {"driver": {"supply_voltage": 12.0, "deadzone": 20.0}, "encoder": {"counts_per_rev": 1000}},
]
#: The sensing and command path, each with its seed.
SENSING: list[tuple[dict[str, Any], int]] = [
    ({"encoder": {"noise_counts": 0.0}, "timing": {"delay": 0.0, "jitter": 0.0}}, 0),
    ({"encoder": {"noise_counts": 2.0}, "driver": {"pwm_resolution": 4.0}}, 5),
    ({"timing": {"delay": 0.004, "jitter": 0.002}, "payload": {"mass": 1.0}}, 9),
]


def _specs() -> dict[str, list[RunSpec]]:
    """The cases, by parameter kind."""
    pid = dict(controller="pid", duration=D)
    kinds: dict[str, list[RunSpec]] = {
        "controller": [
            RunSpec(controller=name, duration=D, twin={"payload": {"mass": 1.5}})
            for name, e in CONTROLLERS.items()
            if e.batchable
        ],
        "payload": [RunSpec(**pid, twin={"payload": {"mass": m}}) for m in (0.0, 3.0)],
        "twin config": [RunSpec(**pid, twin=t) for t in SECTIONS],
        "controller_twin": [
            RunSpec(
                controller=c,
                duration=D,
                twin={"driver": {"deadzone": 0.0}},
                controller_twin={"driver": {"deadzone": 6.0}},
            )
            for c in ("pid", "pdc")
        ],
        "sensing": [RunSpec(**pid, twin=t, seed=s) for t, s in SENSING],
        "faults": [
            RunSpec(
                **pid,
                twin={"payload": {"mass": 1.5}},
                supervisor={},
                seed=n,
                faults=[_faults(n, kind, extra)],
            )
            for n, (kind, extra) in enumerate(ROBOT_FAULTS.items())
        ],
        "supervisor": [  # a category-1 stop: its brake latches between delayed duty latches
            RunSpec(
                **pid,
                supervisor={"reaction": "category", "stop_category": 1},
                seed=n,
                faults=[_faults(n, kind, ROBOT_FAULTS[kind])],
            )
            for n, kind in enumerate(("overrun", "payload_drop", "driver_stuck"))
        ],
        "patient": [
            RunSpec(**pid, twin={"patient": {"profile": p, **kw}})
            for p, kw in (("relaxed", {}), ("spastic", {"seed": 3}), ("weak", {"strength": 0.5}))
        ]
        + [
            RunSpec(
                **pid,
                twin={"patient": {"profile": "spastic"}},
                seed=1,
                faults=[
                    {"kind": "patient_spasm", "start": 0.3, "muscles": "extensors", "level": 0.4}
                ],
            ),
            RunSpec(
                **pid,
                twin={"patient": {"profile": "relaxed"}},
                seed=2,
                faults=[{"kind": "patient_pull", "start": 0.3, "direction": "+x", "force": 25.0}],
            ),
        ],
        "compliance": [
            RunSpec(
                **pid,
                twin={"patient": {"profile": p}},
                compliance={"stiffness": 500.0, "damping": 50.0, "source": src},
            )
            for src in ("sensor", "current")
            for p in ("relaxed", "tremor")
        ],
        "plant": [
            *(RunSpec(plant="bench", joint=j, controller="pid", duration=D) for j in ("q1", "q12")),
            RunSpec(plant="ts", joint="q12", controller="pdc", duration=D),
        ],
    }
    assert {k for k in ROBOT_FAULTS} | {"patient_spasm", "patient_pull"} == set(FAULT_KINDS)
    return kinds


def _all() -> list[RunSpec]:
    return [s for specs in _specs().values() for s in specs]


def _results(results: Iterable[Any]) -> dict[str, Any]:
    return {r.spec.hash: r for r in results}


@pytest.fixture(scope="module")
def inline() -> dict[str, Any]:
    return _results(execute(_all(), backend="inline"))


def _same(got: dict[str, Any], ref: dict[str, Any], label: str) -> None:
    assert set(got) == set(ref), label
    rows, want = rows_by_hash(got.values()), rows_by_hash(ref.values())
    for h, r in ref.items():
        g = got[h]
        case = (label, r.spec.controller, r.spec.plant, r.spec.to_dict().get("twin"))
        # as JSON text: NaN (a metric a run does not have) equals NaN
        assert json.dumps(rows[h], sort_keys=True) == json.dumps(want[h], sort_keys=True), case
        assert r.record is not None and g.record is not None, case
        assert set(g.record.channels) == set(r.record.channels), case
        for name, arr in r.record.channels.items():
            np.testing.assert_array_equal(g.record[name], arr, err_msg=f"{name} {case}")


def _dask_cluster() -> Any:
    distributed = pytest.importorskip("distributed")
    return distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
    )


@pytest.mark.parametrize(
    "backend", ["inline", "batch", "processes", pytest.param("dask", marks=pytest.mark.slow)]
)
def test_every_backend_gives_the_same_records_for_every_parameter_kind(backend, inline) -> None:
    """``inline`` again (a repeated run), ``batch``, ``processes``, ``dask``: every record and
    row equal the first inline run's, bit for bit."""
    specs = _all()
    if backend == "dask":
        with _dask_cluster() as cluster:
            got = _results(execute(specs, backend="dask", scheduler=cluster.scheduler_address))
    else:
        got = _results(execute(specs, backend=backend, workers=2))
    _same(got, inline, backend)


def test_the_cases_run_and_differ(inline) -> None:
    """The comparison can fail: every case runs (ok, or over a limit for a fault), the cases of
    a kind give different records, and the batch backend puts several twins in one plant."""
    for kind, specs in _specs().items():
        recs = [inline[s.hash] for s in specs]
        assert all(r.status in ("ok", "unsafe", "stopped") for r in recs), (
            kind,
            [(r.status, r.reason) for r in recs],
        )
        q = [r.record["q"] for r in recs]
        for i in range(len(q)):
            for j in range(i + 1, len(q)):
                same = q[i].shape == q[j].shape and np.array_equal(q[i], q[j])
                assert not same, (kind, i, j)
    keys = [s.batch_key for s in _all() if s.batch_key is not None]
    assert len(keys) - len(set(keys)) >= 10  # twins share batched plants
