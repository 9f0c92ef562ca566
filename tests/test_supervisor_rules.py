"""Every threshold, clamp, escalation-set member and completion rule of the supervisor, one at a
time, on scripted signals (no physics).

The supervisor (:class:`twin.supervisor.Supervisor`) is driven by a scripted plant: the test
sets what its microcontroller would read at each of its instants (encoder angles, motor
currents, bus voltage, heartbeat, command) and checks the instant it trips, its reason and what
it asks of the drive against values worked out here by hand (the thresholds' definitions in
``docs/faults.md``), one check enabled at a time (the others out of reach).  Each test is a
boundary: the stimulus just below the threshold must not trip, just above it must, at the
instant the rule's definition gives; so a changed threshold, comparison, clamp, persistence
count, escalation-set member or completion rule fails a test here (the mutants tried are listed
in the notes of issue 25).  The whole file runs in about a second.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from twin.config import TwinConfig
from twin.errors import ConfigError
from twin.kinematics import forward
from twin.plant import DRIVE_NORMAL, DRIVE_OPEN, DRIVE_SHORT
from twin.supervisor import ARMED, CHECKS, SAFE, STOPPING, Supervisor, SupervisorConfig

NAMES = ("q1", "q12")
TS = 0.005  #: the scripted loop's tick (s) = the supervisor's period: one instant per tick
DT = 0.0005  #: its physics step (s)
CAL = TwinConfig()
R = float(CAL.motor.resistance)
KN = float(CAL.motor.output_constant)
PWM_MAX = float(CAL.driver.pwm_max)
DEADZONE = float(CAL.driver.deadzone)
BUS = float(CAL.driver.supply_voltage)
#: A pose well inside the workspace (handle radius 0.33 m, coupler angle -0.2 rad).
POSE = np.array([0.8, 0.6])
COUPLER = abs(POSE[1] - POSE[0])

#: Every check out of reach, so that one check at a time can be enabled at its default.
BLIND: dict[str, Any] = {
    "watchdog_timeout": 10.0,
    "heartbeat_missed_max": 1e3,
    "supply_min": 0.01,
    "frozen_time": 10.0,
    "runaway_margin": 1e3,
    "emf_tol": 1e3,
    "current_max": 1e3,
    "i2t_budget": 1e6,
    "following_error_max": 10.0,
    "speed_max": 100.0,
    "workspace_radii": (0.0, 10.0),
    "coupler_max": 10.0,
    "force_max": 1e4,
    "force_override": True,
    "yield_force": 70.0,
    "force_crosscheck_tol": 1e6,
}
DEFAULT = SupervisorConfig()
#: The rules are stated on the one-channel supervisor (the controller's encoder, pwm_runaway over
#: ``persist``) with one stop for every trip; the tests of its own encoder, of the one-instant
#: runaway check and of the cause-aware reactions set them (and the defaults' own tests below).
ONE_CHANNEL = {"own_encoder_counts": 0.0, "runaway_persist": None, "reaction": "category"}
#: The supervisor's current sensing without offset and noise (the rules on exact signals).
EXACT = {"current_offset": 0.0, "current_noise": 0.0}

#: The reasons after which a category-1 stop must not decelerate through the drive (the
#: encoder or the drive implausible, an overcurrent, the bus low): docs/faults.md section 2.
ESCALATING = {
    "supply",
    "encoder_frozen",
    "pwm_runaway",
    "emf_plausibility",
    "current",
    "encoder_disagreement",
}


class ScriptPlant:
    """What the supervisor reads and writes of a plant, set by the test (a batch of ``nsim``)."""

    joint_names = NAMES
    timestep = DT

    def __init__(self, nsim: int = 1, *, grip: bool = False) -> None:
        self.nsim = nsim
        #: a grip force sensor (a patient at the handle) or none
        self.patient_index = object() if grip else None
        self.F = np.zeros((nsim, 2))
        self.q = np.tile(POSE, (nsim, 1))
        #: the true joint angles (the supervisor's own encoder reads them), rad
        self.q_true = self.q.copy()
        self.i = np.zeros((nsim, 2))
        self.bus = np.full((nsim, 2), BUS)
        self.held = np.zeros((nsim, 2))
        self.applied: list[np.ndarray] = []
        self.mode = np.full((nsim, 2), DRIVE_NORMAL)

    def measure(self) -> np.ndarray:
        return self.q * np.asarray(CAL.encoder.direction(NAMES), dtype=float)

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.q_true.copy(), np.zeros_like(self.q_true)

    def drive_signals(self) -> dict[str, np.ndarray]:
        return {"current": self.i.copy(), "supply_voltage": self.bus.copy()}

    def interaction_force_sensor(self) -> np.ndarray:
        return self.F.copy()

    def latched_command(self) -> np.ndarray:
        return self.held.copy()

    def apply(self, u: Any) -> None:
        self.held = np.array(u, dtype=float).reshape(self.nsim, 2)
        self.applied.append(self.held.copy())

    def set_drive(self, *, stuck: Any, supply: Any, mode: Any) -> None:
        self.mode = np.array(mode).reshape(self.nsim, 2)


@dataclass(eq=False)  # hashed by identity: twin.faults keeps each loop's drive state by it
class ScriptLoop:
    plant: ScriptPlant
    n: int
    Ts: float = TS
    nstep: int = round(TS / DT)
    q_ref: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.q_ref = np.tile(POSE, (self.n, 1))


@dataclass
class Script:
    """Per instant ``k`` (t = k TS) the signals; each callable returns (nsim, 2) or a scalar."""

    q: Callable[[float], Any] = lambda t: POSE
    i: Callable[[float], Any] = lambda t: 0.0
    bus: Callable[[float], Any] = lambda t: BUS
    u: Callable[[float], Any] = lambda t: 0.0
    beat: Callable[[float], bool] = lambda t: True
    q_ref: Callable[[float], Any] | None = None
    #: the grip sensor's force (N, xy), None: no force sensor
    F: Callable[[float], Any] | None = None
    #: the true joint angles (rad) where they differ from the controller's encoder ``q``
    q_true: Callable[[float], Any] | None = None


@dataclass
class Trace:
    t: np.ndarray
    state: np.ndarray  # (n, nsim)
    reason: np.ndarray
    sup: Supervisor
    plant: ScriptPlant

    def trip(self, s: int = 0) -> tuple[float | None, str | None]:
        """The first instant the twin is not armed, and its reason."""
        k = np.flatnonzero(self.state[:, s] != ARMED)
        if not len(k):
            return None, None
        return float(self.t[k[0]]), CHECKS[int(self.reason[k[0], s]) - 1]


def run(
    settings: dict[str, Any],
    script: Script,
    *,
    n: int = 80,
    nsim: int = 1,
    delay: int = 0,
    cal: TwinConfig = CAL,
) -> Trace:
    """Drive a fresh supervisor through ``n`` scripted instants.

    ``delay``: the ticks between the supervisor's command and the duty the driver latches (a
    sensing stage's delay after the supervisor), 0 or 1.
    """
    # exact current readings unless a test asks for the supervisor's own sensing
    cfg = SupervisorConfig.from_dict({"period": TS, **ONE_CHANNEL, **EXACT, **settings})
    plant = ScriptPlant(nsim, grip=script.F is not None)
    loop = ScriptLoop(plant, n)
    if script.q_ref is not None:
        loop.q_ref = np.array([np.broadcast_to(script.q_ref(k * TS), (2,)) for k in range(n)])
    beats = [bool(script.beat(k * TS)) for k in range(n)]
    sup = Supervisor(cfg, calibration=cal, heartbeat=lambda k: np.full(nsim, beats[k]))
    sup.reset(loop)  # type: ignore[arg-type]
    state, reason = np.zeros((n, nsim), dtype=int), np.zeros((n, nsim), dtype=int)
    previous = np.zeros((nsim, 2))
    for k in range(n):
        t = k * TS
        plant.q = np.broadcast_to(np.asarray(script.q(t), dtype=float), (nsim, 2)).copy()
        q_true = script.q if script.q_true is None else script.q_true
        plant.q_true = np.broadcast_to(np.asarray(q_true(t), dtype=float), (nsim, 2)).copy()
        plant.i = np.broadcast_to(np.asarray(script.i(t), dtype=float), (nsim, 2)).copy()
        plant.bus = np.broadcast_to(np.asarray(script.bus(t), dtype=float), (nsim, 2)).copy()
        if script.F is not None:
            plant.F = np.broadcast_to(np.asarray(script.F(t), dtype=float), (nsim, 2)).copy()
        u = np.broadcast_to(np.asarray(script.u(t), dtype=float), (nsim, 2)).copy()
        u = sup.command(k, t, plant.measure(), u)
        u = np.array(u, dtype=float).reshape(nsim, 2)
        plant.held = previous if delay else u  # what the driver latches this tick
        previous = u
        for j in sup.interrupts(k, loop.nstep):
            sup.on_interrupt(k, j, plant)
        state[k], reason[k] = sup.state, sup.reason
    return Trace(np.arange(n) * TS, state, reason, sup, plant)


def moving(w: tuple[float, float], t0: float = 0.0) -> Callable[[float], Any]:
    """Angles moving at constant joint speeds ``w`` (rad/s) from ``t0`` on."""
    return lambda t: POSE + np.asarray(w) * max(t - t0, 0.0)


def only(**own: Any) -> dict[str, Any]:
    """The blind settings with the named checks at the given values."""
    return {**BLIND, **own}


def after(t0: float, a: Any, b: Any = 0.0) -> Callable[[float], Any]:
    """``b`` before ``t0``, ``a`` from ``t0`` on."""
    return lambda t: a if t >= t0 - 1e-12 else b


def close(t: float | None, expected: float) -> bool:
    return t is not None and abs(t - expected) < 1e-9


# ------------------------------------------------------------------------------ the checks
T0 = 0.1  #: onset of each scripted stimulus (s)


def test_quiet_script_never_trips_at_the_defaults() -> None:
    assert run({}, Script(), n=200).trip() == (None, None)


def test_watchdog_trips_at_the_first_instant_more_than_the_timeout_after_the_last_beat() -> None:
    tr = run(only(watchdog_timeout=DEFAULT.watchdog_timeout), Script(beat=lambda t: t < T0))
    last_beat = T0 - TS
    # strictly more than 50 ms: the instant at exactly 50 ms does not trip, the next one does
    assert close(tr.trip()[0], last_beat + DEFAULT.watchdog_timeout + TS)
    assert tr.trip()[1] == "watchdog"
    # a beat every other instant (10 ms gaps) is below the 50 ms timeout
    assert (
        run(only(watchdog_timeout=0.05), Script(beat=lambda t: round(t / TS) % 2 == 0)).trip()[0]
        is None
    )


def test_heartbeat_counter_catches_a_controller_at_half_rate() -> None:
    """Every other tick without a command: the timeout never sees a gap longer than 2 ticks,
    the counter sees half of its window's ticks missed (> heartbeat_missed_max)."""
    half = Script(beat=lambda t: round(t / TS) % 2 == 0)
    settings = {**BLIND, "heartbeat_missed_max": DEFAULT.heartbeat_missed_max}
    n_window = round(DEFAULT.heartbeat_window / TS)
    tr = run(settings, half, n=n_window + 10)
    # judged once the window is full (tick n_window - 1), with n_window / 2 missed > 2
    assert tr.trip() == (pytest.approx((n_window - 1) * TS), "watchdog")
    assert close(tr.trip()[0], (n_window - 1) * TS)


