"""TSPlant runs at the run's Ts only: another period is refused, never silently sub-stepped."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from identification.ts_model import TSModel, TSModelError
from identification.ts_plant import TSPlant, check_period
from twin.constants import ARTICLE_TS_ASSUMED_S as TS
from twin.control_utils import PlaybackController
from twin.loop import run_closed_loop
from twin.references import ArrayReference


def _ref(n: int, Ts: float) -> ArrayReference:
    return ArrayReference(t=np.arange(n) * Ts, q=np.zeros((n, 1)))


def test_article_model_carries_the_settled_period():
    assert TSModel.article().Ts == pytest.approx(TS)
    assert TSPlant().timestep == pytest.approx(TS)


@pytest.mark.parametrize("Ts", [0.01, 0.05, 0.1])
def test_plant_at_another_period_is_refused_naming_both(Ts: float):
    with pytest.raises(TSModelError, match=rf"identified at Ts = {TS:g} s.*asks for Ts = "):
        TSPlant(Ts=Ts)
    with pytest.raises(TSModelError, match="identified at"):
        check_period(TSModel.article(), Ts)


def test_a_multiple_of_the_model_period_is_refused_not_substepped():
    """5 Ts on a model of period Ts would step 5 samples per tick: advance refuses it too."""
    p = TSPlant()
    with pytest.raises(TSModelError, match=rf"5 samples per tick \(Ts = {5 * TS:g} s\)"):
        p.advance(5)


@pytest.mark.parametrize("Ts", [0.01, 0.05, 0.1])
def test_loop_at_another_period_names_the_models_period(Ts: float):
    """Not the generic "not a whole multiple of the physics timestep" of other plants."""
    n = 10
    with pytest.raises(TSModelError, match=rf"runs at Ts = {TS:g} s.*asks for Ts = {Ts:g} s"):
        run_closed_loop(
            TSPlant(), PlaybackController(np.full(n, 50.0)), _ref(n, Ts), duration=n * Ts, Ts=Ts
        )


def test_one_tick_is_one_model_sample_at_the_model_period():
    u = np.linspace(-100.0, 150.0, 25)
    rec = run_closed_loop(
        TSPlant(Ts=TS),
        PlaybackController(u),
        _ref(25, TS),
        duration=25 * TS,
        Ts=TS,
        q0=np.zeros(1),
    )
    y = TSModel.article().simulate(u, 0.0)  # independent free run of the same model
    np.testing.assert_allclose(np.degrees(rec["q_meas"][:, 0]), y[:-1], atol=1e-9)


def test_model_without_a_period_takes_the_runs():
    m = dataclasses.replace(TSModel.article(), Ts=None)
    assert TSPlant(m, Ts=0.1).timestep == pytest.approx(0.1)


def test_advance_refuses_several_samples():
    p = TSPlant()
    p.advance(0)
    p.advance(1)
    with pytest.raises(TSModelError, match="one sample"):
        p.advance(2)
