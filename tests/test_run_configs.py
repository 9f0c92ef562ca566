"""Typed reference and controller sections: named errors, and the same JSON (and hash) as the
mappings a run spec stored before them."""

from __future__ import annotations

import math

import pytest

from experiments.registry import CONTROLLERS
from experiments.run_configs import (
    CONTROLLER_CONFIGS,
    EllipseReferenceConfig,
    RunConfigError,
    SineReferenceConfig,
    controller_config,
    reference_config,
    reference_dict,
)
from experiments.spec import RunSpec, SpecError
from twin import constants as C


def test_reference_sections_default_to_the_article_and_round_trip():
    e = reference_config({"kind": "ellipse"})
    assert isinstance(e, EllipseReferenceConfig)
    assert (e.a, e.b, e.xc, e.yc, e.omega) == (
        C.ELLIPSE_A,
        C.ELLIPSE_B,
        C.ELLIPSE_XC,
        C.ELLIPSE_YC,
        1.0,
    )
    assert e.period() == pytest.approx(2 * math.pi)
    s = reference_config({"kind": "sine", "frequency": 0.01})
    assert isinstance(s, SineReferenceConfig) and s.period() == pytest.approx(100.0)
    assert s.amplitude == pytest.approx(math.radians(C.SINE_AMPLITUDE_DEG))
    assert reference_config(reference_dict(s)) == s
    assert RunSpec(reference=reference_dict(e)).reference == RunSpec().reference


@pytest.mark.parametrize(
    "data,match",
    [
        ({"kind": "circle"}, "valid kinds"),
        ({"kind": "ellipse", "c": 1.0}, "valid keys"),
        ({"kind": "ellipse", "a": "wide"}, "reference.a must be a number"),
        ({"kind": "ellipse", "omega": 0}, "reference.omega must be non-zero"),
        ({"kind": "sine", "frequency": math.inf}, "reference.frequency must be a finite"),
    ],
)
def test_bad_references_are_named(data, match):
    with pytest.raises(RunConfigError, match=match):
        reference_config(data)
    with pytest.raises(SpecError, match=match):
        RunSpec(reference=data)


def test_every_registry_controller_has_its_typed_section():
    for name, entry in CONTROLLERS.items():
        assert entry.config is CONTROLLER_CONFIGS[name]
        assert entry.params == entry.config.names()
    cfg = controller_config("pid", {"kp": [900.0, 1000.0], "deadzone": 3})
    assert cfg.kp == [900.0, 1000.0] and cfg.to_dict() == {"kp": [900.0, 1000.0], "deadzone": 3}


@pytest.mark.parametrize(
    "name,params,match",
    [
        ("pid", {"kp": -1.0}, r"controller_params.kp of 'pid' must be >= 0"),
        ("pid", {"coulomb_velocity": 0.0}, r"coulomb_velocity of 'pid' must be > 0"),
        ("pid", {"gain": 1.0}, r"takes no parameter\(s\) \['gain'\]; valid"),
        ("pdc", {"ff_state": "oracle"}, r"ff_state of 'pdc' must be one of \['inverse'"),
        ("pdc", {"poles": [0.5, 1.2, 0.3]}, "inside the unit circle"),
        ("pdc", {"integral": "yes"}, "true or false"),
        ("pdc-article", {"pwm_limit": math.nan}, "pwm_limit of 'pdc-article' must be finite"),
    ],
)
def test_bad_controller_parameters_are_named(name, params, match):
    with pytest.raises(RunConfigError, match=match):
        controller_config(name, params)
    with pytest.raises(SpecError, match=match):
        RunSpec(controller=name, controller_params=params)