@pytest.mark.parametrize(("missed", "trips"), [(3, True), (2, False)])
def test_heartbeat_counter_allows_heartbeat_missed_max(missed: int, trips: bool) -> None:
    # `missed` ticks without a command in one window, from tick 60 (after the first full window)
    k0 = 60
    script = Script(beat=lambda t: not (k0 <= round(t / TS) < k0 + missed))
    settings = {**BLIND, "heartbeat_missed_max": DEFAULT.heartbeat_missed_max}
    t, reason = run(settings, script, n=120).trip()
    assert (reason == "watchdog") == trips
    if trips:  # the 3rd miss, at k0 + 2
        assert close(t, (k0 + missed - 1) * TS)


@pytest.mark.parametrize(
    ("fraction", "trips"), [(0.79, True), (0.799, True), (0.81, False), (0.8, False)]
)
def test_supply_trips_below_the_fraction_of_nominal(fraction: float, trips: bool) -> None:
    tr = run(only(supply_min=DEFAULT.supply_min), Script(bus=after(T0, fraction * BUS, BUS)))
    assert tr.trip() == ((T0, "supply") if trips else (None, None))


def test_supply_trips_on_one_joints_bus() -> None:
    bus = after(T0, np.array([BUS, 0.5 * BUS]), BUS)
    assert run(only(supply_min=DEFAULT.supply_min), Script(bus=bus)).trip() == (T0, "supply")


def _frozen_at(t0: float) -> Callable[[float], Any]:
    """q1's count moving at 0.01 rad/s until the instant before ``t0``, unchanged from ``t0``."""
    return lambda t: POSE + np.array([0.01 * min(t, t0 - TS), 0.0])


def test_encoder_frozen_trips_after_the_frozen_time_under_current() -> None:
    settings = only(frozen_time=DEFAULT.frozen_time, frozen_current=DEFAULT.frozen_current)
    # 1.01 A with no command: the back-EMF speed R i / (K N) = 1.26 rad/s says the shaft turns
    current = lambda t: np.array([DEFAULT.frozen_current * 1.01, 0.0])  # noqa: E731
    tr = run(settings, Script(i=current, q=_frozen_at(T0)))
    # unchanged from T0 on; trips once frozen_time has passed (>=)
    assert tr.trip()[1] == "encoder_frozen"
    assert close(tr.trip()[0], T0 + DEFAULT.frozen_time)
    # at (not above) frozen_current, or with the count moving, no trip
    at = lambda t: np.array([DEFAULT.frozen_current, 0.0])  # noqa: E731
    assert run(settings, Script(i=at, q=_frozen_at(T0))).trip()[0] is None
    assert run(settings, Script(i=current, q=moving((0.01, 0.0)))).trip()[0] is None
    # the count stuck on the other joint while q1 carries the current: no trip
    q12_stuck = lambda t: POSE + np.array([0.01 * t, 0.0])  # noqa: E731
    assert run(settings, Script(i=current, q=q12_stuck)).trip()[0] is None
    q1_stuck = lambda t: POSE + np.array([0.0, 0.01 * t])  # noqa: E731
    assert run(settings, Script(i=current, q=q1_stuck)).trip()[1] == "encoder_frozen"


def test_encoder_frozen_spares_a_stalled_shaft() -> None:
    """A shaft held still (a rigid arm) under a command whose voltage the current explains,
    ``V_cmd = R i`` (no back-EMF): the count is rightly still, no trip; the same current with
    no command (the winding's balance says it turns at R i / (K N)) trips."""
    settings = only(frozen_time=DEFAULT.frozen_time)
    u = 100.0  # counts: V_cmd from the driver's dead zone and full scale
    v_cmd = BUS * (u - DEADZONE) / (PWM_MAX - DEADZONE)
    drv = float(np.asarray(CAL.driver.direction(NAMES), dtype=float)[0])
    i_stall = drv * v_cmd / R  # the current the command drives through a standing motor
    stalled = Script(u=lambda t: np.array([u, 0.0]), i=lambda t: np.array([i_stall, 0.0]))
    assert run(settings, stalled).trip()[0] is None
    assert run(settings, Script(i=lambda t: np.array([i_stall, 0.0]))).trip()[1] == (
        "encoder_frozen"
    )


@pytest.mark.parametrize(("side", "trips"), [(1.02, True), (0.98, False)])
def test_encoder_frozen_needs_the_back_emf_speed(side: float, trips: bool) -> None:
    # frozen_current low, so that a back-EMF speed near frozen_emf_speed (0.3 rad/s) needs
    # only 0.24 A: |w_emf| = R i / (K N)
    i = side * DEFAULT.frozen_emf_speed * KN / R
    settings = only(frozen_time=DEFAULT.frozen_time, frozen_current=0.1)
    tr = run(settings, Script(i=lambda t: np.array([i, 0.0]), q=_frozen_at(T0)))
    assert (tr.trip()[1] == "encoder_frozen") == trips


