"""A run spec pickled to a worker (processes, Dask) comes back exactly as it was validated."""

from __future__ import annotations

import pickle
from types import MappingProxyType

import pytest

from experiments.spec import RunSpec
from twin.config import TwinConfig


def _same(a, b, where="spec"):
    """Equal values of equal types, recursively (a tuple is not a list, a proxy not a dict)."""
    assert type(a) is type(b), f"{where}: {type(a).__name__} vs {type(b).__name__}"
    if isinstance(a, dict | MappingProxyType):
        assert list(a) == list(b), where
        for k in a:
            _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, tuple | list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, TwinConfig):
        assert a == b and a is not b, where
    else:
        assert a == b, where


SPECS = {
    "plain": lambda: RunSpec(controller="pid", duration=0.5),
    "payload, belief": lambda: RunSpec(
        controller="pdc",
        twin={"payload": {"mass": 1.2}, "driver": {"deadzone": 6.0}},
        controller_twin={"payload": {"mass": 0.0}},
        duration=0.5,
        seed=7,
    ),
    "faults, supervisor": lambda: RunSpec(
        controller="pid",
        duration=0.8,
        faults=[{"kind": "phase_open", "joint": "q1", "start": 0.4}],
        supervisor={},
    ),
    "compliance": lambda: RunSpec(
        controller="pid", compliance={"stiffness": 500.0, "source": "current"}
    ),
    "bench joint": lambda: RunSpec(plant="bench", joint="q1", controller="pid", duration=0.5),
}


@pytest.mark.parametrize("name", sorted(SPECS))
def test_a_pickled_spec_is_the_validated_spec(name):
    spec = SPECS[name]()
    spec.hash, spec.batch_key  # cached values travel too
    back = pickle.loads(pickle.dumps(spec))
    assert sorted(back.__dict__) == sorted(spec.__dict__)
    for key in spec.__dict__:
        _same(spec.__dict__[key], back.__dict__[key], key)
    # and it is what validating its dict again gives
    again = RunSpec.from_dict(spec.to_dict())
    assert back == again and back.hash == again.hash and back.batch_key == again.batch_key
    assert back.twin_config() == again.twin_config()
    assert back.told_config() == again.told_config()
