"""Motor, driver and encoder against the article's ratings and closed forms."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from models import scene_path
from twin import constants as C
from twin.batch import BatchedPlant
from twin.config import DriverConfig, FrictionConfig, TwinConfig
from twin.driver import pwm_to_voltage
from twin.encoder import quantize
from twin.units import rad_s_to_rpm


def _bench(friction: bool, *, locked: bool = False, thermal: bool = True) -> BatchedPlant:
    cfg = TwinConfig(friction=FrictionConfig(enabled=friction), driver=DriverConfig(deadzone=0))
    if not thermal:  # constant winding resistance (the closed forms' R)
        cfg.motor.thermal_resistance = 0.0
    plant = BatchedPlant.from_scene("bench", config=cfg)
    if locked:  # stall: pin the output shaft with a tight joint limit
        spec = mujoco.MjSpec.from_file(str(scene_path("bench")))
        spec.joint("q1").range = [-1e-5, 1e-5]
        spec.joint("q1").limited = mujoco.mjtLimited.mjLIMITED_TRUE
        cfg.apply(spec)
        # the same structure (a joint limit is a value): the plant's data fits the locked model
        plant.models[0] = plant._pristine[0] = spec.compile()
        plant.reset()
    return plant


def _no_load_speed(plant: BatchedPlant) -> float:
    plant.apply([255])
    plant.advance(round(3.0 / plant.timestep))
    return float(plant.data.qvel[0])


# Ratings [A] §3.1, written here independently of twin.constants
RATED_RPM, RATED_STALL_NM, RATED_STALL_A, SUPPLY_V = 120.0, 20.0, 10.4, 24.0


def test_no_load_output_speed_at_24v_with_gearbox_friction_is_the_rated_120_rpm():
    """A gearmotor's no-load rating is measured through its gearbox: friction on, +-2 %."""
    rpm = rad_s_to_rpm(_no_load_speed(_bench(True)))
    assert rpm == pytest.approx(RATED_RPM, rel=0.02)


def test_no_load_speed_matches_the_closed_form_with_and_without_friction():
    """K i = tau_c + b w and V = R i + K w, so w = (K V / R - tau_c) / (K^2 / R + b)."""
    mc = TwinConfig().motor
    K, R = mc.motor_constant * mc.gear_ratio, mc.resistance
    fc = TwinConfig().friction
    with_friction = (K * SUPPLY_V / R - fc.coulomb) / (K * K / R + fc.viscous)
    assert _no_load_speed(_bench(True)) == pytest.approx(with_friction, rel=2e-3)
    # friction off: the ideal motor, w = V / K (faster than the rating by the friction's share)
    assert _no_load_speed(_bench(False)) == pytest.approx(SUPPLY_V / K, rel=2e-3)
    assert SUPPLY_V / K > with_friction


def _stall(friction: bool) -> tuple[BatchedPlant, float, float]:
    plant = _bench(friction, locked=True, thermal=False)
    plant.data.ctrl[0] = 24.0
    mujoco.mj_step(plant.model, plant.data, 400)  # 0.2 s >> L/R
    mujoco.mj_forward(plant.model, plant.data)
    return plant, float(plant.data.qfrc_actuator[0]), float(plant.motor_state()["current"][0, 0])


def test_stall_torque_and_current_at_24v_within_5_percent_of_the_ratings():
    plant, torque, current = _stall(False)
    assert torque == pytest.approx(RATED_STALL_NM, rel=0.05)
    assert current == pytest.approx(RATED_STALL_A, rel=0.05)
    # closed forms of the stall point: i = V / R, tau = K V / R
    mc = plant.config.motor
    assert current == pytest.approx(SUPPLY_V / mc.resistance, rel=2e-3)
    assert torque == pytest.approx(mc.output_constant * SUPPLY_V / mc.resistance, rel=2e-3)


def test_locked_output_with_friction_loses_the_breakaway_torque():
    """LuGre at a locked output: the bristles hold up to the static torque: K V / R - tau_s."""
    plant, torque, current = _stall(True)
    mc, fc = plant.config.motor, plant.config.friction
    assert current == pytest.approx(SUPPLY_V / mc.resistance, rel=2e-3)
    expected = mc.output_constant * SUPPLY_V / mc.resistance - fc.static
    assert torque == pytest.approx(expected, rel=5e-3)