def test_encoder_frozen_restarts_its_timer_when_the_current_drops() -> None:
    settings = only(frozen_time=DEFAULT.frozen_time)
    # 1.5 A for 40 ms, 10 ms at 0 A, then 1.5 A again: the timer restarts at the second onset
    t1 = T0 + 0.05
    current = lambda t: np.array([1.5 if (T0 <= t < T0 + 0.04 or t >= t1 - 1e-12) else 0.0, 0])  # noqa: E731
    assert close(run(settings, Script(i=current)).trip()[0], t1 + DEFAULT.frozen_time)


def _runaway_bound(u: float, w: float) -> float:
    """|V_cmd| / R + K N |w| / R + margin, V_cmd from the driver's dead zone and full scale."""
    v = BUS * max(abs(u) - DEADZONE, 0.0) / (PWM_MAX - DEADZONE)
    return (v + KN * abs(w)) / R + DEFAULT.runaway_margin


@pytest.mark.parametrize(("u", "w"), [(0.0, 0.0), (150.0, 0.0), (0.0, 2.0), (-120.0, -1.0)])
@pytest.mark.parametrize("side", [1.01, 0.99])
def test_pwm_runaway_bound_and_persistence(u: float, w: float, side: float) -> None:
    settings = only(runaway_margin=DEFAULT.runaway_margin, persist=DEFAULT.persist)
    i_q1 = side * _runaway_bound(u, w)
    script = Script(
        q=moving((w, 0.0)), u=lambda t: np.array([u, 0.0]), i=after(T0, np.array([i_q1, 0.0]))
    )
    t, reason = run(settings, script).trip()
    if side < 1:
        assert t is None
    else:  # the persist time is 3 instants: the third consecutive one trips
        n_persist = round(DEFAULT.persist / TS)
        assert reason == "pwm_runaway" and close(t, T0 + (n_persist - 1) * TS)


@pytest.mark.parametrize(("runaway_persist", "n"), [(None, 3), (0.005, 1), (0.01, 2), (0.02, 4)])
def test_pwm_runaway_has_its_own_persistence(runaway_persist: float | None, n: int) -> None:
    """runaway_persist (None: persist, 15 ms) in instants of 5 ms: the n-th consecutive instant
    above the bound trips; the other persistent checks keep persist (here the back-EMF check is
    out of reach)."""
    settings = only(
        runaway_margin=DEFAULT.runaway_margin, persist=0.015, runaway_persist=runaway_persist
    )
    high = _runaway_bound(0.0, 0.0) * 1.1
    t, reason = run(settings, Script(i=after(T0, np.array([high, 0.0])))).trip()
    assert reason == "pwm_runaway" and close(t, T0 + (n - 1) * TS)


@pytest.mark.parametrize("bad", [0.0, -0.005, float("nan"), "5 ms"])
def test_runaway_persist_must_be_a_positive_time_or_none(bad: Any) -> None:
    with pytest.raises(ConfigError, match=r"supervisor\.runaway_persist"):
        SupervisorConfig.from_dict({"runaway_persist": bad})
    assert SupervisorConfig.from_dict({"runaway_persist": None}).runaway_persist is None


def test_pwm_runaway_counter_restarts_after_one_plausible_instant() -> None:
    settings = only(runaway_margin=DEFAULT.runaway_margin)
    high = _runaway_bound(0.0, 0.0) * 1.1
    # 2 instants above, 1 below, 2 above, ...: never 3 in a row
    cur = lambda t: np.array([high if round(t / TS) % 3 else 0.0, 0.0])  # noqa: E731
    assert run(settings, Script(i=cur)).trip()[0] is None


@pytest.mark.parametrize(("side", "trips"), [(1.01, True), (0.99, False), (-1.01, True)])
def test_emf_plausibility_tolerance_window_and_persistence(side: float, trips: bool) -> None:
    # the encoder moves at w = side x emf_tol on q1 with no current and no command: back-EMF
    # speed 0
    w = side * DEFAULT.emf_tol
    settings = only(
        emf_tol=DEFAULT.emf_tol, speed_window=DEFAULT.speed_window, persist=DEFAULT.persist
    )
    t, reason = run(settings, Script(q=moving((w, 0.0), T0))).trip()
    if not trips:
        assert t is None
        return
    # the encoder's speed over the 20 ms window exceeds emf_tol once the window's mean does:
    # |w| (t - T0) / 0.02 > emf_tol (a 4-instant window: from t = T0 + 0.02 on with |side| =
    # 1.01), then 3 instants in a row
    W, n_persist = round(DEFAULT.speed_window / TS), round(DEFAULT.persist / TS)
    assert reason == "emf_plausibility"
    assert close(t, T0 + W * TS + (n_persist - 1) * TS)


def test_emf_plausibility_waits_for_a_full_window() -> None:
    # a jump of the count at the first instants: no speed window yet, no trip
    settings = only(emf_tol=DEFAULT.emf_tol)
    q = lambda t: POSE + (np.array([0.5, 0]) if t >= TS else 0.0)  # noqa: E731
    # instants 1..3 see the jump in a partial window; the window is full only at instant 4
    assert run(settings, Script(q=q), n=4).trip()[0] is None


def test_emf_plausibility_counter_restarts_after_one_plausible_instant() -> None:
    """Two implausible instants, two plausible, ...: never ``persist`` (3) in a row."""
    # a one-instant window (speed_window = period): the back-EMF speed is the mean of two
    # instants; a current I with R I / (K N) = 1.6 emf_tol on 3 of every 4 instants gives means
    # of 1.6 emf_tol (implausible) at the 2nd and 3rd and 0.8 emf_tol (plausible) at the others
    current = 1.6 * DEFAULT.emf_tol * KN / R
    i = lambda t: np.array([current if round(t / TS) % 4 else 0.0, 0.0])  # noqa: E731
    settings = only(emf_tol=DEFAULT.emf_tol, speed_window=TS)
    assert run(settings, Script(i=i)).trip()[0] is None
    # three in a row (4 of every 5 instants) trips
    i3 = lambda t: np.array([current if round(t / TS) % 5 else 0.0, 0.0])  # noqa: E731
    assert run(settings, Script(i=i3)).trip()[1] == "emf_plausibility"


def test_emf_plausibility_counts_the_back_emf_speed() -> None:
    """A current the encoder's speed explains, ``i = -K N w / R``, is plausible."""
    w = 3.0
    settings = only(emf_tol=DEFAULT.emf_tol)
    explained = Script(q=moving((w, 0.0)), i=lambda t: np.array([-KN * w / R, 0.0]))
    assert run(settings, explained).trip()[0] is None
    unexplained = Script(q=moving((w, 0.0)), i=lambda t: np.array([+KN * w / R, 0.0]))
    assert run(settings, unexplained).trip()[1] == "emf_plausibility"


@pytest.mark.parametrize(
    ("i", "trips"),
    [
        (DEFAULT.current_max * 1.001, True),
        (DEFAULT.current_max, False),
        (DEFAULT.current_max * 0.999, False),
        (-DEFAULT.current_max * 1.001, True),
    ],
)
def test_current_trips_above_the_peak(i: float, trips: bool) -> None:
    tr = run(only(current_max=DEFAULT.current_max), Script(i=after(T0, np.array([0.0, i]))))
    assert tr.trip() == ((T0, "current") if trips else (None, None))


def test_i2t_trips_when_the_integral_passes_the_budget() -> None:
    # i = 6 A against i_cont = 4 A: +20 A² per second, 0.1 A²s per 5 ms instant; budget 0.55 A²s
    # is passed at the 6th instant with current (0.6 > 0.55)
    settings = only(i2t_current=4.0, i2t_budget=0.55)
    tr = run(settings, Script(i=after(T0, np.array([6.0, 0.0]))))
    assert tr.trip()[1] == "i2t" and close(tr.trip()[0], T0 + 5 * TS)


