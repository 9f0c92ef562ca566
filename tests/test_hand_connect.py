"""The hand-handle connect (docs/patient.md): its constraint stabilisation is deadbeat at the
physics step, and the gap it leaves follows the closed form of :func:`twin.patient.cuff_solref`."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from experiments.running import run_spec
from twin.batch import BatchedPlant
from twin.config import TwinConfig
from twin.patient import CUFF_SOLIMP, cuff_solref, profile_overrides


def _rim_and_puck(solref: tuple[float, float], h: float, omega: float, radius: float) -> str:
    """A heavy disk spinning at ``omega`` and a free planar puck tied to a point of its rim:
    the constraint's velocity-product acceleration is the rim's centripetal ``omega^2 R``."""
    return f"""<mujoco><option timestep="{h}" integrator="implicitfast" gravity="0 0 0"/>
      <worldbody>
        <body name="disk"><joint type="hinge" axis="0 0 1"/>
          <inertial pos="0 0 0" mass="1" diaginertia="1000 1000 1000"/>
          <site name="rim" pos="{radius} 0 0"/></body>
        <body name="puck"><joint type="slide" axis="1 0 0"/><joint type="slide" axis="0 1 0"/>
          <inertial pos="0 0 0" mass="1.5" diaginertia="1e-3 1e-3 1e-3"/>
          <site name="pin"/></body>
      </worldbody>
      <equality><connect site1="pin" site2="rim" solref="{solref[0]} {solref[1]}"
                         solimp="{" ".join(map(str, CUFF_SOLIMP))}"/></equality></mujoco>"""


def _steady_gap(solref: tuple[float, float], h: float, omega: float, radius: float) -> float:
    m = mujoco.MjModel.from_xml_string(_rim_and_puck(solref, h, omega, radius))
    d = mujoco.MjData(m)
    d.qpos[:] = [0.0, radius, 0.0]
    d.qvel[:] = [omega, 0.0, omega * radius]
    gaps = []
    for _ in range(2000):
        mujoco.mj_step(m, d)
        gaps.append(np.linalg.norm(d.site_xpos[0] - d.site_xpos[1]))
    return float(np.mean(gaps[1000:]))


def test_cuff_solref_is_deadbeat() -> None:
    """Both poles of the discrete gap dynamics (semi-implicit Euler) at 0 for several steps."""
    for h in (2.5e-4, 5e-4, 1e-3):
        k, b = (-v for v in cuff_solref(h))
        A = np.array([[1 - h * h * k, h * (1 - h * b)], [-h * k, 1 - h * b]])
        assert np.abs(np.linalg.eigvals(A)).max() < 1e-6


@pytest.mark.parametrize("h", [5e-4, 2.5e-4])
def test_gap_of_a_spinning_rim_is_the_closed_form(h: float) -> None:
    """Steady gap = e h^2 / 2 (e = omega^2 R, hand-derived) with the cuff's solref; 4x that,
    2 e h^2, with the time-constant form (2 h, 1) it replaces."""
    omega, radius = 10.0, 0.3
    e = omega**2 * radius
    assert _steady_gap(cuff_solref(h), h, omega, radius) == pytest.approx(e * h * h / 2, rel=0.01)
    assert _steady_gap((2 * h, 1.0), h, omega, radius) == pytest.approx(2 * e * h * h, rel=0.01)


def test_force_alone_barely_opens_the_connect() -> None:
    """A 280 N pull (the ISO/TS 15066 transient hand limit) on the tied point: gap < 1e-7 m."""
    h = 5e-4
    xml = _rim_and_puck(cuff_solref(h), h, 0.0, 0.0).replace(
        '<joint type="hinge" axis="0 0 1"/>', ""
    )
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    d.qfrc_applied[:] = [280.0, 0.0]
    for _ in range(200):
        mujoco.mj_step(m, d)
    assert np.linalg.norm(d.site_xpos[0] - d.site_xpos[1]) < 1e-7


@pytest.mark.parametrize("timestep", [5e-4, 2.5e-4])
def test_the_scene_ties_the_hand_with_the_cuff_solref(timestep: float) -> None:
    """The compiled coupled scene's hand-handle connect carries (-1/h^2, -1/h) at its step."""
    cfg = TwinConfig().with_overrides(profile_overrides("relaxed") | {"physics.timestep": timestep})
    m = BatchedPlant.from_scene("coupled", cfg).model
    eq = m.equality("arm_hand_cuff")
    np.testing.assert_allclose(eq.solref, [-1 / timestep**2, -1 / timestep], rtol=1e-12)
    np.testing.assert_allclose(eq.solimp, CUFF_SOLIMP)


def test_an_open_hand_connect_is_invalid_and_says_what_keeps_it_closed() -> None:
    """A record whose hand gap exceeds 1e-5 m in the window is invalid; the reason names the
    hand_gap and the remedy (a smaller physics.timestep: the gap goes as h^2)."""
    from experiments.scoring import evaluate
    from experiments.spec import RunSpec

    spec = RunSpec(
        twin={"patient": {"profile": "relaxed"}}, controller="pid", duration=0.4, score_start=0.2
    )
    res = run_spec(spec)
    assert res.ok and res.record["hand_gap"].max() < 1e-6
    rec = res.record
    rec.channels["hand_gap"] = rec["hand_gap"].copy()
    rec.channels["hand_gap"][-1] = 2e-5
    bad = evaluate(spec, rec)
    assert bad.status == "invalid"
    assert "hand_gap 2e-05 > 1e-05 m" in bad.reason and "physics.timestep" in bad.reason
