"""A safety supervisor independent of the controller: its own period, its own signals, a latched
stop of a stated category.

:class:`Supervisor` is a :class:`twin.stages.TickStage` that runs at its own period (a fraction
``Ts / m`` through substep interrupts, or a multiple ``m Ts`` on every m-th tick) and reads only
what a motor-control microcontroller has: the encoder counts (the MEASURED angles, through the
same faulty encoder the controller reads: :meth:`twin.faults.FaultInjector.sense`), the motor
currents and the bus voltage (:meth:`twin.batch.BatchedPlant.drive_signals`), the PWM it commanded
(the tick's command) and the controller's heartbeat.  Its motor model is its calibration (a
:class:`twin.config.TwinConfig`, by default the nominal twin's), never the simulated truth.

Checks (:data:`CHECKS`; on a trip the first failing one in this order is the reason)
---------------------------------------------------------------------------------------
``watchdog``
    No controller heartbeat for more than ``watchdog_timeout`` s.
``supply``
    Bus voltage below ``supply_min`` x nominal.
``encoder_frozen``
    The encoder count of a joint has not changed for ``frozen_time`` s while its motor carries
    more than ``frozen_current`` A.
``pwm_runaway``
    A measured current larger than the commanded PWM can drive at the measured speed,
    ``|i| > (|V_cmd| + K N |w_enc|) / R + runaway_margin`` for ``runaway_persist`` s
    (default one period, 5 ms: a single reading above the bound trips, since a stuck driver
    drives the handle past the speed limit within about 20 ms; None: ``persist``; ``V_cmd`` the
    terminal voltage the commanded PWM gives on the measured bus, from the calibration's driver
    characteristic).
``emf_plausibility``
    Encoder motion against the back-EMF: ``w_emf = (V_cmd - R i) / (K N)`` (the speed the
    winding's voltage balance implies) averaged over ``speed_window`` s differs from the
    encoder's speed over the same window by more than ``emf_tol`` rad/s for ``persist`` s.
``current``
    ``|i| > current_max`` A.
``i2t``
    Thermal, from the current (not the simulated winding temperature): the I²t integral
    ``x' = i² - i_cont²`` (held >= 0) exceeds ``i2t_budget`` A²s.
``following_error``
    ``|q_ref - q_meas| > following_error_max`` rad on a joint.
``speed``
    Handle speed from the encoder speeds through the Jacobian of the measured angles above
    ``speed_max`` m/s.
``envelope``
    Handle (forward kinematics of the measured angles) outside the workspace annulus
    ``workspace_radii`` shrunk by ``workspace_margin`` m, ``|q12 - q1|`` above
    ``coupler_max`` rad, or a joint outside ``joint_range``.
``force``, ``force_crosscheck``
    The grip's force sensor above ``force_max`` N; the sensor and the force the motor currents
    imply disagreeing by more than ``force_crosscheck_tol`` N for ``persist`` s.
``encoder_disagreement``
    With the supervisor's own encoder (``own_encoder_counts`` > 0, by default 16384 counts per
    turn; :class:`twin.supervision.sensing.OwnEncoder`: a joint-side encoder of its own
    resolution, offset and noise, not the controller's): the controller's encoder and its own
    disagree by more than ``encoder_disagreement_max`` rad on a joint for ``persist`` s.  Every
    other check then reads the supervisor's own encoder for its angles and speeds (the motion
    checks, the back-EMF comparison, the frozen count), so a frozen, jumped or reversed
    CONTROLLER encoder is caught by the disagreement.  Without it (``own_encoder_counts = 0``:
    one channel) the checks read the controller's encoder, through its faults, and this check
    never trips (its margin stays 0).

Reactions
---------
``reaction = "cause"`` (the default): each trip is classified (:mod:`twin.supervision.cause`)
and reacted to per cause: a robot fault (sensor, driver, supply) stops in category 0 with the
windings shorted, a late controller (timing) in category 1, a patient event yields (a
force-limited, damped, sprung hold while it lasts, then a controlled stop).
``reaction = "category"``: every trip stops as ``stop_category`` / ``stop0`` say (below; a
value of either other than its default, 0 / ``"open"``, is refused with the cause-aware reaction,
which never reads them).

Stops (IEC 60204-1 categories)
------------------------------
``stop_category = 0``
    At the trip instant the drive's circuits change: ``stop0 = "open"`` opens every winding
    (driver off: no torque within the substep), ``"short"`` shorts the windings (dynamic
    braking by the back-EMF).
``stop_category = 1``
    A controlled deceleration: at every supervisor instant the supervisor commands the bridge
    ``u = -decel_gain * w_enc`` (counts, clipped at full scale) until every encoder speed is
    below ``stop_speed`` rad/s or ``decel_time`` s have passed, then category 0.  A trip whose
    reason makes the deceleration untrustworthy (the encoder or the drive is implausible, an
    overcurrent, the bus low: every reason but ``watchdog``, ``i2t``, ``following_error``,
    ``speed`` and ``envelope``), or made while the encoder's speed disagrees with the back-EMF
    by more than ``emf_tol`` on a joint (the deceleration would brake on a wrong speed),
    escalates to category 0 at once.
The trip is latched until :meth:`Supervisor.rearm` or the next run's reset.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from twin.config import TwinConfig
from twin.driver import DRIVE_NORMAL, DRIVE_OPEN, DRIVE_SHORT
from twin.errors import ConfigError
from twin.faults import FaultInjector, drive_state_of
from twin.kinematics import DEFAULT_GEOMETRY
from twin.stages import LoopView, TickStage, rows, twin_axes
from twin.supervision.cause import CAUSES, classify, yield_command
from twin.supervision.commanded import filter_instants
from twin.supervision.sensing import CurrentSensing, OwnEncoder

if TYPE_CHECKING:  # pragma: no cover
    from twin.protocols import Plant

__all__ = [
    "ARMED",
    "CHECKS",
    "ESCALATING_CHECKS",
    "SAFE",
    "STOPPING",
    "Supervisor",
    "SupervisorConfig",
    "fault_stages",
    "supervisor_summary",
]

#: The checks in priority order; ``supervisor_reason`` is the index + 1 (0: not tripped).
CHECKS: tuple[str, ...] = (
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
)
#: Reasons after which a category-1 stop escalates to category 0 (no trustworthy deceleration).
ESCALATING_CHECKS = frozenset(
    {"supply", "encoder_frozen", "pwm_runaway", "emf_plausibility", "current"}
)
ESCALATING_CHECKS |= {"encoder_disagreement"}  # own encoder vs the controller's: which is wrong?

#: Supervisor states (the ``supervisor_state`` channel): 3 is the cause-aware yield (a
#: force-limited, damped hold, :mod:`twin.supervision.cause`).
ARMED, STOPPING, SAFE, YIELDING = 0, 1, 2, 3
#: ISO/TS 15066:2016 Annex A, Table A.2, hands and fingers: quasi-static contact (N); a force
#: limit above it needs ``force_override``.
ISO_HAND_QUASI_STATIC = 140.0

_R_MIN, _R_MAX = DEFAULT_GEOMETRY.reachable_radii()


@dataclass(kw_only=True)
class SupervisorConfig:
    """The supervisor's settings (SI units; section ``supervisor``).  See the module docstring.

    The defaults are the two-channel, cause-aware supervisor: its own encoder
    (``own_encoder_counts`` 16384), ``pwm_runaway`` on one instant (``runaway_persist`` 5 ms),
    ``reaction = "cause"``; ``own_encoder_counts = 0``, ``runaway_persist = None`` and
    ``reaction = "category"`` give the one-channel supervisor with one stop for every trip.
    The defaults hold 20 fault-free runs of ``pdc`` and ``pid`` on twins drawn over the held-out
    range (payload 0.75-4 kg, friction x0.85-1.45, dead zone 2-12 counts, the nominal and the
    article-calibrated presets) without a trip (``tests/test_supervisor.py``), with the margins
    stated in ``docs/faults.md``.  ``pdc-article`` does not track the coupled twin: its
    following error passes ``following_error_max`` within 0.32 s and the supervisor stops it.
    """

    period: float = 0.005
    stop_category: int = 0
    stop0: str = "open"
    decel_gain: float = 60.0
    decel_time: float = 0.3
    stop_speed: float = 0.05
    watchdog_timeout: float = 0.05
    heartbeat_window: float = 0.2
    heartbeat_missed_max: float = 2.0
    supply_min: float = 0.8
    frozen_time: float = 0.05
    frozen_current: float = 1.0
    frozen_emf_speed: float = 0.3
    runaway_margin: float = 1.5
    emf_tol: float = 1.5
    speed_window: float = 0.02
    persist: float = 0.015
    #: ``pwm_runaway``'s own persistence (s; None: ``persist``; default one period): a stuck
    #: driver drives the handle past the speed limit within about 20 ms
    runaway_persist: float | None = 0.005
    current_max: float = 10.4
    current_offset: float = 0.05
    current_noise: float = 0.02
    i2t_current: float = 4.0
    i2t_budget: float = 30.0
    following_error_max: float = 0.1
    speed_max: float = 0.25
    speed_filter: float = 0.2
    workspace_radii: tuple[float, float] = (_R_MIN, _R_MAX)
    workspace_margin: float = 0.0
    coupler_max: float = 1.4
    joint_range: dict[str, tuple[float, float]] = field(default_factory=dict)
    force_max: float = ISO_HAND_QUASI_STATIC
    force_override: bool = False
    force_crosscheck_tol: float = 60.0
    reaction: str = "cause"
    patient_force: float = 20.0
    yield_gain: float = 60.0
    yield_stiffness: float = 300.0
    yield_force: float = 70.0
    yield_time: float = 1.0
    own_encoder_counts: float = 16384.0
    own_encoder_offset: float = 0.002
    own_encoder_noise: float = 0.5
    #: 3 x the largest fault-free gap of the two encoders by construction: the offset bound
    #: (2 mrad) + 4 sigma of the noise (0.77 mrad) + a count of each (0.38 + 0.10 mrad) = 3.3 mrad
    encoder_disagreement_max: float = 0.01

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming ``supervisor.<key>`` on a value it cannot mean."""
        floats = [
            f.name
            for f in dataclasses.fields(self)
            if not (f.name == "runaway_persist" and self.runaway_persist is None)
            and f.name
            not in (
                "stop_category",
                "stop0",
                "workspace_radii",
                "joint_range",
                "reaction",
                "force_override",
            )
        ]
        for name in floats:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                raise ConfigError(f"supervisor.{name} must be a finite number, got {v!r}")
            zero_ok = (
                "workspace_margin",
                "current_offset",
                "current_noise",
                "yield_stiffness",
                "own_encoder_counts",
                "own_encoder_offset",
                "own_encoder_noise",
            )
            if name in zero_ok and v < 0:
                raise ConfigError(f"supervisor.{name} must be >= 0, got {v!r}")
            if name not in zero_ok and v <= 0:
                raise ConfigError(f"supervisor.{name} must be > 0, got {v!r}")
        if self.supply_min >= 1:
            raise ConfigError(
                f"supervisor.supply_min (fraction of nominal) must be < 1, got {self.supply_min}"
            )
        if not isinstance(self.force_override, bool):
            raise ConfigError(
                f"supervisor.force_override must be true or false, got {self.force_override!r}"
            )
        if self.force_max > ISO_HAND_QUASI_STATIC and not self.force_override:
            raise ConfigError(
                f"supervisor.force_max = {self.force_max} N is above ISO/TS 15066's "
                f"{ISO_HAND_QUASI_STATIC:g} N for the hand (quasi-static); a higher limit needs "
                "supervisor.force_override = true"
            )
        if self.yield_force > self.force_max:
            raise ConfigError(
                f"supervisor.yield_force = {self.yield_force} N must be <= force_max = "
                f"{self.force_max} N (the hold keeps the hand below the limit)"
            )
        self._validate_reaction()
        r = tuple(self.workspace_radii)
        if len(r) != 2 or not all(isinstance(v, numbers.Real) for v in r) or not 0 <= r[0] < r[1]:
            raise ConfigError(
                f"supervisor.workspace_radii must be (r_min, r_max) m with 0 <= r_min < r_max, "
                f"got {self.workspace_radii!r}"
            )
        if not isinstance(self.joint_range, Mapping):
            raise ConfigError("supervisor.joint_range must map joint -> (low, high) rad")
        for j, rng in self.joint_range.items():
            lo_hi = tuple(rng)
            if len(lo_hi) != 2 or not lo_hi[0] < lo_hi[1]:
                raise ConfigError(
                    f"supervisor.joint_range[{j!r}] must be (low, high) rad, low < high; "
                    f"got {rng!r}"
                )

    def _validate_reaction(self) -> None:
        """The reaction and the stop settings (:meth:`validate`'s part)."""
        if self.stop_category not in (0, 1) or isinstance(self.stop_category, bool):
            raise ConfigError(
                f"supervisor.stop_category must be 0 or 1 (IEC 60204-1), got {self.stop_category!r}"
            )
        if self.reaction not in ("category", "cause"):
            raise ConfigError(
                f"supervisor.reaction must be 'category' (the configured stop for every trip) or "
                f"'cause' (per cause: robot fault stop, patient event yield), got {self.reaction!r}"
            )
        if self.stop0 not in ("open", "short"):
            raise ConfigError(
                f"supervisor.stop0 must be 'open' (driver off) or 'short' (windings shorted), "
                f"got {self.stop0!r}"
            )
        stops = [
            f"supervisor.{key} = {getattr(self, key)!r}"
            for key, neutral in (("stop_category", 0), ("stop0", "open"))
            if getattr(self, key) != neutral
        ]
        if stops and self.reaction != "category":
            raise ConfigError(
                f"{' and '.join(stops)}: the stop of every trip is set with reaction = "
                f"'category'; with reaction = {self.reaction!r} (the default) the stop is chosen "
                "per cause: set reaction = 'category' (faults: --reaction category)"
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (tuples as lists, numbers as floats)."""
        d = dataclasses.asdict(self)
        d["workspace_radii"] = [float(v) for v in d["workspace_radii"]]
        d["joint_range"] = {j: [float(v) for v in r] for j, r in d["joint_range"].items()}
        for k, v in d.items():
            if isinstance(v, int) and not isinstance(v, bool) and k != "stop_category":
                d[k] = float(v)
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SupervisorConfig:
        """Settings from a mapping (missing keys: defaults), validated.

        Raises
        ------
        ConfigError
            On an unknown key (the valid ones listed) or an invalid value.
        """
        if not isinstance(data, Mapping):
            raise ConfigError(f"supervisor must be a mapping of settings, got {data!r}")
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ConfigError(f"supervisor: unknown key(s) {unknown}; valid keys: {names}")
        kw = dict(data)
        if "workspace_radii" in kw:
            kw["workspace_radii"] = tuple(kw["workspace_radii"])
        if "joint_range" in kw and isinstance(kw["joint_range"], Mapping):
            kw["joint_range"] = {j: tuple(r) for j, r in kw["joint_range"].items()}
        out = cls(**kw)
        out.validate()
        return out


#: The longest supervisor period, in control ticks: a supervisor slower than 10 Ts (0.2 s at the
#: article's 20 ms) sees a runaway only after the robot has travelled its length.
MAX_PERIOD_TICKS = 10


def schedule(
    period: float, Ts: float, nstep: int, *, duration: float | None = None
) -> tuple[int, int]:
    """``(ticks_per_run, runs_per_tick)`` of a supervisor period: one is 1.

    Raises
    ------
    ConfigError
        If ``period`` is neither ``Ts / m`` (with ``m`` dividing the tick's physics steps) nor
        ``m Ts``, is longer than :data:`MAX_PERIOD_TICKS` ticks, or (``duration`` given) longer
        than the run.
    """
    if period > MAX_PERIOD_TICKS * Ts * (1 + 1e-9):
        raise ConfigError(
            f"supervisor.period = {period} s is longer than {MAX_PERIOD_TICKS} Ts = "
            f"{MAX_PERIOD_TICKS * Ts:g} s (a supervisor that slow sees a runaway too late); "
            f"valid: Ts / m or m Ts with m <= {MAX_PERIOD_TICKS}"
        )
    if duration is not None and period > duration * (1 + 1e-9):
        raise ConfigError(
            f"supervisor.period = {period} s is longer than the run ({duration} s): it would "
            "never look"
        )
    if period <= Ts * (1 + 1e-9):
        m = round(Ts / period)
        if abs(m * period - Ts) < 1e-9 * Ts and nstep % m == 0:
            return 1, m
    else:
        m = round(period / Ts)
        if abs(m * Ts - period) < 1e-9 * Ts:
            return m, 1
    raise ConfigError(
        f"supervisor.period = {period} s must be Ts / m (m dividing the {nstep} physics steps of "
        f"a tick) or m Ts, with Ts = {Ts} s"
    )


class Supervisor(TickStage):
    """The safety supervisor stage (module docstring).

    Parameters
    ----------
    config : SupervisorConfig
    calibration : TwinConfig, optional
        What the supervisor knows of motor, driver and wiring (its motor constants, dead zone,
        encoder signs and motor mountings; default the nominal twin).
    sensor : callable, optional
        ``sensor(t, y) -> y``: the encoder through its faults (:meth:`FaultInjector.sense`);
        default the healthy encoder.
    heartbeat : callable, optional
        ``heartbeat(k) -> bool per twin``: whether tick ``k``'s command came
        (:meth:`FaultInjector.heartbeat`); default always.
    """

    name = "supervisor"

    def __init__(
        self,
        config: SupervisorConfig,
        *,
        calibration: TwinConfig | None = None,
        sensor: Any = None,
        heartbeat: Any = None,
        commanded: Any = None,
        seeds: Sequence[int] | None = None,
    ) -> None:
        config.validate()
        self.config = config
        cal = calibration if calibration is not None else TwinConfig()
        self.cal = cal
        self.R = float(cal.motor.resistance)
        self.KN = float(cal.motor.output_constant)
        self.driver = cal.driver
        self.sensor = sensor
        self.heartbeat_fn = heartbeat
        #: ``commanded() -> q_cmd`` per twin: the reference the controller commands this tick
        #: (its setpoint message; the admittance's shifted one), None: the path ``q_ref``
        self.commanded = commanded
        self.seeds = None if seeds is None else [int(x) for x in seeds]

    # -------------------------------------------------------------- run state
    def reset(self, loop: LoopView) -> None:
        """Armed, with empty histories."""
        c = self.config
        self.loop = loop
        self.names = tuple(loop.plant.joint_names)
        (self.nsim,) = twin_axes(loop.plant)  # every plant is a batch (a single run of one)
        nj = len(self.names)
        self.Ts, self.dt, self.nstep = loop.Ts, loop.plant.timestep, loop.nstep
        # the wiring the firmware knows: encoder signs and motor mountings of its calibration
        self.enc_dir = np.asarray(self.cal.encoder.direction(self.names), dtype=float)
        self.drv_dir = np.asarray(self.cal.driver.direction(self.names), dtype=float)
        self.every, self.per_tick = schedule(c.period, self.Ts, self.nstep)
        self.P = c.period
        self.W = max(1, round(c.speed_window / self.P))
        self.n_persist = max(1, round(c.persist / self.P))
        runaway = c.persist if c.runaway_persist is None else c.runaway_persist
        self.n_persist_runaway = max(1, round(runaway / self.P))
        n_filter = filter_instants(c.speed_filter, self.P)  # twin.supervision.commanded
        self.drive = drive_state_of(loop)
        self.state = np.zeros(self.nsim, dtype=np.int64)
        self.reason = np.zeros(self.nsim, dtype=np.int64)
        self.trip_t = np.full(self.nsim, np.nan)
        self.cat = np.zeros(self.nsim, dtype=np.int64)
        self.u = np.zeros((self.nsim, nj))
        self.k = 0
        self.q_cmd: NDArray[np.float64] | None = None
        # the heartbeat counter: a ring of the last heartbeat_window's ticks, 1 where a command
        # came, and the ticks it has seen
        self._beats = np.zeros(
            (max(1, round(c.heartbeat_window / self.Ts)), self.nsim), dtype=np.int64
        )
        self._n_beats = 0
        self._reset_sensing(nj)
        self._disagree_n = np.zeros(self.nsim, dtype=np.int64)
        self.has_force = getattr(loop.plant, "patient_index", None) is not None
        self.cause = np.zeros(self.nsim, dtype=np.int64)
        self.stop_t = np.full(self.nsim, np.nan)
        self.safe_mode = np.full(self.nsim, DRIVE_OPEN if c.stop0 == "open" else DRIVE_SHORT)
        self.u_yield = np.zeros((self.nsim, nj))
        self.q_trip = np.zeros((self.nsim, nj))  # where the yield's spring holds (rad)
        self._y: NDArray[np.float64] | None = None
        self._instants: tuple[int, tuple[int, ...]] | None = None
        names = self.names
        self._ab = (
            (names.index("q1"), names.index("q12")) if ("q1" in names and "q12" in names) else None
        )
        self._nominal = float(self.driver.supply_voltage)
        self._reset_kernel(nj, n_filter)

    def _reset_sensing(self, nj: int) -> None:
        """The supervisor's own sensing, seeded per twin: current sensing and, if configured,
        its own joint-side encoder."""
        c = self.config
        seeds = self.seeds if self.seeds is not None else [0] * self.nsim
        if len(seeds) != self.nsim:
            raise ConfigError(f"supervisor: {len(seeds)} seeds for {self.nsim} twins")
        self.current_sensing = CurrentSensing(
            seeds, nj, offset=c.current_offset, noise=c.current_noise
        )
        #: its own joint-side encoder (None: it reads the controller's)
        self.own_encoder = (
            OwnEncoder(
                seeds,
                nj,
                counts_per_rev=c.own_encoder_counts,
                offset=c.own_encoder_offset,
                noise=c.own_encoder_noise,
            )
            if c.own_encoder_counts > 0
            else None
        )

    def _reset_kernel(self, nj: int, n_filter: int) -> None:
        """The compiled checks' state and the attributes that are views of it."""
        c, names = self.config, self.names
        # the instant's state, preallocated for the compiled checks (twin.supervisor_kernel,
        # imported here: numba's import is not paid by processes that never run a supervisor);
        # the attributes below are views of it, updated in place at every instant (assign into
        # them, never re-bind them: a re-bound attribute is no longer the kernel's)
        from twin.supervisor_kernel import KernelState

        jr = np.array([[-np.inf] * nj, [np.inf] * nj])
        for jn, (lo, hi) in c.joint_range.items():
            if jn in names:
                jr[:, names.index(jn)] = lo, hi
        self._kernel = KernelState(
            self.nsim,
            nj,
            {
                **{f.name: getattr(c, f.name) for f in dataclasses.fields(c)},
                "nominal": self._nominal,
                "r_lo": c.workspace_radii[0],
                "r_hi": c.workspace_radii[1],
                "resistance": self.R,
                "kn": self.KN,
                "supply_voltage": self._nominal,
                "pwm_max": float(self.driver.pwm_max),
                "deadzone": float(self.driver.deadzone),
                "reach": DEFAULT_GEOMETRY.reach,
                "l1": DEFAULT_GEOMETRY.l1,
            },
            windows=(self.W, n_filter),
            n_persist=self.n_persist,
            n_persist_runaway=self.n_persist_runaway,
            joints=(-1, -1) if self._ab is None else self._ab,
            has_force=self.has_force,
            per_joint=(self.enc_dir, self.drv_dir, jr[0], jr[1]),
        )
        kn = self._kernel
        self.still_since, self.i2t, self.w_enc = kn.still_since, kn.i2t, kn.w_enc
        self.runaway_n, self.emf_n, self.cross_n = kn.runaway_n, kn.emf_n, kn.cross_n
        self.last_beat, self._missed = kn.last_beat, kn.missed
        self.hand_force, self._speed, self._env_ratio = kn.hand_force, kn.speed, kn.env_ratio
        #: Per twin and check (:data:`CHECKS`), the largest value / threshold seen while armed.
        self.worst = kn.worst

    def rearm(self) -> None:
        """Clear a latched trip: armed, the drive back to normal now (a fault's own circuit
        stays as the fault has it)."""
        self.state[:] = ARMED
        self.reason[:] = 0
        self.trip_t[:] = np.nan
        self.drive.sup_mode[:] = DRIVE_NORMAL
        self.drive.push(self.loop.plant)  # else the stop's mode stays set until something pushes

    def _2d(self, a: Any) -> NDArray[np.float64]:
        return rows(np.asarray(a, dtype=float), self.nsim)

    def _out(self, a: NDArray[Any]) -> NDArray[Any]:
        return a  # rows of twins are the plant's shape (every plant is a batch)

    # -------------------------------------------------------------- TickStage
    def command(
        self, k: int, t: float, y: NDArray[np.float64], u: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The tick's command as the supervisor lets it through (a stop's command otherwise)."""
        self.k = k
        own = self.u
        plain = type(u) is np.ndarray and u.shape == own.shape and u.dtype == np.float64
        u2 = u.copy() if plain else self._2d(u).copy()
        state = self.state
        # a twin not armed (all armed: the command as it came); one twin read as a scalar
        if (state[0] != 0) if self.nsim == 1 else np.count_nonzero(state):
            stopping = self.state == STOPPING
            if stopping.any():
                u2[stopping] = self._brake()[stopping]
            yielding = self.state == YIELDING
            if yielding.any():
                u2[yielding] = self.u_yield[yielding]
            u2[self.state == SAFE] = 0.0
        own[...] = u2  # in place (its address is the fused tick's); the loop gets u2
        if self.heartbeat_fn is None:  # every command comes: no beat missed, ever
            self.last_beat.fill(t)
            self._n_beats += 1
        else:
            self._count_beat(k, t)
        if self.commanded is not None:
            self.q_cmd = self._2d(self.commanded())
            self._kernel.command(self.q_cmd)
        return u2  # rows of twins: the plant's shape (every plant is a batch)

    def _count_beat(self, k: int, t: float) -> None:
        """The heartbeat counter at tick ``k`` (``t``, s): whether the command came, the
        missed beats of the counter's window."""
        beat = np.asarray(self.heartbeat_fn(k), dtype=bool)
        self.last_beat[beat.reshape(self.nsim)] = t
        ring = self._beats
        ring[self._n_beats % len(ring)] = beat
        self._n_beats += 1
        # the missed beats of the counter's window change only here, once per tick
        if self._n_beats >= len(ring):
            self._missed[:] = len(ring) - ring.sum(axis=0)
        else:
            self._missed[:] = 0.0

    def interrupts(self, k: int, nstep: int) -> Sequence[int]:
        """Its instants in tick ``k``."""
        if self.per_tick > 1:
            if self._instants is None or self._instants[0] != nstep:
                self._instants = (nstep, tuple(range(0, nstep, nstep // self.per_tick)))
            return self._instants[1]
        return (0,) if k % self.every == 0 else ()

    def _brake(self) -> NDArray[np.float64]:
        pm = float(self.driver.pwm_max)
        return np.clip(-self.config.decel_gain * self.w_enc, -pm, pm)

    def on_interrupt(self, k: int, j: int, plant: Plant) -> None:
        """One supervisor instant at ``t_k + j dt``: read, check (one compiled call), act.

        Parameters
        ----------
        k
            Control tick (the instant is ``k Ts + j dt``, s).
        j
            Supervisor instant inside the tick.
        plant
            The plant it reads (counts, currents, supply, hand force) and whose driver it
            commands on a trip.
        """
        t = k * self.Ts + j * self.dt
        y, i, bus = self._read(plant, t)
        y_ctrl = y
        if self.own_encoder is not None:  # its own encoder for every check (counts' signs)
            q_true = plant.joint_state()[0]  # type: ignore[attr-defined]
            y = self.own_encoder.read(self._2d(q_true)) * self.enc_dir
        self._y = y  # this instant's encoder reading, for the reactions (:attr:`last_q`)
        kn = self._kernel
        force = (
            self._2d(plant.interaction_force_sensor())  # type: ignore[attr-defined]
            if self.has_force and self._ab is not None
            else kn.no_force
        )
        # the checks, their ratios to the thresholds (the margins) and the twins tripping now
        n_new = kn.instant(t, y, i, bus, self.u, self.loop.q_ref[k], force, self.state)
        if self.own_encoder is not None:
            n_new = self._check_disagreement(y_ctrl, y)
        self.react(t, n_new, plant)

    def react(self, t: float, n_new: int, plant: Plant) -> None:
        """The instant's reactions after its checks (:meth:`on_interrupt`, or the fused tick's
        compiled instant, :mod:`twin.fused`): the new trips, the holds and the stops.

        Parameters
        ----------
        t
            The instant (s).
        n_new
            How many twins tripped at it.
        plant
            The plant whose driver it commands.
        """
        kn = self._kernel
        changed = self._trip(t, kn.new, kn.trips, kn.emf_bad) if n_new else False
        if n_new or np.count_nonzero(self.state):  # nothing to hold or stop while all are armed
            self._hold_yield(t, plant)
            changed |= self._decelerate(t, kn.new, plant)
        if changed:
            self._make_safe(plant)

    # -------------------------------------------------------------- the fused tick
    def fused_instant(self) -> dict[str, Any] | None:
        """What the fused tick's compiled instant (:func:`twin.fused_kernel.run`) reads and
        updates in place: its arrays by slot name and its scalars; None where its instant reads
        what the compiled one does not (a fault's encoder, the grip's force sensor)."""
        if self.sensor is not None or (self.has_force and self._ab is not None):
            return None
        kn, cs, own = self._kernel, self.current_sensing, self.own_encoder
        self._y_buf = np.zeros_like(self.u)
        arrays: dict[str, Any] = {
            "cur_off": cs.offset,
            "cur_noise": cs.noise_blocks.buffer,
            "cur_next": cs.noise_blocks.cursor,
            "cur_filled": cs.noise_blocks.fill,
            "reason": self.reason,
            "trip_t": self.trip_t,
            "cause": self.cause,
            "rec_state": self._rows["supervisor_state"],
            "rec_reason": self._rows["supervisor_reason"],
            "rec_trip_t": self._rows["supervisor_trip_t"],
            "rec_worst": self._rows["supervisor_worst"],
            "rec_cause": self._rows["supervisor_cause"],
            "row_k": self._row_k,
            "scratch": np.zeros((4, *self.u.shape)),
            "par": kn.par,
            "ipar": kn.ipar,
            "pj": kn.pj,
            "hist": kn.hist,
            "fj": kn.fj,
            "ij": kn.ij,
            "ft": kn.ft,
            "it": kn.it,
            "worst": kn.worst,
            "flags": kn.flags,
            "state": self.state,
            "u_sup": self.u,
            "q_ref": self.loop.q_ref,
            "q_cmd": kn.q_cmd,
            "force": kn.no_force,
            "y_last": self._y_buf,
            "sup_enc_dir": self.enc_dir,
            "disagree_n": self._disagree_n,
        }
        scalars: dict[str, float] = {
            "cur_noise_on": float(cs.noise > 0),
            "own": 0.0,
            "own_noise_on": 0.0,
            "own_res": 1.0,
            "disagree_max": float(self.config.encoder_disagreement_max),
            "n_persist_disagree": float(self.n_persist),
        }
        if own is not None:
            arrays.update(
                own_off=own.offset,
                own_noise=own.noise_blocks.buffer,
                own_next=own.noise_blocks.cursor,
                own_filled=own.noise_blocks.fill,
            )
            scalars.update(own=1.0, own_noise_on=float(own.noise > 0), own_res=own.res)
        return {"arrays": arrays, "scalars": scalars}

    def fused_ready(self, instants: int) -> bool:
        """Whether the compiled instant may run the next ``instants`` instants: every twin
        armed (a hold or a stop is Python's); its noise for them drawn."""
        if np.count_nonzero(self.state):
            return False
        self.current_sensing.noise_blocks.reserve(instants)
        if self.own_encoder is not None:
            self.own_encoder.noise_blocks.reserve(instants)
        return True

    def tripping_now(self) -> int:
        """How many twins tripped at the last instant (armed, a check failing)."""
        return int(self._kernel.new.sum())

    def fused_done(self, instants: int) -> None:
        """After the compiled instants: the last one's encoder reading (:attr:`last_q`)."""
        if instants:  # the buffer itself: the next compiled instant writes the next reading
            self._y = self._y_buf

    def _check_disagreement(self, y_ctrl: NDArray[np.float64], y_own: NDArray[np.float64]) -> int:
        """``encoder_disagreement`` after the kernel's checks (its column of the trips and the
        margins); the number of twins tripping now."""
        # compiled (twin.supervisor_kernel.disagreement): the worst joint's |q_ctrl - q_own|
        # (rad) against encoder_disagreement_max for n_persist instants, its ratio while armed
        return self._kernel.disagreement(
            y_ctrl,
            y_own,
            self.enc_dir,
            self.config.encoder_disagreement_max,
            self.n_persist,
            self._disagree_n,
            self.state,
        )

    @property
    def last_q(self) -> NDArray[np.float64] | None:
        """The joint angles (rad) from this instant's encoder counts, the calibration's encoder
        direction applied (as the checks read them); None before the first instant."""
        return None if self._y is None else self._y * self.enc_dir

    def _read(self, plant: Plant, t: float) -> tuple[NDArray[np.float64], ...]:
        """What the supervisor's own sensing reads at time ``t`` (s).

        Returns
        -------
        tuple of ndarray
            ``(y, i, bus)``, each ``(nsim, n_joints)``: the encoder's angles (rad, the counts'
            signs: the calibration's encoder direction is applied in the checks), the motor
            currents from its shunt amplifier (A) and the supply voltage (V).
        """
        y = plant.measure()
        if self.sensor is not None:
            y = self.sensor(t, y)
        sig = plant.drive_signals()  # type: ignore[attr-defined]
        i = self.current_sensing.read(self._2d(sig["current"]))  # its own shunt amplifier
        return self._2d(y), i, self._2d(sig["supply_voltage"])

    def _trip(
        self,
        t: float,
        new: NDArray[np.bool_],
        trips: NDArray[np.bool_],
        emf_bad: NDArray[np.bool_],
    ) -> bool:
        """Trip the twins that tripped first at ``t`` (s): record why, choose their reaction.

        Returns
        -------
        bool
            Whether a twin went straight to the safe state.
        """
        c = self.config
        changed = False
        first = np.argmax(trips, axis=1)
        self.reason[:] = np.where(new, first + 1, self.reason)  # in place: the fused tick's
        self.trip_t[:] = np.where(new, t, self.trip_t)
        self.stop_t = np.where(new, t, self.stop_t)
        cat1 = c.stop_category == 1
        for s in np.flatnonzero(new):
            # a deceleration brakes on the encoder's speed: only with a plausible encoder
            check = CHECKS[int(first[s])]
            escalate = check in ESCALATING_CHECKS or bool(emf_bad[s].any())
            if c.reaction == "cause":
                plausible = not (bool(emf_bad[s].any()) or bool(self.runaway_n[s].any()))
                changed |= self._react(int(s), check, plausible=plausible)
            elif cat1 and not escalate:
                self.state[s] = STOPPING
            else:
                self.state[s] = SAFE
                changed = True
        return changed

    def _hold_yield(self, t: float, plant: Plant) -> None:
        """The yielding twins: a force-limited damped hold while the patient's event lasts; past
        yield_time, once it is over, a controlled stop."""
        c = self.config
        yielding = self.state == YIELDING
        if not yielding.any():
            return
        # past yield_time and the event over (the hand back to patient_force or less): a
        # controlled stop (category 1, ending shorted).  While the hand still pushes the hold
        # goes on: a stop then would hand a still-contracting arm a shorted, back-drivable robot
        over = yielding & (t - self.trip_t >= c.yield_time - 1e-12)
        over &= self.hand_force <= c.patient_force
        self.state[over] = STOPPING
        self.stop_t = np.where(over, t, self.stop_t)
        yielding = self.state == YIELDING
        q = self.last_q if self.last_q is not None else self.q_trip
        self.u_yield = yield_command(
            self.w_enc,
            self.hand_force,
            gain=c.yield_gain,
            force_limit=c.yield_force,
            pwm_max=float(self.driver.pwm_max),
            q_offset=q - self.q_trip,
            stiffness=c.yield_stiffness,
        )
        if yielding.any():
            u = self.u  # in place: the fused tick holds its address (twin.fused)
            u[yielding] = self.u_yield[yielding]
            held = self._2d(plant.latched_command())  # type: ignore[attr-defined]
            held[yielding] = u[yielding]
            plant.apply(self._out(held))

    def _decelerate(self, t: float, new: NDArray[np.bool_], plant: Plant) -> bool:
        """The stopping twins: brake until standstill or decel_time, then the safe state.

        Returns
        -------
        bool
            Whether a twin reached the safe state.
        """
        c = self.config
        stopping = self.state == STOPPING
        if not stopping.any():
            return False
        changed = False
        done = (np.abs(self.w_enc) < c.stop_speed).all(axis=1) | (
            t - self.stop_t >= c.decel_time - 1e-12
        )
        done &= stopping & ~new
        if done.any():
            self.state[done] = SAFE
            changed = True
        stopping = self.state == STOPPING
        if stopping.any():
            u = self.u
            u[stopping] = self._brake()[stopping]
            # only the stopping twins' commands change: the others keep the duty their
            # driver holds (latched through the sensing and delay stages at their instant)
            held = self._2d(plant.latched_command())  # type: ignore[attr-defined]
            held[stopping] = u[stopping]
            plant.apply(self._out(held))
        return changed

    def _make_safe(self, plant: Plant) -> None:
        """The twins in the safe state: their driver's stop mode, a zero command."""
        safe = self.state == SAFE
        sup = self.drive.sup_mode.reshape(self.nsim, -1)
        sup[safe] = self.safe_mode[safe][:, None]
        self.drive.sup_mode[:] = self._out(sup)
        self.u[safe] = 0.0
        self.drive.push(plant)

    def _react(self, s: int, check: str, *, plausible: bool) -> bool:
        """The cause-aware reaction of twin ``s`` to a trip by ``check``; True when its drive's
        circuit changes now (twin.supervision.cause)."""
        cause = classify(
            check,
            hand_force=float(self.hand_force[s]),
            patient_force=self.config.patient_force,
            drive_plausible=plausible,
            moving=bool((np.abs(self.w_enc[s]) > self.config.frozen_emf_speed).any()),
        )
        self.cause[s] = CAUSES.index(cause) + 1
        self.safe_mode[s] = DRIVE_SHORT  # every cause-aware stop ends with the windings shorted
        if cause == "patient":
            self.state[s] = YIELDING
            if self.last_q is not None:  # the yield's spring holds the hand where it tripped
                self.q_trip[s] = self.last_q[s]
            return False
        if cause == "timing":
            self.state[s] = STOPPING
            return False
        self.state[s] = SAFE
        return True

    def recorded(self, n: int) -> dict[str, NDArray[Any]]:
        """Its record channels, ``(n, nsim, ...)``, row ``k`` filled at tick ``k`` after the
        instants at ``t_k`` (by :meth:`readouts`, or by the fused tick's compiled call):
        ``supervisor_state``, ``supervisor_reason``, ``supervisor_trip_t``, ``supervisor_worst``
        (per check, :data:`CHECKS`, the largest value / threshold so far while armed: the
        margins) and ``supervisor_cause``."""
        self._rows = {
            "supervisor_state": np.zeros((n, *self.state.shape), dtype=self.state.dtype),
            "supervisor_reason": np.zeros((n, *self.reason.shape), dtype=self.reason.dtype),
            "supervisor_trip_t": np.zeros((n, *self.trip_t.shape), dtype=self.trip_t.dtype),
            "supervisor_worst": np.zeros((n, *self.worst.shape), dtype=self.worst.dtype),
            "supervisor_cause": np.zeros((n, *self.cause.shape), dtype=self.cause.dtype),
        }
        #: ``(1,)`` int64: the last tick whose row is written (-1: none yet).
        self._row_k = np.full(1, -1, dtype=np.int64)
        return self._rows

    def readouts(self, k: int) -> dict[str, NDArray[Any]]:
        """Its channels at ``t_k`` into row ``k`` of :meth:`recorded`'s arrays (unless the
        fused tick wrote it); nothing for the loop's buffers."""
        if self._row_k[0] != k:
            rows = self._rows
            rows["supervisor_state"][k] = self.state
            rows["supervisor_reason"][k] = self.reason
            rows["supervisor_trip_t"][k] = self.trip_t
            rows["supervisor_worst"][k] = self.worst
            rows["supervisor_cause"][k] = self.cause
            self._row_k[0] = k
        return {}

    def meta(self) -> dict[str, Any]:
        """Its settings and the check names of the reason codes."""
        return {"config": self.config.to_dict(), "checks": list(CHECKS), "causes": list(CAUSES)}


def supervisor_summary(record: Any) -> dict[str, Any] | None:
    """Trip time, reason and state of one twin's record (None without a supervisor channel)."""
    if "supervisor_state" not in record:
        return None
    state = np.asarray(record["supervisor_state"])
    reason = np.asarray(record["supervisor_reason"])
    trip = np.asarray(record["supervisor_trip_t"], dtype=float)
    tripped = bool(np.isfinite(trip).any())
    code = int(reason[-1]) if len(reason) else 0
    cause = int(np.asarray(record["supervisor_cause"])[-1]) if "supervisor_cause" in record else 0
    return {
        "cause": CAUSES[cause - 1] if cause > 0 else None,
        "tripped": tripped,
        "trip_time_s": float(trip[np.isfinite(trip)][0]) if tripped else None,
        "reason": CHECKS[code - 1] if code > 0 else None,
        "final_state": int(state[-1]) if len(state) else 0,
    }


def fault_stages(
    faults: Sequence[Sequence[Mapping[str, Any]]],
    supervisor: Mapping[str, Any] | SupervisorConfig | None,
    *,
    configs: Sequence[TwinConfig],
    seeds: Sequence[int],
    joint_names: Sequence[str],
    calibration: TwinConfig | None = None,
) -> list[TickStage]:
    """The fault injector and the supervisor of a run (or of each twin of a batch).

    The ONE place a run's fault and supervisor stages are built (the assembly calls it).

    Parameters
    ----------
    faults : sequence of sequence of mapping
        Per twin, its normalised fault events (:func:`twin.faults.parse_faults`).
    supervisor : mapping or SupervisorConfig or None
        The supervisor's settings (one for every twin), None: no supervisor.
    configs : sequence of TwinConfig
        Per twin, the twin (its encoder resolution: a fault's counts are counts of that encoder).
    seeds : sequence of int
        Per twin, its run seed (noise bursts).
    joint_names : sequence of str
    calibration : TwinConfig, optional
        What the supervisor knows of motor, driver and wiring (its motor constants, dead zone,
        encoder signs and motor mountings; default the nominal twin).

    Returns
    -------
    list of TickStage
        ``[injector]`` if any twin has a fault, then ``[supervisor]`` if configured: the
        injector first, so the supervisor reads the faulty encoder and the held command.
    """

    stages: list[TickStage] = []
    injector = None
    if any(len(f) for f in faults):
        injector = FaultInjector(
            faults,
            joint_names=joint_names,
            counts_per_rev=[int(c.encoder.counts_per_rev) for c in configs],
            seeds=seeds,
            encoder_signs=[c.encoder.direction(joint_names) for c in configs],
        )
        stages.append(injector)
    if supervisor is not None:
        cfg = (
            supervisor
            if isinstance(supervisor, SupervisorConfig)
            else SupervisorConfig.from_dict(supervisor)
        )
        stages.append(
            Supervisor(
                cfg,
                calibration=calibration,
                sensor=None if injector is None else injector.sense,
                heartbeat=None if injector is None else injector.heartbeat,
                seeds=seeds,
            )
        )
    return stages