def test_i2t_integral_is_clamped_at_zero() -> None:
    """A cool motor stores no thermal credit: a second at 0 A (which an unclamped integral counts
    as -16 A²s) does not delay the trip of a later overload."""
    settings = only(i2t_current=4.0, i2t_budget=0.55)
    t1 = 1.0
    tr = run(settings, Script(i=after(t1, np.array([6.0, 0.0]))), n=300)
    assert close(tr.trip()[0], t1 + 5 * TS)
    # and the integral never went below zero
    assert np.all(tr.sup.i2t >= 0.0)


def test_i2t_current_is_the_continuous_rating() -> None:
    # 4.05 A against 4 A: 0.4025 A² / s; 0.55 A²s passed after 1.366 s (273.2 -> 274th instant)
    settings = only(i2t_current=4.0, i2t_budget=0.55)
    tr = run(settings, Script(i=lambda t: np.array([4.05, 0.0])), n=400)
    n_expected = int(np.floor(0.55 / ((4.05**2 - 16.0) * TS))) + 1
    assert close(tr.trip()[0], (n_expected - 1) * TS)
    assert run(settings, Script(i=lambda t: np.array([4.0, 0.0])), n=400).trip()[0] is None


@pytest.mark.parametrize(("err", "trips"), [(0.101, True), (0.099, False), (-0.101, True)])
@pytest.mark.parametrize("joint", [0, 1])
def test_following_error_trips_above_its_maximum(err: float, trips: bool, joint: int) -> None:
    off = np.zeros(2)
    off[joint] = err
    tr = run(
        only(following_error_max=DEFAULT.following_error_max),
        Script(q_ref=after(T0, POSE + off, POSE)),
    )
    assert tr.trip() == ((T0, "following_error") if trips else (None, None))


def _handle_speed(w: np.ndarray) -> float:
    """|d FK / dt| by a central difference of the forward kinematics (independent of J)."""
    h = 1e-7
    a = forward(*(POSE - h * w))
    b = forward(*(POSE + h * w))
    return float(np.linalg.norm(np.asarray(b) - np.asarray(a)) / (2 * h))


@pytest.mark.parametrize("side", [1.03, 0.97])
@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.0, 1.0), (0.6, -0.8)])
def test_speed_trips_above_the_handle_speed(side: float, direction: tuple[float, float]) -> None:
    d = np.asarray(direction)
    w = d * side * DEFAULT.speed_max / _handle_speed(d)
    # a 20 ms speed filter and a few instants past the full window only: the pose (and so the
    # Jacobian) barely moves
    window = 0.02
    n = round(T0 / TS) + round(window / TS) + 1
    tr = run(
        only(speed_max=DEFAULT.speed_max, speed_filter=window), Script(q=moving(tuple(w), T0)), n=n
    )
    if side < 1:
        assert tr.trip()[0] is None
    else:  # the window's speed: side * v (t - T0) / 0.02 passes v once the window is full
        W = round(window / TS)
        assert tr.trip()[1] == "speed" and close(tr.trip()[0], T0 + W * TS)


def test_speed_filter_window_delays_a_runaway_by_its_length() -> None:
    d = np.array([1.0, 0.0])
    w = d * 1.5 * DEFAULT.speed_max / _handle_speed(d)
    tr = run(only(speed_max=DEFAULT.speed_max), Script(q=moving(tuple(w), T0)), n=120)
    # the 0.2 s mean of a speed 1.5 x the limit from T0 passes the limit once 1/1.5 of the
    # window has the motion: T0 + 0.2 / 1.5 = T0 + 0.133 s (the pose moves: within 2 instants)
    assert tr.trip()[1] == "speed"
    assert abs(tr.trip()[0] - (T0 + DEFAULT.speed_filter / 1.5)) <= 2 * TS + 1e-9


def test_speed_filter_averages_out_a_tremor() -> None:
    """A 5 Hz oscillation of q1 about the pose with a peak handle speed 3 x the limit: no trip
    through the default 0.2 s window (one period), a trip through a 20 ms one."""
    d = np.array([1.0, 0.0])
    w_peak = 3.0 * DEFAULT.speed_max / _handle_speed(d)
    f = 5.0
    q = lambda t: POSE + d * w_peak / (2 * np.pi * f) * np.sin(2 * np.pi * f * t)  # noqa: E731
    assert run(only(speed_max=DEFAULT.speed_max), Script(q=q), n=200).trip()[0] is None
    tr = run(only(speed_max=DEFAULT.speed_max, speed_filter=0.02), Script(q=q), n=200)
    assert tr.trip()[1] == "speed"


def test_speed_and_following_error_judge_the_commanded_reference() -> None:
    """The compliant frame: the controller's setpoint q_cmd = q_ref + shift.  The handle moving
    with the shift (the robot yielding to the hand) is neither a following error nor robot
    speed; the same motion against an unshifted reference is both."""
    d = np.array([1.0, 0.0])
    w = d * 2.0 * DEFAULT.speed_max / _handle_speed(d)
    q = moving(tuple(w), T0)  # the handle yields from T0 on at 2 x the speed limit
    settings = only(speed_max=DEFAULT.speed_max, following_error_max=0.1)
    n = 120
    cfg = SupervisorConfig.from_dict({"period": TS, **ONE_CHANNEL, **EXACT, **settings})
    for commanded, trips in ((True, False), (False, True)):
        plant = ScriptPlant(1)
        loop = ScriptLoop(plant, n)
        cmd = {"q": POSE}
        sup = Supervisor(cfg, calibration=CAL, commanded=(lambda: cmd["q"]) if commanded else None)
        sup.reset(loop)  # type: ignore[arg-type]
        for k in range(n):
            t = k * TS
            plant.q = np.asarray(q(t), dtype=float)[None, :]
            cmd["q"] = np.asarray(q(t), dtype=float)[None, :]  # the admittance's shifted setpoint
            sup.command(k, t, plant.measure(), np.zeros((1, 2)))
            for j in sup.interrupts(k, loop.nstep):
                sup.on_interrupt(k, j, plant)
        assert bool(sup.state[0] != ARMED) == trips, commanded


def test_speed_waits_for_a_full_window() -> None:
    q = lambda t: POSE + (np.array([0.2, 0.2]) if t >= TS else 0.0)  # noqa: E731
    settings = only(speed_max=DEFAULT.speed_max, speed_filter=0.02)
    assert run(settings, Script(q=q), n=4).trip()[0] is None


def _radius() -> float:
    return float(np.linalg.norm(forward(*POSE)))


@pytest.mark.parametrize(
    ("settings", "trips"),
    [
        ({"workspace_radii": (0.0, _radius() * 0.99)}, True),
        ({"workspace_radii": (0.0, _radius() * 1.01)}, False),
        ({"workspace_radii": (_radius() * 1.01, 1.0)}, True),
        ({"workspace_radii": (_radius() * 0.99, 1.0)}, False),
        ({"workspace_radii": (0.0, _radius() + 0.01), "workspace_margin": 0.011}, True),
        ({"workspace_radii": (0.0, _radius() + 0.01), "workspace_margin": 0.009}, False),
        ({"workspace_radii": (_radius() - 0.01, 1.0), "workspace_margin": 0.011}, True),
        ({"workspace_radii": (_radius() - 0.01, 1.0), "workspace_margin": 0.009}, False),
        ({"coupler_max": COUPLER * 0.99}, True),
        ({"coupler_max": COUPLER * 1.01}, False),
        ({"joint_range": {"q1": (POSE[0] + 0.01, 2.0)}}, True),
        ({"joint_range": {"q1": (-2.0, POSE[0] - 0.01)}}, True),
        ({"joint_range": {"q12": (-2.0, POSE[1] - 0.01)}}, True),
        ({"joint_range": {"q1": (POSE[0] - 0.01, POSE[0] + 0.01)}}, False),
    ],
)
def test_envelope_radii_margin_coupler_and_joint_ranges(settings: dict, trips: bool) -> None:
    tr = run({**BLIND, **settings}, Script(), n=3)
    assert tr.trip() == ((0.0, "envelope") if trips else (None, None))