def test_no_load_current_is_the_friction_torque_over_k():
    plant = _bench(True)
    _no_load_speed(plant)
    mc, fc = plant.config.motor, plant.config.friction
    w = float(plant.data.qvel[0])
    expected = (fc.coulomb + fc.viscous * w) / mc.output_constant
    assert plant.motor_state()["current"][0, 0] == pytest.approx(expected, rel=5e-3)
    assert expected == pytest.approx(C.NO_LOAD_CURRENT, rel=5e-3)


def test_winding_heats_at_stall_as_i2r_over_capacitance():
    """dT/dt = V^2 / (R0 (1 + a T) C) - T / tau at stall (i = V / R(T)), integrated by scipy."""
    from scipy.integrate import solve_ivp

    plant = _bench(False, locked=True)
    plant.data.ctrl[0] = 24.0
    mujoco.mj_step(plant.model, plant.data, 2000)  # 1 s << thermal time constant
    rise = plant.motor_state()["temperature"][0, 0] - C.AMBIENT_TEMPERATURE
    capacitance = C.THERMAL_TIMECONST / C.THERMAL_RESISTANCE
    r0, alpha = C.RESISTANCE, C.COPPER_TEMPCOEF

    def rhs(_t, T):
        return [SUPPLY_V**2 / (r0 * (1 + alpha * T[0])) / capacitance - T[0] / C.THERMAL_TIMECONST]

    expected = solve_ivp(rhs, (0.0, 1.0), [0.0], rtol=1e-10, atol=1e-12).y[0, -1]
    assert rise == pytest.approx(expected, rel=0.01)


def test_driver_deadzone_and_saturation():
    d = DriverConfig(supply_voltage=24.0, pwm_max=255, deadzone=15)
    v = pwm_to_voltage([-400, -255, -15, -3, 0, 10, 15, 135, 255, 300], d)
    expected = [-24, -24, 0, 0, 0, 0, 0, 24 * 120 / 240, 24, 24]
    np.testing.assert_allclose(v, expected)


def test_driver_columns_apply_each_twins_own_driver():
    """Three twins, two dead zones and two supplies: one call gives each twin's closed-form
    voltage, V_s (|u| - dz) / (255 - dz) above the dead zone; one shared driver stays a config."""
    from twin.driver import DriverColumns, driver_columns

    drivers = [
        DriverConfig(supply_voltage=24.0, deadzone=15),
        DriverConfig(supply_voltage=24.0),
        DriverConfig(supply_voltage=12.0, deadzone=55),
    ]
    cols = driver_columns(drivers)
    assert isinstance(cols, DriverColumns) and cols.deadzone.shape == (3, 1)
    v = pwm_to_voltage(np.array([[135.0, -10.0], [135.0, -10.0], [135.0, -300.0]]), cols)
    dz0 = drivers[1].deadzone
    expected = [
        [24 * 120 / 240, 0.0],
        [24 * (135 - dz0) / (255 - dz0), -24 * (10 - dz0) / (255 - dz0) if dz0 < 10 else 0.0],
        [12 * 80 / 200, -12.0],
    ]
    np.testing.assert_allclose(v, expected, rtol=1e-15)
    assert driver_columns([drivers[0], drivers[0]]) is drivers[0]


def test_encoder_quantisation():
    res = 2 * np.pi / 1000
    np.testing.assert_allclose(
        quantize([0.0, 0.4 * res, res, -0.4 * res, 2.5 * res], 1000), [0.0, 0.0, res, -res, 2 * res]
    )
    np.testing.assert_array_equal(quantize([0.123], 0), [0.123])


def test_xml_defaults_equal_the_constants():
    """The MJCF alone (without the config) is the rated motor."""
    m = mujoco.MjModel.from_xml_path(str(scene_path("bench")))
    plant = BatchedPlant.from_scene("bench")
    for name in (
        "actuator_gainprm",
        "actuator_dynprm",
        "actuator_biasprm",
        "actuator_gear",
        "dof_armature",
        "dof_damping",
    ):
        np.testing.assert_allclose(
            getattr(m, name), getattr(plant.model, name), rtol=1e-9, err_msg=name
        )
