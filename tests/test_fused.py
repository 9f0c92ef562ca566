"""The fused tick (:mod:`twin.fused`) gives the Python ticks' bits.

Each run below is made twice, fused and with ``REHABTWIN_FUSED=0`` (every tick the Python way:
the loop's segments, the supervisor's ``on_interrupt``), and every recorded channel is compared
bit for bit: the main job without and with the supervisor, its own encoder with a one-instant
runaway check, a supervisor that trips mid-tick (its reaction, then the Python way), the
cause-aware one with the PID, a stuck driver (a fault's encoder and instants: Python ticks).
The fused runs are checked to have run compiled ticks (not a vacuous comparison).  The noise
blocks the compiled instant reads are the generator's own draws, across a reserve.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from experiments.assemble import assemble
from experiments.spec import RunSpec
from twin.supervision.sensing import BLOCK, NoiseBlocks
from twin.supervisor_kernel import COUNT, EMF_TOL, FOLLOWING_ERROR_MAX

TWIN = {"payload": {"mass": 1.5}}
CASES: dict[str, dict[str, Any]] = {
    "main job": {},
    "supervisor": {"supervisor": {}},
    "own encoder, 5-ms runaway": {
        "supervisor": {"own_encoder_counts": 16384.0, "runaway_persist": 0.005}
    },
    "trips at a tick's start": {"supervisor": {"speed_max": 0.08}},
    "trips mid-tick": {"supervisor": {"following_error_max": 0.01}},
    "cause-aware, pid": {"controller": "pid", "supervisor": {"reaction": "cause"}},
    "stuck driver": {
        "supervisor": {},
        "faults": [{"kind": "driver_stuck", "joint": "q1", "start": 0.5}],
    },
}


def _run(case: dict[str, Any], fused: bool, monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.setenv("REHABTWIN_FUSED", "1" if fused else "0")
    spec = RunSpec(**{"controller": "pdc", "duration": 1.5, "twin": TWIN, **case})
    loop = assemble(spec)
    record = loop.run()
    return record, loop


@pytest.mark.parametrize("name", sorted(CASES))
def test_fused_ticks_are_the_python_ticks_bit_for_bit(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    ref, loop_ref = _run(CASES[name], False, monkeypatch)
    got, loop = _run(CASES[name], True, monkeypatch)
    assert loop_ref._fused is None
    assert loop._fused is not None
    # a fault's sensor and instants are Python's: those runs keep the Python ticks throughout
    assert (loop._fused.compiled_ticks > 0) == ("faults" not in CASES[name])
    assert sorted(got.channels) == sorted(ref.channels)
    for ch in ref.channels:
        np.testing.assert_array_equal(got.channels[ch], ref.channels[ch], err_msg=ch)
    if "supervisor_state" in ref.channels:
        tripped = ref.channels["supervisor_state"].max() > 0
        assert tripped == (name.startswith("trips") or name == "stuck driver")
    if name.startswith("trips"):  # at the mark the case names: t_k's (0.2 s), or inside a tick
        t_trip = float(np.nanmax(ref.channels["supervisor_trip_t"]))
        inside = (t_trip / 0.025) % 1.0
        assert (0.1 < inside < 0.9) == (name == "trips mid-tick"), t_trip


def test_fused_supervisor_reads_its_instants_at_every_instant(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The compiled instants count as the supervisor's (5 a tick, none lost or doubled)."""
    _, loop = _run(CASES["supervisor"], True, monkeypatch)
    (sup,) = [st for st in loop.stages if st.name == "supervisor"]
    assert int(sup._kernel.ipar[COUNT]) == 5 * loop.n  # one per 5-ms instant


def test_noise_blocks_across_reserves_are_the_generators_draws() -> None:
    sigma, nj = 0.3, 2
    blocks = NoiseBlocks([np.random.default_rng(5), np.random.default_rng(6)], nj, sigma)
    got = []
    for i in range(3 * BLOCK):
        if i % 7 == 0:
            blocks.reserve(5)  # the fused tick's reserve: never skips a reading
        got.append(blocks.next().copy())
    out = np.array(got)
    for s, seed in enumerate((5, 6)):
        rng = np.random.default_rng(seed)
        expected = np.concatenate([rng.normal(0.0, sigma, (BLOCK, nj)) for _ in range(4)])
        np.testing.assert_array_equal(out[:, s], expected[: 3 * BLOCK])