def test_reason_is_the_first_failing_check_in_priority_order() -> None:
    # current (6th) and following error (8th) at the same instant: current; following error and
    # speed (9th): following error
    both = only(current_max=DEFAULT.current_max, following_error_max=0.1)
    s = Script(i=after(T0, np.array([11.0, 0.0])), q_ref=after(T0, POSE + 0.2, POSE))
    assert run(both, s).trip() == (T0, "current")
    assert list(CHECKS) == [
        "watchdog",
        "supply",
        "encoder_frozen",
        "pwm_runaway",
        "emf_plausibility",
        "current",
        "i2t",
        "following_error",
        "speed",
        "envelope",
        "force",
        "force_crosscheck",
        "encoder_disagreement",
    ]


# ------------------------------------------------------------------------------ the stops
#: The supervisor's own encoder, exact (no offset, no noise) at a resolution far below the tests'
#: 1 mrad steps, the disagreement at its default.
OWN: dict[str, Any] = {
    "own_encoder_counts": 2**24,
    "own_encoder_offset": 0.0,
    "own_encoder_noise": 0.0,
    "encoder_disagreement_max": DEFAULT.encoder_disagreement_max,
}


#: One scripted stimulus per check that trips it (with the check at the given setting, the rest
#: blind), the encoder's speed plausible with the back-EMF at the trip instant.
TRIGGERS: dict[str, tuple[dict[str, Any], Script]] = {
    "watchdog": ({"watchdog_timeout": 0.05}, Script(beat=lambda t: t < T0)),
    "supply": ({"supply_min": 0.8}, Script(bus=after(T0, 0.5 * BUS, BUS))),
    "encoder_frozen": ({"frozen_time": 0.05}, Script(i=after(T0, np.array([2.0, 0.0])))),
    "pwm_runaway": ({"runaway_margin": 1.5}, Script(i=after(T0, np.array([3.0, 0.0])))),
    "emf_plausibility": ({"emf_tol": 1.0}, Script(q=moving((3.0, 0.0), T0))),
    "current": ({"current_max": 10.4}, Script(i=after(T0, np.array([11.0, 0.0])))),
    "i2t": ({"i2t_budget": 0.5}, Script(i=after(T0, np.array([6.0, 0.0])))),
    "following_error": ({"following_error_max": 0.1}, Script(q_ref=after(T0, POSE + 0.2, POSE))),
    "speed": ({"speed_max": 0.25}, Script(q=moving((3.0, 0.0), T0))),
    "envelope": ({"joint_range": {"q1": (-2.0, POSE[0] + 0.05)}}, Script(q=moving((1.0, 0.0), T0))),
    "force": ({"force_max": 140.0}, Script(F=after(T0, np.array([150.0, 0.0]), np.zeros(2)))),
    "force_crosscheck": (
        {"force_crosscheck_tol": 60.0},
        Script(F=after(T0, np.array([0.0, 80.0]), np.zeros(2))),
    ),
    # the controller's encoder frozen at POSE, the joint (its own encoder) moving at 1 rad/s
    "encoder_disagreement": ({**OWN}, Script(q_true=moving((1.0, 0.0), T0))),
}


def test_every_check_has_a_trigger() -> None:
    assert sorted(TRIGGERS) == sorted(CHECKS)
    for check, (own, script) in TRIGGERS.items():
        assert run(only(**own), script).trip()[1] == check


@pytest.mark.parametrize("check", CHECKS)
def test_category_1_escalates_exactly_on_the_untrustworthy_reasons(check: str) -> None:
    own, script = TRIGGERS[check]
    tr = run(only(**own, stop_category=1), script)
    t, reason = tr.trip()
    assert reason == check
    k = round(t / TS)
    expected = SAFE if check in ESCALATING else STOPPING
    assert tr.state[k, 0] == expected, (check, tr.state[k, 0])


def test_category_1_escalates_when_encoder_and_back_emf_disagree_at_the_trip() -> None:
    # a following-error trip (not escalating by its reason) while q1's encoder moves at 3 rad/s
    # with no current: the encoder/back-EMF mismatch (3 > emf_tol) makes it category 0
    script = Script(q=moving((3.0, 0.0)), q_ref=after(T0, POSE + 10.0, POSE))
    tr = run(only(following_error_max=0.1, emf_tol=1.0, persist=1.0, stop_category=1), script)
    assert tr.trip()[1] == "following_error"
    assert tr.state[round(T0 / TS), 0] == SAFE
    # the same with emf_tol above the mismatch: a deceleration
    tr = run(only(following_error_max=0.1, emf_tol=3.5, persist=1.0, stop_category=1), script)
    assert tr.state[round(T0 / TS), 0] == STOPPING


@pytest.mark.parametrize(("stop0", "mode"), [("open", DRIVE_OPEN), ("short", DRIVE_SHORT)])
def test_category_0_sets_every_winding_at_the_trip_instant(stop0: str, mode: int) -> None:
    own, script = TRIGGERS["current"]
    tr = run(only(**own, stop0=stop0), script)
    assert tr.trip() == (T0, "current")
    assert np.all(tr.plant.mode == mode)
    k = round(T0 / TS)
    assert np.all(tr.state[k:] == SAFE)  # latched
    assert np.all(tr.sup.u == 0.0)


def test_category_0_is_latched_after_the_stimulus_ends() -> None:
    own = {"current_max": 10.4}
    script = Script(i=lambda t: np.array([11.0 if T0 <= t < T0 + 0.01 else 0.0, 0.0]))
    tr = run(only(**own), script)
    assert np.all(tr.state[round(T0 / TS) :] == SAFE)
    tr.sup.rearm()
    assert np.all(tr.sup.state == ARMED) and np.all(tr.sup.drive.sup_mode == DRIVE_NORMAL)
    assert np.all(tr.plant.mode == DRIVE_NORMAL)  # pushed to the drive, not left shorted


def _cat1(script: Script, n: int = 200, **extra: Any) -> Trace:
    return run(only(following_error_max=0.1, stop_category=1, **extra), script, n=n)


def test_category_1_brakes_with_the_decel_gain_then_switches_off_at_decel_time() -> None:
    # the encoder keeps moving at 0.5 rad/s on q1 (no current: an unpowered, coasting joint
    # would; the back-EMF mismatch 0.5 < emf_tol): the brake never slows it, so the stop
    # lasts decel_time, then category 0
    w = (0.5, -0.2)
    script = Script(q=moving(w), q_ref=after(T0, POSE + 10.0, POSE))
    tr = _cat1(script)
    k0 = round(T0 / TS)
    assert tr.state[k0, 0] == STOPPING
    n_decel = round(DEFAULT.decel_time / TS)
    assert np.all(tr.state[k0 : k0 + n_decel, 0] == STOPPING)
    assert np.all(tr.state[k0 + n_decel :, 0] == SAFE)
    assert np.all(tr.plant.mode == DRIVE_OPEN)
    # the brake's duty: -decel_gain * w_enc counts, applied at each instant of the stop
    brake = -DEFAULT.decel_gain * np.asarray(w)
    np.testing.assert_allclose(tr.plant.applied[0][0], brake, rtol=1e-9)
    assert len(tr.plant.applied) == n_decel


def test_category_1_brake_duty_is_clipped_at_full_scale() -> None:
    w = (10.0, 0.0)
    tr = _cat1(Script(q=moving(w), q_ref=after(T0, POSE + 10.0, POSE)), emf_tol=100.0)
    np.testing.assert_allclose(tr.plant.applied[0][0], [-PWM_MAX, 0.0])


def test_category_1_is_done_only_when_every_joint_is_below_the_stop_speed() -> None:
    # q12 slow (below stop_speed) from the start, q1 at 0.5 rad/s until T1, then still
    t1 = T0 + 0.1
    q = lambda t: POSE + np.array([0.5 * min(t, t1), 0.01 * t])  # noqa: E731
    tr = _cat1(Script(q=q, q_ref=after(T0, POSE + 10.0, POSE)))
    k0, k1 = round(T0 / TS), round(t1 / TS)
    assert np.all(tr.state[k0:k1, 0] == STOPPING)  # q12 slow alone does not end the stop
    # q1's 20 ms window speed falls below 0.05 rad/s once the window is past t1: 0.5 x (t1 + 0.02
    # - t) / 0.02 < 0.05 from t > t1 + 0.018, i.e. the instant t1 + 0.02
    W = round(DEFAULT.speed_window / TS)
    k_done = int(np.flatnonzero(tr.state[:, 0] == SAFE)[0])
    assert k_done == k1 + W


