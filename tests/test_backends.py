"""Every backend gives the inline rows on twins that differ where the controllers look.

The twins differ in PWM dead zone, gearbox Coulomb friction and payload (the dead zone and the
friction are what ``pid`` and ``pdc`` compensate, scaled to the twin they are told), in encoder
count noise (seeded per run: one case has another seed), integer-duty resolution and computation
delay and jitter (the sensing and command-path stages, built per twin), and one case is told a
twin other than the truth (``controller_twin``).  The inline backend builds each case
alone; ``batch`` steps each controller's cases as the twins of one batched plant with one
controller holding per-twin compensations; ``processes`` and ``dask`` run chunks / cases in
workers.  The rows must be equal (MuJoCo's batch is bit-identical to one ``MjData`` per twin).
"""

from __future__ import annotations

import numpy as np
import pytest
from result_rows import rows_by_hash as _rows

from experiments.execute import execute
from experiments.registry import CONTROLLERS
from experiments.spec import RunSpec

#: Every batchable controller of the registry.
BATCHABLE = [name for name, e in CONTROLLERS.items() if e.batchable]
DURATION_S = 1.5

#: Twin overrides and seed: (dead zone counts, Coulomb N m, payload kg, encoder noise counts,
#: duty resolution counts, delay s, jitter s, seed); friction enabled in all, so the model
#: structure is one and the batch backend puts every case of a controller in one batch.
TWINS: list[tuple[float, float, float, float, float, float, float, int]] = [
    (6.0, 0.6, 1.5, 0.5, 1.0, 1e-3, 0.5e-3, 0),  # nominal (the sensing defaults)
    (0.0, 0.6, 1.5, 0.5, 1.0, 1e-3, 0.5e-3, 0),  # no dead zone: compensation 0 when told
    (12.0, 0.6, 0.0, 0.5, 1.0, 1e-3, 0.5e-3, 0),
    (6.0, 0.42, 2.2, 0.5, 1.0, 1e-3, 0.5e-3, 0),
    (6.0, 0.78, 0.0, 0.5, 1.0, 1e-3, 0.5e-3, 0),
    (6.0, 0.6, 1.5, 2.0, 1.0, 1e-3, 0.5e-3, 3),  # noisier encoder, another seed
    (6.0, 0.6, 1.5, 0.0, 0.0, 0.0, 0.0, 0),  # an ideal sensor and driver, no delay
    (6.0, 0.6, 1.5, 0.5, 4.0, 6e-3, 2e-3, 0),  # coarse duty, long delay and jitter
]


def _twin(
    deadzone: float, coulomb: float, payload: float, noise: float = 0.5, duty: float = 1.0,
    delay: float = 1e-3, jitter: float = 0.5e-3,
) -> dict:  # fmt: skip
    return {
        "driver": {"deadzone": deadzone, "pwm_resolution": duty},
        "friction": {"coulomb": coulomb},
        "payload": {"mass": payload},
        "encoder": {"noise_counts": noise},
        "timing": {"delay": delay, "jitter": jitter},
    }


def _specs() -> list[RunSpec]:
    out = []
    for name in BATCHABLE:
        for *twin, seed in TWINS:
            out.append(RunSpec(controller=name, duration=DURATION_S, twin=_twin(*twin), seed=seed))
        # truth dead zone 0, the controller told the nominal twin (dead zone 6)
        out.append(
            RunSpec(
                controller=name,
                duration=DURATION_S,
                twin=_twin(0.0, 0.6, 1.5),
                controller_twin=_twin(6.0, 0.6, 1.5),
            )
        )
    return out


@pytest.fixture(scope="module")
def inline_rows() -> dict[str, dict]:
    return _rows(execute(_specs(), backend="inline"))


def test_the_cases_differ_where_the_controllers_compensate(inline_rows):
    """The test can fail: the twins give different rows, and the told twin changes the row."""
    specs = _specs()
    assert all(r["status"] == "ok" for r in inline_rows.values())
    for name in ("pid", "pdc"):
        mine = [s for s in specs if s.controller == name]
        rmse = [inline_rows[s.hash]["metrics"]["joint_rmse_deg"]["q1"] for s in mine]
        assert len(set(rmse)) == len(rmse), rmse
    # one batch per controller: the dead zone, friction, payload and belief do not split it
    assert len({s.batch_key for s in specs}) == len(BATCHABLE)


def _dask_scheduler():
    distributed = pytest.importorskip("distributed")
    return distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
    )


#: Cases the worker backends run (each spawns workers): per controller, the dead zone 0 twin, the
#: noisier encoder with its own seed and the twin told another dead zone.
FEW = (1, 5, len(TWINS))


@pytest.mark.parametrize(
    "backend", ["batch", "processes", pytest.param("dask", marks=pytest.mark.slow)]
)
def test_every_backend_gives_the_inline_rows(backend, inline_rows):
    specs = _specs()
    if backend != "batch":  # a few cases per controller, still one batch group each
        per = len(TWINS) + 1
        specs = [s for i, s in enumerate(specs) if i % per in FEW]
        inline_rows = {s.hash: inline_rows[s.hash] for s in specs}
    if backend == "batch":
        got = _rows(execute(specs, backend="batch"))
    elif backend == "processes":
        got = _rows(execute(specs, backend="processes", workers=2))
    else:
        with _dask_scheduler() as cluster:
            got = _rows(execute(specs, backend="dask", scheduler=cluster.scheduler_address))
    assert set(got) == set(inline_rows)
    for h, row in inline_rows.items():
        assert got[h] == row, (backend, row["spec"]["controller"], row["spec"]["twin"]["driver"])


def test_the_assembly_refuses_a_group_that_cannot_share_a_batch():
    from experiments.assemble import assemble
    from experiments.spec import SpecError

    a = RunSpec(controller="pid", duration=DURATION_S)
    with pytest.raises(SpecError, match="batch_key"):
        assemble([a, a.replace(Ts=0.04)])
    with pytest.raises(SpecError, match="not batchable"):
        assemble([RunSpec(plant="ts", joint="q1", controller="pid", duration=DURATION_S)])
    with pytest.raises(SpecError, match="at least one"):
        assemble([])
    loop = assemble([a, a.replace(twin=_twin(0.0, 0.6, 1.5))])
    assert loop.plant.nsim == 2  # one batched plant, one controller holding both twins' values
    assert np.shape(loop.controller.deadzone) == (2, 2)
