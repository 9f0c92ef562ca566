"""Configs refuse what they cannot mean; sections write themselves into the model spec."""

from __future__ import annotations

import json
import math

import mujoco
import pytest

from models import scene_path
from twin.config import (
    MAX_STABLE_TIMESTEP,
    ConfigError,
    FrictionConfig,
    MotorConfig,
    PayloadConfig,
    TwinConfig,
    parse_override,
)
from twin.errors import RehabTwinError


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"friction": {"enabled": "no"}}, r"src\.json: friction\.enabled must be a bool"),
        ({"friction": {"enabled": 0}}, r"friction\.enabled must be a bool"),
        ({"motor": {"resistance": "abc"}}, r"motor\.resistance must be a finite real number"),
        ({"motor": {"resistance": math.nan}}, r"motor\.resistance must be a finite"),
        ({"payload": {"mass": math.inf}}, r"payload\.mass must be a finite"),
        ({"payload": {"mass": True}}, r"payload\.mass must be a finite real number"),
        ({"encoder": {"counts_per_rev": 2.5}}, r"encoder\.counts_per_rev must be an integer"),
        ({"encoder": {"counts_per_rev": -4}}, r"non-negative"),
        ({"motor": {"inductanse": 1e-3}}, r"unknown key\(s\) \['inductanse'\].*valid keys"),
        ({"gearbox": {}}, r"unknown section.*valid keys"),
        ({"motor": 3.0}, r"section 'motor' must be a mapping"),
        ({"physics": {"timestep": 0.05}}, r"physics\.timestep = 0\.05 s exceeds the stable bound"),
        ({"friction": {"static": 0.1}}, r"friction\.static .* must be >= friction\.coulomb"),
    ],
)
def test_bad_values_are_refused_naming_source_section_and_key(data, match):
    with pytest.raises(ConfigError, match=match):
        TwinConfig.from_dict(data, source="src.json")


def test_good_values_are_converted_to_the_field_types():
    cfg = TwinConfig.from_dict({"payload": {"mass": 2}, "encoder": {"counts_per_rev": 4096}})
    assert cfg.payload.mass == 2.0 and isinstance(cfg.payload.mass, float)
    assert cfg.encoder.counts_per_rev == 4096 and isinstance(cfg.encoder.counts_per_rev, int)
    assert TwinConfig.from_dict(cfg.to_dict()) == cfg
    assert TwinConfig.from_dict({"physics": {"timestep": MAX_STABLE_TIMESTEP}})


def test_direct_construction_is_type_checked_by_validate():
    with pytest.raises(ConfigError, match=r"motor\.resistance"):
        TwinConfig(motor=MotorConfig(resistance="abc")).validate()  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"friction\.enabled must be a bool"):
        FrictionConfig(enabled="no").validate()  # type: ignore[arg-type]


def test_load_json_and_toml(tmp_path):
    j = tmp_path / "c.json"
    j.write_text(json.dumps({"payload": {"mass": 1.5}, "friction": {"enabled": False}}))
    t = tmp_path / "c.toml"
    t.write_text("[payload]\nmass = 1.5\n[friction]\nenabled = false\n")
    assert TwinConfig.load(j) == TwinConfig.load(t)
    assert TwinConfig.load(t).payload.mass == 1.5 and not TwinConfig.load(t).friction.enabled
    bad = tmp_path / "bad.json"
    bad.write_text('{"friction": {"enabled": "no"}}')
    with pytest.raises(ConfigError, match=r"bad\.json.*friction\.enabled"):
        TwinConfig.load(bad)
    nan = tmp_path / "nan.json"
    nan.write_text('{"motor": {"resistance": NaN}}')  # Python's json accepts NaN: refused here
    with pytest.raises(ConfigError, match=r"nan\.json.*motor\.resistance"):
        TwinConfig.load(nan)
    tinf = tmp_path / "inf.toml"
    tinf.write_text("[payload]\nmass = inf\n")
    with pytest.raises(ConfigError, match=r"payload\.mass"):
        TwinConfig.load(tinf)
    with pytest.raises(ConfigError, match="not valid JSON"):
        (tmp_path / "broken.json").write_text("{")
        TwinConfig.load(tmp_path / "broken.json")
    with pytest.raises(ConfigError, match="cannot read"):
        TwinConfig.load(tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match=r"\.json or \.toml"):
        TwinConfig.load(tmp_path / "c.yaml")