def test_category_1_stop_speed_is_the_completion_threshold() -> None:
    # both joints at a steady speed just below / above stop_speed
    for w, done_at_next in ((0.049, True), (0.051, False)):
        tr = _cat1(Script(q=moving((w, 0.0)), q_ref=after(T0, POSE + 10.0, POSE)))
        k0 = round(T0 / TS)
        assert tr.state[k0, 0] == STOPPING  # never done at the trip instant itself
        assert (tr.state[k0 + 1, 0] == SAFE) == done_at_next, w


def test_one_twin_of_a_batch_stops_alone() -> None:
    """Per twin: a trip of twin 1 leaves twin 0 armed and its drive normal."""
    i = lambda t: np.array([[0.0, 0.0], [11.0 if t >= T0 else 0.0, 0.0]])  # noqa: E731
    tr = run(only(current_max=10.4), Script(i=i), nsim=2)
    assert tr.trip(0) == (None, None) and tr.trip(1) == (T0, "current")
    assert np.all(tr.plant.mode[0] == DRIVE_NORMAL) and np.all(tr.plant.mode[1] == DRIVE_OPEN)


def test_a_decelerating_twin_leaves_the_others_command_alone() -> None:
    """Twin 1 stops (category 1, on its envelope); twin 0's latched duty stays the one its
    driver holds (the previous tick's command, through a one-tick delay), not the supervisor's
    copy of this tick's command."""
    cfg = only(joint_range={"q1": (-2.0, POSE[0] + 0.05)}, stop_category=1)
    q = lambda t: np.array([POSE, POSE + np.array([max(t - T0, 0.0), 0.0])])  # noqa: E731
    u = lambda t: np.array([[30.0 + round(t / TS), -40.0], [5.0, 6.0]])  # noqa: E731
    tr = run(cfg, Script(q=q, u=u), nsim=2, delay=1)
    assert tr.trip(0) == (None, None) and tr.trip(1)[1] == "envelope"
    k0 = round(tr.trip(1)[0] / TS)
    assert tr.plant.applied, "the brake was applied"
    for k, held in enumerate(tr.plant.applied, start=k0):
        np.testing.assert_array_equal(held[0], [30.0 + k - 1, -40.0])
        np.testing.assert_allclose(held[1], [-DEFAULT.decel_gain * 1.0, 0.0])


def test_worst_ratio_is_the_value_over_the_threshold_while_armed() -> None:
    # a steady 5.2 A (half of current_max) never trips; the reported worst ratio is 0.5
    tr = run(only(current_max=10.4), Script(i=lambda t: np.array([5.2, -1.0])))
    assert tr.sup.worst[0, CHECKS.index("current")] == pytest.approx(0.5)
    # a following error of 0.05 rad: 0.5 of 0.1 rad
    tr = run(only(following_error_max=0.1), Script(q_ref=lambda t: POSE + np.array([0.0, 0.05])))
    assert tr.sup.worst[0, CHECKS.index("following_error")] == pytest.approx(0.5)


# ------------------------------------------------------------------------------ the hand's force
def _consistent_current(F: np.ndarray, cal: TwinConfig = CAL) -> np.ndarray:
    """The motor currents whose torques J^T F hold the hand force F at the pose (the second
    channel agrees), with the motor mountings of ``cal``."""
    from twin.kinematics import jacobian

    J = jacobian(np.array([POSE[0]]), np.array([POSE[1]]))[0]
    drv = np.asarray(cal.driver.direction(NAMES), dtype=float)
    return (J.T @ F) / (drv * KN)


@pytest.mark.parametrize(("F", "trips"), [(141.0, True), (139.0, False)])
def test_force_trips_above_the_hand_limit(F: float, trips: bool) -> None:
    force = np.array([0.6, -0.8]) * F
    script = Script(F=after(T0, force, np.zeros(2)))
    tr = run(only(force_max=DEFAULT.force_max), script)
    assert DEFAULT.force_max == 140.0  # ISO/TS 15066 Annex A, hands, quasi-static
    assert tr.trip() == ((T0, "force") if trips else (None, None))


def test_a_force_limit_above_iso_needs_the_override() -> None:
    from twin.errors import ConfigError

    with pytest.raises(ConfigError, match=r"force_max = 150.0 N is above ISO/TS 15066's 140 N"):
        SupervisorConfig.from_dict({"force_max": 150.0})
    assert SupervisorConfig.from_dict({"force_max": 150.0, "force_override": True}).force_max == 150
    assert SupervisorConfig.from_dict({"force_max": 60.0, "yield_force": 30.0}).force_max == 60
    with pytest.raises(ConfigError, match="yield_force"):
        SupervisorConfig.from_dict({"force_max": 60.0})  # the hold's 70 N above the limit


def test_force_crosscheck_trips_when_sensor_and_currents_disagree() -> None:
    F = np.array([30.0, 70.0])
    settings = only(force_crosscheck_tol=60.0, persist=DEFAULT.persist)
    agree = Script(F=lambda t: F, i=lambda t: _consistent_current(F))
    assert run(settings, agree).trip()[0] is None
    # the sensor reads 76 N, the currents say none: disagreement 76 > 60 N, for persist (3)
    t, reason = run(settings, Script(F=after(T0, F, np.zeros(2)))).trip()
    assert reason == "force_crosscheck" and close(t, T0 + 2 * TS)
    # 50 N of disagreement is within the tolerance
    assert (
        run(settings, Script(F=after(T0, F * 50 / np.linalg.norm(F), np.zeros(2)))).trip()[0]
        is None
    )


# ------------------------------------------------------------------------------ cause-aware
def _cause(tr: Trace) -> str | None:
    from twin.supervision.cause import CAUSES

    c = int(tr.sup.cause[0])
    return CAUSES[c - 1] if c else None


@pytest.mark.parametrize(
    ("check", "cause", "state"),
    [
        ("watchdog", "timing", STOPPING),
        ("supply", "supply", SAFE),
        ("encoder_frozen", "sensor", SAFE),
        ("pwm_runaway", "driver", SAFE),
        ("emf_plausibility", "sensor", SAFE),
        ("current", "driver", SAFE),
        ("i2t", "driver", SAFE),
        ("following_error", "motion", SAFE),
        ("speed", "motion", SAFE),
        ("envelope", "motion", SAFE),
        ("force", "patient", 3),
        ("force_crosscheck", "sensor", SAFE),
    ],
)
def test_cause_aware_reaction_per_check(check: str, cause: str, state: int) -> None:
    own, script = TRIGGERS[check]
    tr = run(only(**own, reaction="cause"), script)
    t, reason = tr.trip()
    assert reason == check and _cause(tr) == cause
    assert tr.state[round(t / TS), 0] == state
    if state == SAFE:  # a robot fault: category 0 with the windings shorted
        assert np.all(tr.plant.mode == DRIVE_SHORT)


def test_a_motion_trip_with_the_hand_pushing_on_a_plausible_drive_is_the_patients() -> None:
    # following error while the grip reads 30 N (> patient_force 20 N), encoder and back-EMF
    # agreeing (stationary, no current): the patient; with 10 N at the grip: the robot's motion
    q_ref = after(T0, POSE + 0.2, POSE)
    for F, cause, state in ((30.0, "patient", 3), (10.0, "motion", SAFE)):
        script = Script(q_ref=q_ref, F=lambda t, F=F: np.array([F, 0.0]))
        tr = run(only(following_error_max=0.1, reaction="cause"), script)
        assert _cause(tr) == cause and tr.state[round(T0 / TS), 0] == state, F


def test_a_motion_trip_on_an_implausible_drive_is_the_robots_whatever_the_hand() -> None:
    # 30 N at the grip, but q1's encoder moves at 3 rad/s with no current (back-EMF speed 0,
    # mismatch 3 > emf_tol): the drive is implausible, the motion is the robot's
    script = Script(
        q=moving((3.0, 0.0)), q_ref=after(T0, POSE + 10.0, POSE), F=lambda t: np.array([30.0, 0.0])
    )
    settings = only(following_error_max=0.1, emf_tol=1.0, persist=1.0, reaction="cause")
    tr = run(settings, script)
    assert tr.trip()[1] == "following_error" and _cause(tr) == "motion"
    assert tr.state[round(T0 / TS), 0] == SAFE