def test_kernel_constants_name_the_slots_they_index() -> None:
    """The kernel's compile-time indices (``_QPOS`` ...) are the layout's rows and ``ip``'s."""
    from twin import fused_kernel as fk

    slot_alias = {"warnings": "WARN", "resolution": "RES", "actuators": "ACTS"}
    slot_alias["disagree_n"] = "DIS_N"
    for name, i in fk.SLOT.items():
        assert getattr(fk, "_" + slot_alias.get(name, name.upper())) == i, name
    ip_alias = {"model": "M", "data": "D", "mj_step": "STEP", "mj_checkPos": "CPOS"}
    ip_alias.update(mj_checkVel="CVEL", mj_checkAcc="CACC", integrate="INTEG")
    ip_alias.update(mj_forward="FORWARD", forward_done="FWD_DONE")
    ip_alias.update(n_persist_disagree="N_PERSIST_DIS")
    for name, i in fk.IP.items():
        assert getattr(fk, "_" + ip_alias.get(name, name.upper())) == i, name
    assert len(fk.SLOT) == fk.N_SLOTS and set(fk.SLOT_KIND) == set(fk.SLOT)


def _stepped_with_rearm(fused: bool, monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.setenv("REHABTWIN_FUSED", "1" if fused else "0")
    spec = RunSpec(
        controller="pdc", duration=1.5, twin=TWIN, supervisor={"following_error_max": 0.01}
    )
    loop = assemble(spec)
    loop.reset()
    (sup,) = [st for st in loop.stages if st.name == "supervisor"]
    while not loop.done:
        loop.step()
        if loop.k == 10:  # after its trip: armed again, looser bounds, the fused ticks resume
            sup.rearm()
            sup._kernel.par[FOLLOWING_ERROR_MAX] = sup._kernel.par[EMF_TOL] = 1.0
    return loop.record(), loop


def test_fused_ticks_after_a_rearm_are_the_python_ticks(monkeypatch: pytest.MonkeyPatch) -> None:
    """A trip's reaction and a re-arm write the supervisor's arrays in place: the fused ticks
    that follow read the same arrays (no stale copy), bit for bit."""
    ref, _ = _stepped_with_rearm(False, monkeypatch)
    got, loop = _stepped_with_rearm(True, monkeypatch)
    assert loop._fused is not None and loop._fused.compiled_ticks > 0
    trip_t = np.ravel(ref.channels["supervisor_trip_t"])
    assert trip_t[9] == 0.115 and np.isnan(trip_t[10:]).all()  # tripped, then re-armed
    assert loop._fused.compiled_ticks > loop.n - 15  # the ticks after the re-arm fused again
    for ch in ref.channels:
        np.testing.assert_array_equal(got.channels[ch], ref.channels[ch], err_msg=ch)


def test_fused_single_runs_equal_the_batched_plants_rows(monkeypatch: pytest.MonkeyPatch) -> None:
    """The inline backend (each spec a fused single run) and the batch backend (one batched
    plant of three twins, never fused) give equal rows on specs that differ in payload, delay
    jitter, viscous friction and seed, one of them tripping its supervisor."""
    from experiments.execute import execute
    from twin import fused

    built = fused.FusedTick.build.__func__  # type: ignore[attr-defined]
    plants: list[int] = []

    def counting(cls: Any, loop: Any) -> Any:
        plants.append(loop.plant.nsim)
        return built(cls, loop)

    monkeypatch.setattr(fused.FusedTick, "build", classmethod(counting))
    specs = [
        RunSpec(
            controller="pdc",
            duration=2.0,
            twin={"payload": {"mass": m}, "timing": {"jitter": j}, "friction": {"viscous": v}},
            supervisor={"following_error_max": 0.02},
            seed=s,
        )
        for m, j, v, s in ((1.2, 0.002, 0.012, 3), (2.0, 0.0, 0.008, 11), (0.8, 0.001, 0.01, 5))
    ]
    rows = {
        be: sorted(execute(specs, backend=be), key=lambda r: r.spec.seed)
        for be in ("inline", "batch")
    }
    assert plants == [1, 1, 1, 3]  # three fused single runs, then one plant of three twins
    trips = [r.metrics["supervisor"]["tripped"] for r in rows["inline"]]
    assert trips.count(True) == 1  # the 2 kg twin trips on following error
    for a, b in zip(rows["inline"], rows["batch"], strict=True):
        assert a.metrics == b.metrics
