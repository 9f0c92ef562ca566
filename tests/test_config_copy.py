"""TwinConfig.to_dict / clone: the fast paths give what dataclasses.asdict / copy.deepcopy give."""

from __future__ import annotations

import copy
import dataclasses

from twin.config import TwinConfig


def _config() -> TwinConfig:
    return TwinConfig().with_overrides(
        {"payload.mass": 1.3, "driver.deadzone": 7.0, "patient.profile": "spastic"}
    )


def test_to_dict_is_asdict_in_order():
    cfg = _config()
    fast, ref = cfg.to_dict(), dataclasses.asdict(cfg)
    assert fast == ref
    assert list(fast) == list(ref)
    for name in ref:
        assert list(fast[name]) == list(ref[name])


def test_clone_is_an_independent_deep_copy():
    cfg = _config()
    twin = cfg.clone()
    assert twin == copy.deepcopy(cfg)
    assert twin is not cfg
    for a, b in zip(twin.sections(), cfg.sections(), strict=True):
        assert a is not b
    twin.payload.mass = 2.5
    twin.driver.deadzone = 0.0
    assert (cfg.payload.mass, cfg.driver.deadzone) == (1.3, 7.0)


def test_a_non_scalar_value_takes_the_general_path():
    cfg = _config()
    cfg.payload.mass = [1.0, 2.0]  # not a valid config, but copies must not share the list
    assert cfg.to_dict() == dataclasses.asdict(cfg)
    assert cfg.to_dict()["payload"]["mass"] is not cfg.payload.mass
    twin = cfg.clone()
    twin.payload.mass.append(3.0)
    assert cfg.payload.mass == [1.0, 2.0]