def test_yield_is_a_force_limited_damped_hold_while_the_event_lasts() -> None:
    """The yield's duty is -yield_gain w_enc, scaled by yield_force / |F| above yield_force;
    it holds on past yield_time while the hand force stays above patient_force."""
    w = (0.5, -0.2)
    F = 100.0  # above yield_force (70 N): the hold gives way by 70 / 100
    script = Script(q=moving(w), q_ref=after(T0, POSE + 10.0, POSE), F=lambda t: np.array([0.0, F]))
    tr = run(only(following_error_max=0.1, reaction="cause"), script, n=400)
    k0 = round(T0 / TS)
    assert tr.state[k0, 0] == 3
    expected = -DEFAULT.yield_gain * np.asarray(w) * DEFAULT.yield_force / F
    np.testing.assert_allclose(tr.plant.applied[0][0], expected, rtol=1e-9)
    assert round(DEFAULT.yield_time / TS) < 400 - k0  # the run goes past yield_time ...
    assert np.all(tr.state[k0:, 0] == 3)  # ... and the event persisted: no stop
    assert np.all(tr.plant.mode == DRIVE_NORMAL)


@pytest.mark.parametrize(
    ("f_after", "stops"),
    [(0.0, True), (DEFAULT.patient_force, True), (DEFAULT.patient_force + 0.5, False)],
)
def test_yield_stops_once_the_event_is_over_no_sooner_than_yield_time(
    f_after: float, stops: bool
) -> None:
    # 30 N at the grip until T0 + 1.5 s (past yield_time), f_after from then on: a hand back
    # to patient_force or below ends the event, a controlled stop at once, which a still
    # handle completes at its first instant (shorted); above it the hold goes on
    t_end = T0 + 1.5
    script = Script(
        q_ref=after(T0, POSE + 0.2, POSE),
        F=lambda t: np.array([30.0 if t < t_end - 1e-12 else f_after, 0.0]),
    )
    tr = run(only(following_error_max=0.1, reaction="cause"), script, n=400)
    k0, k_end = round(T0 / TS), round(t_end / TS)
    assert np.all(tr.state[k0:k_end, 0] == 3)  # the event lasts: the hold
    if stops:
        assert np.all(tr.state[k_end:, 0] == SAFE)
        assert np.all(tr.plant.mode == DRIVE_SHORT)
    else:
        assert np.all(tr.state[k_end:, 0] == 3)
        assert np.all(tr.plant.mode == DRIVE_NORMAL)


def test_yield_over_early_stops_at_yield_time() -> None:
    # 30 N until T0 + 0.2 s, none after: the hold (a still handle: zero duty, the plain damping
    # law below yield_force) until yield_time after the trip, then the controlled stop
    script = Script(
        q_ref=after(T0, POSE + 0.2, POSE),
        F=lambda t: np.array([30.0 if t < T0 + 0.2 else 0.0, 0.0]),
    )
    tr = run(only(following_error_max=0.1, reaction="cause"), script, n=400)
    k0, n_yield = round(T0 / TS), round(DEFAULT.yield_time / TS)
    assert np.all(tr.state[k0 : k0 + n_yield, 0] == 3)
    assert np.all(tr.state[k0 + n_yield :, 0] == SAFE)
    assert np.all(tr.plant.mode == DRIVE_SHORT)
    assert np.all(tr.plant.applied[0] == 0.0)


def test_the_supervisors_own_current_sensing_has_its_offset_and_noise_seeded() -> None:
    from twin.supervision.sensing import CurrentSensing

    a = CurrentSensing([3, 4], 2, offset=0.05, noise=0.02)
    b = CurrentSensing([3, 4], 2, offset=0.05, noise=0.02)
    i = np.zeros((2, 2))
    reads = np.array([a.read(i) for _ in range(4000)])
    np.testing.assert_array_equal(reads[:5], np.array([b.read(i) for _ in range(5)]))
    assert np.all(np.abs(a.offset) <= 0.05) and np.all(a.offset != 0)
    np.testing.assert_allclose(reads.mean(axis=0), a.offset, atol=4 * 0.02 / np.sqrt(4000))
    np.testing.assert_allclose(reads.std(axis=0), 0.02, rtol=0.05)
    assert not np.allclose(a.offset[0], a.offset[1])  # per twin
    # the default supervisor reads through it: a 10.39 A current (below current_max) with a
    # +0.05 A offset bound can read above 10.4 A, so the threshold has that much less margin
    assert DEFAULT.current_offset == 0.05 and DEFAULT.current_noise == 0.02


def test_force_crosscheck_counts_the_motor_mounting_and_restarts_its_counter() -> None:
    import dataclasses

    F = np.array([30.0, 70.0])
    settings = only(force_crosscheck_tol=60.0)
    # q1's motor mounted mirrored: the same hand force needs the opposite current on q1
    mirrored = dataclasses.replace(CAL, driver=dataclasses.replace(CAL.driver, direction_q1=-1))
    agree = Script(F=lambda t: F, i=lambda t: _consistent_current(F, mirrored))
    assert run(settings, agree, cal=mirrored).trip()[0] is None
    # two instants of disagreement, one of agreement, ...: never persist (3) in a row
    i_ok = _consistent_current(F)
    i = lambda t: i_ok if round(t / TS) % 3 == 0 else np.zeros(2)  # noqa: E731
    assert run(settings, Script(F=lambda t: F, i=i)).trip()[0] is None


# ------------------------------------------------- cause-aware: a patient event on a drive check
@pytest.mark.parametrize("check", ["current", "i2t"])
@pytest.mark.parametrize(("F", "cause"), [(20.5, "patient"), (20.0, "driver"), (19.5, "driver")])
def test_a_current_trip_with_the_hand_pushing_on_a_plausible_drive_is_the_patients(
    check: str, F: float, cause: str
) -> None:
    """The controller's own command fighting the arm: the current is what the command drives
    (no runaway instant) and the grip reads more than patient_force (20 N): the patient's, a
    yield; at 19.5 N the driver's, a shorted stop."""
    own, script = TRIGGERS[check]
    script = Script(i=script.i, F=lambda t: np.array([F, 0.0]))
    tr = run(only(**own, reaction="cause"), script)
    t, reason = tr.trip()
    assert reason == check and _cause(tr) == cause, (check, F)
    assert tr.state[round(t / TS), 0] == (3 if cause == "patient" else SAFE)


def test_a_current_trip_after_a_runaway_instant_is_the_drivers_whatever_the_hand() -> None:
    # 30 N at the grip, but the current already passed what the command drives (one instant
    # over pwm_runaway's bound: not yet its persistence): the drive is implausible
    check = "current"
    own, script = TRIGGERS[check]
    script = Script(i=script.i, F=lambda t: np.array([30.0, 0.0]))
    tr = run(only(**own, runaway_margin=1.5, reaction="cause"), script)
    assert tr.trip()[1] == check and _cause(tr) == "driver"


@pytest.mark.parametrize(("w", "cause"), [(0.31, "patient"), (0.29, "sensor"), (0.0, "sensor")])
def test_a_crosscheck_trip_is_the_patients_only_while_the_handle_moves(
    w: float, cause: str
) -> None:
    """80 N at the grip that the currents do not balance: on a still handle a failed sensor;
    with a joint moving faster than frozen_emf_speed (0.3 rad/s) the arm accelerating the
    robot (its inertia is not in the current-based force): the patient's, a yield."""
    own, script = TRIGGERS["force_crosscheck"]
    tr = run(only(**own, reaction="cause"), Script(q=moving((0.0, -w)), F=script.F))
    t, reason = tr.trip()
    assert reason == "force_crosscheck" and _cause(tr) == cause, w
    assert tr.state[round(t / TS), 0] == (3 if cause == "patient" else SAFE)


