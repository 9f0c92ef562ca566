"""The compiled tick of the strong PID (controllers/pid_kernel.py) against the numpy tick it
replaced (frozen in tests/pid_reference.py), bit for bit, on every shape the controller takes."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from pid_reference import ReferencePID

from controllers.pid import PID
from experiments.running import build_parts, build_stages
from experiments.spec import RunSpec
from twin.constants import ARTICLE_TS_ASSUMED_S as TS
from twin.loop import run_closed_loop


class _Wave:
    """r(t) = a sin(w t) + b per joint (rad), a preview reference."""

    joint_names = ("q1", "q12")

    def joint(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float).reshape(-1, 1)
        return np.hstack([0.4 * np.sin(2.0 * t) + 0.1, 0.3 * np.cos(3.0 * t) - 0.2])


def _gains(rng: np.random.Generator, shape: tuple[int, ...]) -> dict[str, np.ndarray]:
    """Gains large enough to saturate and to enter the dead-zone blend."""
    return dict(
        kp=rng.uniform(200, 3000, shape),
        ki=rng.uniform(0, 4000, shape),
        kd=rng.uniform(0, 20, shape),
        kv=rng.uniform(0, 40, shape),
        kc=rng.uniform(0, 8, shape),
        deadzone=rng.uniform(0, 12, shape),
    )


CASES = [
    ((2,), (2,), True),  # one twin, preview (the registry's pid)
    ((5, 2), (5, 2), True),  # a pack of gain sets on a batch of twins
    ((5, 1), (5, 2), True),  # gains shared by the joints of each twin
    ((5, 2), (2,), True),  # one measurement, a pack of gains: the command broadcasts
    ((2,), (3, 2), False),  # no preview: the reference's backward difference
    ((), (1,), False),  # one joint, scalar gains
]


@pytest.mark.parametrize("gshape, yshape, preview", CASES)
def test_compiled_tick_equals_the_numpy_tick_bit_for_bit(gshape, yshape, preview) -> None:
    rng = np.random.default_rng(7)
    nj = yshape[-1]
    g = _gains(rng, gshape)
    ref = _Wave() if preview else None
    kw = dict(Ts=TS, n_joints=nj, reference=ref, coulomb_velocity=0.05, deadzone_width=2.0)
    new, old = PID(**kw, **g), ReferencePID(**kw, **g)
    peak = 0.0
    for k in range(120):
        t = k * TS
        r = _Wave().joint([t])[0][:nj]
        y = r + rng.normal(0, 0.02 if k % 40 else 0.5, yshape)  # large errors: saturation
        un, uo = new.compute(t, y, r), old.compute(t, y, r)
        assert un.shape == uo.shape
        np.testing.assert_array_equal(un, uo)  # bit-identical (NaN-free, -0.0 aside)
        assert np.array_equal(np.signbit(un), np.signbit(uo))
        peak = max(peak, float(np.abs(uo).max()))
    assert peak == 255.0  # saturation was reached
    np.testing.assert_array_equal(new._i, np.broadcast_to(old._i, uo.shape).reshape(-1))


def test_the_registry_pid_closed_loop_record_is_bit_identical() -> None:
    """The shipped pid on the coupled twin with its sensing stages, 1.5 s: every channel of the
    record equals the numpy tick's."""
    spec = RunSpec(plant="coupled", controller="pid", Ts=TS, duration=1.5)
    recs = []
    for cls in (PID, ReferencePID):
        plant, ctrl, reference = build_parts(spec)
        assert type(ctrl) is PID
        ctrl.__class__ = cls  # the same controller, ticked by the numpy formulas
        recs.append(
            run_closed_loop(
                plant, ctrl, reference, duration=spec.duration, Ts=TS, stages=build_stages(spec)
            )
        )
    for c in recs[0].channels:
        np.testing.assert_array_equal(recs[0][c], recs[1][c], err_msg=c)


def test_a_gain_set_later_is_used_and_an_edit_in_place_refused() -> None:
    pid = PID(Ts=TS, kp=[100.0, 100.0])
    u0 = pid.compute(0.0, np.zeros(2), np.full(2, 0.1))
    assert u0 == pytest.approx([10.0, 10.0])
    pid.reset()
    pid.kp = np.array([300.0, 0.0])  # the cached gain rows follow
    assert pid.compute(0.0, np.zeros(2), np.full(2, 0.1)) == pytest.approx([30.0, 0.0])
    with pytest.raises(ValueError, match="read-only"):
        pid.kp[0] = 1.0


def test_a_shallow_copy_ticks_without_touching_the_original() -> None:
    """What experiments.command_parts does: copy, switch the feedback off, tick the copy."""
    pid = PID(Ts=TS, kp=500.0, ki=800.0, kd=2.0)
    for k in range(5):
        pid.compute(k * TS, np.zeros(2), np.full(2, 0.05))
    i0, d0, y0 = pid._i.copy(), pid._d.copy(), pid._y1.copy()
    cp = copy.copy(pid)
    cp.kp = cp.ki = cp.kd = np.zeros(2)
    cp._i, cp._d = 0.0, 0.0
    np.testing.assert_array_equal(cp.compute(5 * TS, np.zeros(2), np.full(2, 0.05)), 0.0)
    np.testing.assert_array_equal(pid._i, i0)
    np.testing.assert_array_equal(pid._d, d0)
    np.testing.assert_array_equal(pid._y1, y0)
