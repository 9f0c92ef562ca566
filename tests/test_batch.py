"""Batched twins give exactly the numbers of sequential runs."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.pid import JointPID
from twin.batch import BatchedPlant, split_record
from twin.config import FrictionConfig, PayloadConfig, TwinConfig
from twin.loop import run_closed_loop
from twin.plant import MujocoPlant
from twin.references import EllipseReference


def test_batched_sweep_equals_sequential_runs_bit_for_bit():
    masses = [0.0, 1.0, 3.0]
    configs = [TwinConfig(payload=PayloadConfig(mass=m)) for m in masses]
    ref = EllipseReference()
    batched = run_closed_loop(BatchedPlant("coupled", configs), JointPID(Ts=0.05), ref,
                              duration=2.0, Ts=0.05)  # fmt: skip
    for cfg, rec in zip(configs, split_record(batched, len(masses)), strict=True):
        seq = run_closed_loop(MujocoPlant.from_scene("coupled", cfg), JointPID(Ts=0.05), ref,
                              duration=2.0, Ts=0.05)  # fmt: skip
        assert rec.channels.keys() == seq.channels.keys()
        for name in seq.channels:
            if name == "loop_gap":  # norm evaluated in another order: equal to rounding
                np.testing.assert_allclose(rec[name], seq[name], rtol=0, atol=1e-18)
            else:
                np.testing.assert_array_equal(rec[name], seq[name], err_msg=name)
    # the payloads make a difference
    a, c = split_record(batched, 3)[0], split_record(batched, 3)[2]
    assert not np.array_equal(a["q"], c["q"])


def test_batch_refuses_configs_of_different_structure():
    with pytest.raises(ValueError, match="structure"):
        BatchedPlant("coupled", [TwinConfig(), TwinConfig(friction=FrictionConfig(enabled=False))])


def test_split_records_carry_their_own_config():
    configs = [TwinConfig(payload=PayloadConfig(mass=m)) for m in (0.0, 2.0)]
    rec = run_closed_loop(BatchedPlant("coupled", configs), JointPID(Ts=0.05), EllipseReference(),
                          duration=0.2, Ts=0.05)  # fmt: skip
    parts = split_record(rec, 2)
    assert [p.meta["plant_config"]["payload"]["mass"] for p in parts] == [0.0, 2.0]
    assert parts[1]["q"].shape == (4, 2)