@pytest.mark.parametrize("F", [30.0, 100.0])
def test_the_yield_springs_back_to_where_it_tripped(F: float) -> None:
    """Tripped at T0 with the handle at POSE, held there by -yield_stiffness (q - q_trip):
    the hand 0.01 / -0.02 rad away (still) gets 300 x that back, scaled by 70 / F above 70 N."""
    dq = np.array([0.01, -0.02])
    script = Script(
        q=after(T0 + 0.05, POSE + dq, POSE),
        q_ref=after(T0, POSE + 0.2, POSE),
        F=lambda t: np.array([F, 0.0]),
    )
    tr = run(only(following_error_max=0.1, reaction="cause"), script, n=60)
    assert _cause(tr) == "patient" and tr.state[-1, 0] == 3
    assert DEFAULT.yield_stiffness == 300.0
    scale = min(1.0, DEFAULT.yield_force / F)
    np.testing.assert_allclose(tr.plant.applied[-1][0], -300.0 * dq * scale, rtol=1e-9)
    # a pure damper is a valid setting, a negative spring is not
    assert SupervisorConfig.from_dict({"yield_stiffness": 0.0}).yield_stiffness == 0.0
    from twin.errors import ConfigError

    with pytest.raises(ConfigError, match="yield_stiffness"):
        SupervisorConfig.from_dict({"yield_stiffness": -1.0})


# ------------------------------------------------------------------- its own encoder
@pytest.mark.parametrize(("d", "trips"), [(0.0101, True), (0.0099, False)])
def test_encoder_disagreement_boundary_and_persistence(d: float, trips: bool) -> None:
    """The controller's encoder at POSE, the joint (its own encoder) at POSE + d on q12 from T0:
    a trip after ``persist`` (3 instants) when d > encoder_disagreement_max = 0.01 rad."""
    assert DEFAULT.encoder_disagreement_max == 0.01
    script = Script(q_true=after(T0, POSE + np.array([0.0, d]), POSE))
    tr = run(only(**OWN), script)
    if trips:
        n_persist = round(DEFAULT.persist / TS)
        assert tr.trip() == (pytest.approx(T0 + (n_persist - 1) * TS), "encoder_disagreement")
        assert _cause(run(only(**OWN, reaction="cause"), script)) == "sensor"
    else:
        assert tr.trip() == (None, None)
        worst = tr.sup.worst[0, CHECKS.index("encoder_disagreement")]
        assert worst == pytest.approx(0.0099 / 0.01, abs=1e-4)


def test_the_checks_read_its_own_encoder_when_it_has_one() -> None:
    # the controller's encoder reads 0.2 rad off on q1, the joint is on its reference: the
    # following error (0.1 rad) trips on the controller's encoder, not on the supervisor's own
    script = Script(q=lambda t: POSE + np.array([0.2, 0.0]), q_true=lambda t: POSE)
    assert run(only(following_error_max=0.1), script).trip()[1] == "following_error"
    own = {**OWN, "encoder_disagreement_max": 10.0}  # the disagreement blind
    assert run(only(following_error_max=0.1, **own), script).trip() == (None, None)
    # without its own encoder the disagreement never trips and its margin stays 0
    tr = run(only(encoder_disagreement_max=1e-6), script)
    assert tr.trip() == (None, None)
    assert np.all(tr.sup.worst[:, CHECKS.index("encoder_disagreement")] == 0.0)


def test_its_own_encoder_has_its_resolution_offset_and_noise_seeded() -> None:
    from twin.supervision.sensing import CurrentSensing, OwnEncoder

    kw = {"counts_per_rev": 16384.0, "offset": 0.002, "noise": 0.5}
    a, b = OwnEncoder([3, 4], 2, **kw), OwnEncoder([3, 4], 2, **kw)
    q = np.full((2, 2), 0.7)
    reads = np.array([a.read(q) for _ in range(4000)])
    np.testing.assert_array_equal(reads[:5], np.array([b.read(q) for _ in range(5)]))
    res = 2 * np.pi / 16384
    np.testing.assert_allclose(reads / res, np.round(reads / res), atol=1e-6)  # whole counts
    assert np.all(np.abs(a.offset) <= 0.002) and not np.allclose(a.offset[0], a.offset[1])
    # floor quantisation: the mean reads half a count low; the noise is 0.5 count std
    np.testing.assert_allclose(reads.mean(axis=0), 0.7 + a.offset - res / 2, atol=0.05 * res)
    np.testing.assert_allclose(reads.std(axis=0), np.sqrt(0.5**2 + 1 / 12) * res, rtol=0.06)
    # its generator is not the current sensing's
    cs = CurrentSensing([3, 4], 2, offset=0.002, noise=0.0)
    assert not np.allclose(cs.offset, a.offset)
    ideal = OwnEncoder([3], 1, counts_per_rev=16384.0, offset=0.0, noise=0.0)
    assert ideal.read(np.array([[10.5 * res]]))[0, 0] == pytest.approx(10 * res)
    # its readings are one draw per reading of its generator, whatever its block (300 readings
    # cross the 256-reading block): rebuilt here from the generator itself
    rng = np.random.default_rng([3, 26])
    off = rng.uniform(-0.002, 0.002, 2)
    want = [np.floor((q[0] + off + rng.normal(0.0, 0.5 * res, 2)) / res) * res for _ in range(300)]
    c = OwnEncoder([3], 2, **kw)
    np.testing.assert_array_equal(np.array([c.read(q[:1])[0] for _ in range(300)]), want)


def test_encoder_disagreement_exactly_at_the_tolerance_does_not_trip() -> None:
    """A dyadic resolution (2^-20 rad) and tolerance (2^-7 rad): the gap is exactly the
    tolerance, not more than it; one count more trips."""
    res, tol = 2.0**-20, 2.0**-7
    own_q = np.floor(POSE / res) * res  # what its own encoder reads of POSE, exactly
    settings = {**OWN, "own_encoder_counts": 2 * np.pi / res, "encoder_disagreement_max": tol}
    for extra, check in ((0.0, None), (res, "encoder_disagreement")):
        ctrl = after(T0, own_q + np.array([0.0, tol + extra]), own_q)
        assert run(only(**settings), Script(q=ctrl, q_true=lambda t: POSE)).trip()[1] == check


# ------------------------------------------------------------------- the defaults
def test_the_defaults_are_two_channels_a_one_instant_runaway_and_cause_aware() -> None:
    """The shipped supervisor: its own 16384-count encoder, pwm_runaway on one 5-ms instant, the
    cause-aware reaction; each of the three shown by what it does, at the defaults."""
    assert (DEFAULT.own_encoder_counts, DEFAULT.runaway_persist, DEFAULT.reaction) == (
        16384.0,
        0.005,
        "cause",
    )
    defaults = {k: getattr(DEFAULT, k) for k in ONE_CHANNEL}  # run() starts from one channel
    # one reading above the runaway bound trips at once, a driver cause: windings shorted
    high = _runaway_bound(0.0, 0.0) * 1.1
    tr = run(
        only(runaway_margin=DEFAULT.runaway_margin, **defaults), Script(i=after(T0, [high, 0.0]))
    )
    assert tr.trip() == (pytest.approx(T0), "pwm_runaway") and _cause(tr) == "driver"
    assert np.all(tr.plant.mode == DRIVE_SHORT)
    # a controller encoder 0.05 rad off the joint: the own encoder's disagreement (offset 2 mrad,
    # noise 0.5 count: far below 0.05 rad) after persist, a sensor cause
    script = Script(q=after(T0, POSE + np.array([0.05, 0.0]), POSE), q_true=lambda t: POSE)
    tr = run(only(**defaults), script)
    n_persist = round(DEFAULT.persist / TS)
    assert tr.trip() == (pytest.approx(T0 + (n_persist - 1) * TS), "encoder_disagreement")
    assert _cause(tr) == "sensor" and np.all(tr.plant.mode == DRIVE_SHORT)


@pytest.mark.parametrize("key", ["stop_category", "stop0"])
def test_a_stop_setting_without_the_category_reaction_is_refused(key: str) -> None:
    value = {"stop_category": 1, "stop0": "short"}[key]
    with pytest.raises(ConfigError, match=rf"supervisor\.{key} = .*reaction = 'category'"):
        SupervisorConfig.from_dict({key: value})
    assert getattr(SupervisorConfig.from_dict({key: value, "reaction": "category"}), key) == value