def test_dotted_overrides():
    base = TwinConfig()
    cfg = base.with_overrides({"payload.mass": 2, "friction.enabled": False})
    assert cfg.payload.mass == 2.0 and cfg.friction.enabled is False
    assert base.payload.mass == 0.0  # a new config
    with pytest.raises(ConfigError, match=r"unknown config key 'payload\.mas'.*payload\.mass"):
        base.with_overrides({"payload.mas": 2})
    with pytest.raises(ConfigError, match=r"friction\.enabled must be a bool"):
        base.with_overrides({"friction.enabled": "no"})


def test_parse_override():
    assert parse_override("payload.mass=2") == ("payload.mass", 2.0)
    assert isinstance(parse_override("payload.mass=2")[1], float)
    assert parse_override("friction.enabled=false") == ("friction.enabled", False)
    assert parse_override(" encoder.counts_per_rev = 4096") == ("encoder.counts_per_rev", 4096)
    with pytest.raises(ConfigError, match="not a JSON literal"):
        parse_override("payload.mass=abc")
    with pytest.raises(ConfigError, match=r"valid keys: .*payload\.mass"):
        parse_override("payload.weight=2")
    with pytest.raises(ConfigError, match=r"section\.key=value"):
        parse_override("payload.mass")
    with pytest.raises(ConfigError, match="must be an integer"):
        parse_override("encoder.counts_per_rev=2.5")
    with pytest.raises(ConfigError, match="must be a finite"):
        parse_override("payload.mass=NaN")


def test_structure_key_groups_value_only_changes():
    base = TwinConfig().structure_key()
    hash(base)
    assert TwinConfig(payload=PayloadConfig(mass=3.0)).structure_key() == base
    assert TwinConfig().with_overrides({"motor.resistance": 3.0}).structure_key() == base
    for change in (
        {"friction.enabled": False},
        {"friction.coulomb": 0.0},
        {"motor.inductance": 0.0},
        {"motor.thermal_resistance": 0.0},
        {"physics.timestep": 0.001},
    ):
        assert TwinConfig().with_overrides(change).structure_key() != base, change


def _compile(cfg: TwinConfig, scene: str = "coupled") -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(str(scene_path(scene)))
    cfg.apply(spec)
    return spec.compile()


def test_sections_edit_the_spec():
    cfg = TwinConfig().with_overrides(
        {
            "payload.mass": 2.0,
            "driver.supply_voltage": 12.0,
            "friction.viscous": 0.09,
            "motor.gear_ratio": 40.0,
            "physics.timestep": 0.001,
        }
    )
    m = _compile(cfg)
    handle = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "handle")
    assert m.body_mass[handle] == pytest.approx(0.2 + 2.0)  # robot.xml's grip 0.2 kg + payload
    assert list(m.actuator_ctrlrange[0]) == [-12.0, 12.0]
    assert m.actuator_gear[0, 0] == 40.0
    assert m.actuator_damping[0] == pytest.approx(0.09 / 40.0**2)  # viscous to the motor shaft
    assert m.actuator_biasprm[0, 3] == pytest.approx(0.6 / 40.0)  # Coulomb torque / N
    assert m.opt.timestep == 0.001
    # states: temperature, bristle, current per motor; the LuGre state goes with friction
    assert m.na == 6
    assert _compile(TwinConfig(friction=FrictionConfig(enabled=False))).na == 4
    assert _compile(TwinConfig().with_overrides({"motor.inductance": 0.0})).na == 4


def test_every_project_error_has_one_root():
    from controllers.ackermann import PolePlacementError
    from identification.calibration import CalibrationError
    from identification.data_io import DataError
    from identification.ts_model import TSModelError
    from twin.errors import PhysicsInvalidError
    from twin.kinematics import UnreachableError
    from twin.loop import TimingError
    from twin.plant import ModelError, SimulationError
    from twin.record import RecordError

    for err in (
        ConfigError,
        ModelError,
        TimingError,
        RecordError,
        UnreachableError,
        TSModelError,
        PolePlacementError,
        CalibrationError,
        DataError,
    ):
        assert issubclass(err, RehabTwinError) and issubclass(err, ValueError), err
    assert issubclass(SimulationError, RuntimeError) and issubclass(SimulationError, RehabTwinError)
    assert issubclass(PhysicsInvalidError, SimulationError)
