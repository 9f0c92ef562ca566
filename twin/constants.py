"""Physical constants of the twin, each with its source.

Sources
-------
[A] Ramirez-Dominguez et al., "Identification and Fuzzy Control of the Trajectory of a Parallel
    Robot: Application to Medical Rehabilitation", Actuators 2025, 14(10), 495, §3.1 (motor
    ratings), §4.5 (ellipse), Table 2 (D-H structure).
[S] Assumption of this project: the article does not give the value.  Each assumption states the
    reasoning; ``models/parallelogram/README.md`` collects them.  The calibration stage
    (``rehabtwin identify calibrate``) refits the motor, driver and friction assumptions.

Interpretation of the ratings [A]: "24 V DC, 10.4 A, 120 rpm, gearbox rated to deliver 20 N·m" is
read as a linear DC-motor characteristic at the gearbox output: 120 rpm is the no-load speed
measured through the gearbox (its friction included) and 20 N·m with 10.4 A the stall point at
24 V (see "derived electrical" for how the three are met).
"""

from __future__ import annotations

import math

# --------------------------------------------------------------------------- ratings [A] §3.1
#: Nominal supply voltage (V) [A].
V_NOMINAL: float = 24.0
#: Current at the rated (stall) point (A) [A].
I_STALL: float = 10.4
#: No-load output speed at 24 V (rpm) [A].
NO_LOAD_SPEED_RPM: float = 120.0
#: Output torque at the rated (stall) point (N·m) [A].
STALL_TORQUE: float = 20.0

#: No-load output speed (rad/s).
NO_LOAD_SPEED: float = NO_LOAD_SPEED_RPM * 2.0 * math.pi / 60.0

# --------------------------------------------------------------------------- gearbox friction [S]
# Gearbox friction at the OUTPUT shaft [S] (LuGre; converted to the motor side in twin.config).
#: Coulomb friction torque (N·m): 3 % of the stall torque, a typical spur/planetary gearbox loss.
FRICTION_COULOMB: float = 0.6
#: Static (breakaway) friction torque (N·m).
FRICTION_STATIC: float = 0.8
#: Stribeck velocity (rad/s).
FRICTION_STRIBECK: float = 0.1
#: Viscous friction (N·m·s/rad).
FRICTION_VISCOUS: float = 0.05
#: LuGre bristle stiffness (N·m/rad) and damping (N·m·s/rad).
FRICTION_BRISTLE_STIFFNESS: float = 2.0e3
FRICTION_BRISTLE_DAMPING: float = 5.0

# --------------------------------------------------------------------------- derived electrical
# A gearmotor's ratings are measured at the gearbox OUTPUT, through its friction: the 120 rpm
# no-load speed is the speed at which the motor torque K i equals the gearbox friction
# tau_c + b w, and the stall point (w = 0, no friction torque transmitted) gives tau = K V / R,
# i = V / R.  With Kt = Ke = K (energy-consistent motor) the three ratings over-determine K and
# R: a friction-free reading (K from the stall point) reaches only 112 rpm, and R = V / I_stall
# with the no-load speed met exactly leaves the stall torque 7.3 % low.  The twin splits the
# misfit evenly: stall torque 20 (1 - x), stall current 10.4 (1 + x), with x fixed by
#     w_nl = (K V / R - tau_c) / (K^2 / R + b)   (steady state of V = R i + K w, K i = tau_c + b w)
# at the rated w_nl (x = 3.6 %: 19.27 N·m, 10.78 A, 120.0 rpm with friction).


def _rating_split(
    v: float, w: float, tau_stall: float, i_stall: float, tc: float, b: float
) -> float:
    """Relative misfit ``x`` (tau = tau_stall (1 - x), i = i_stall (1 + x)) meeting ``w`` exactly.

    Bisection of ``(tau - tc) i v - w tau**2 - b w i v = 0`` on ``x`` in [0, 0.5] (monotone).
    """

    def g(x: float) -> float:
        tau, i = tau_stall * (1.0 - x), i_stall * (1.0 + x)
        return (tau - tc) * i * v - w * tau * tau - b * w * i * v

    lo, hi = 0.0, 0.5
    if g(lo) >= 0.0:  # the ratings are consistent with less friction: no misfit needed
        return 0.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if g(mid) < 0.0 else (lo, mid)
    return 0.5 * (lo + hi)


#: Relative misfit of the stall point (torque low, current high) that the friction forces.
RATING_MISFIT: float = _rating_split(
    V_NOMINAL, NO_LOAD_SPEED, STALL_TORQUE, I_STALL, FRICTION_COULOMB, FRICTION_VISCOUS
)
#: Stall torque (N·m) and current (A) of the twin's motor at 24 V (within 5 % of the ratings).
TWIN_STALL_TORQUE: float = STALL_TORQUE * (1.0 - RATING_MISFIT)
TWIN_STALL_CURRENT: float = I_STALL * (1.0 + RATING_MISFIT)
#: Terminal resistance (ohm) = V / i_stall.
RESISTANCE: float = V_NOMINAL / TWIN_STALL_CURRENT
#: Output-side motor constant Kt = Ke (N·m/A = V·s/rad) = tau_stall / i_stall.
K_OUTPUT: float = TWIN_STALL_TORQUE / TWIN_STALL_CURRENT
#: Current at the 24 V no-load point (A): the gearbox friction torque over K.
NO_LOAD_CURRENT: float = (FRICTION_COULOMB + FRICTION_VISCOUS * NO_LOAD_SPEED) / K_OUTPUT

# --------------------------------------------------------------------------- assumptions [S]
#: Gearbox reduction ratio [S]: a 3600 rpm, 24 V, ~250 W brushed motor behind a 30:1 gearbox gives
#: the rated 120 rpm; the ratio only splits inertia and friction between motor and output side.
GEAR_RATIO: float = 30.0
#: Motor-shaft torque constant (N·m/A) = K_OUTPUT / GEAR_RATIO.
K_MOTOR: float = K_OUTPUT / GEAR_RATIO
#: Rotor inertia (kg·m²) [S]: typical of a 200-250 W brushed motor of 50 mm frame (~5e-5 kg·m²).
ROTOR_INERTIA: float = 5.0e-5
#: Winding inductance (H) [S]: sub-millisecond electrical time constant L/R ~ 0.26 ms.
INDUCTANCE: float = 6.0e-4
#: Winding-to-ambient thermal resistance (K/W) [S].
THERMAL_RESISTANCE: float = 2.5
#: Winding thermal time constant (s) [S].
THERMAL_TIMECONST: float = 60.0
#: Temperature coefficient of copper resistance (1/K) (copper, 0.00393 /K at 20-25 °C).
COPPER_TEMPCOEF: float = 0.00393
#: Reference temperature of RESISTANCE and ambient temperature (°C) [S].
REFERENCE_TEMPERATURE: float = 25.0
AMBIENT_TEMPERATURE: float = 25.0

# Driver [S].
#: PWM dead zone (counts): below it the H-bridge does not switch the motor on.
PWM_DEADZONE: float = 6.0
#: Encoder resolution at the output shaft (counts/rev) [S]: 500-line quadrature (x4) on the motor
#: shaft behind the 30:1 gearbox.
ENCODER_CPR: int = 4 * 500 * 30

# Sensing and the microcontroller's command path [S] (the article names only "a microcontroller"
# that reads the encoder and drives an H-bridge with a PWM duty and a direction, section 4.4).
#: Encoder count noise, standard deviation (counts) [S]: edge jitter and shaft vibration of an
#: incremental encoder flip the last count now and then; 0.5 counts (0.003 deg at the output) makes
#: a +-1 count flip on about a third of the samples and never more than a few counts.
ENCODER_NOISE_COUNTS: float = 0.5
#: PWM duty resolution (counts per duty step) [S]: the H-bridge takes an integer 8-bit duty
#: (0..255 with a direction bit), so the commanded counts are rounded to whole counts.
PWM_RESOLUTION: float = 1.0
#: Computation delay (s) between the encoder sample and the new duty [S]: one evaluation of the
#: 8-rule PDC on an 8-bit, 16 MHz microcontroller without an FPU (6 Gaussian memberships, about
#: 0.15 ms each in soft-float expf, plus about 100 soft-float multiply-adds of 10 us each) takes
#: about 1 ms; the serial/PWM write adds little.  2 physics steps of 0.5 ms.
COMPUTE_DELAY: float = 1.0e-3
#: Jitter of that delay (s) [S]: the delay of each tick is COMPUTE_DELAY + U(0, jitter) (branches of
#: the membership code and interrupts of the encoder counter), rounded to the physics step.
COMPUTE_JITTER: float = 0.5e-3

# --------------------------------------------------------------------------- geometry [S]
#: Link lengths (m) [S], chosen so that the article's ellipse lies inside the workspace with margin
#: from the singular (flattened-parallelogram) configurations; see models/parallelogram/README.md.
L1: float = 0.20  # crank on q1
L2: float = 0.12  # crank on q12
L3: float = L2  # coupler, parallel to l2 (ideal parallelogram) [A]
L4: float = L1  # closing link, parallel to l1 (ideal parallelogram) [A]
L5: float = 0.18  # extension of l3 to the handle

# --------------------------------------------------------------------------- the article's task [A]
#: Ellipse of Eq. (40): semi-axes along x and y and centre (m); origin at the motor axes [A] §4.5.
ELLIPSE_A: float = 0.058
ELLIPSE_B: float = 0.11
ELLIPSE_XC: float = 0.1
ELLIPSE_YC: float = 0.32
#: Decoupled actuator test: sinusoid of 45 deg amplitude at 0.005 Hz [A] §4.3.
SINE_AMPLITUDE_DEG: float = 45.0
SINE_FREQUENCY_HZ: float = 0.005

#: Sampling period of the article's TS model and controller (s) [S]: never stated in the article.
#: The ONE assumed value; every shipped tuning (pdc, pid, the article-matched preset) is at this
#: period and refuses another.  The rule that picks it (docs/sampling_period.md): the smallest
#: period that satisfies every lower bound of ARTICLE_TS_EVIDENCE_S at the NOMINAL rating
#: (without leaning on the rating's +10 % tolerance; the largest is the free run at -255,
#: 0.0231 s) and is a whole multiple of every fixed period the twin steps: PHYSICS_TIMESTEP
#: (0.5 ms; 0.25 ms in the patient fault campaigns) and the supervisor's own 5 ms period
#: (twin.supervisor.schedule needs Ts = m x 5 ms).  0.0235 s (47 physics steps, the smallest
#: multiple of the physics step alone) fails the supervisor's; 0.025 s (50 steps, 5 supervisor
#: periods) is the answer.  It lies inside ARTICLE_TS_INTERVAL_S.  Corroboration, not the rule:
#: the bench-twin calibration with Ts free (C) is flat over 0.023-0.0345 s (optimum 0.0235 s),
#: and the reading study's distance favours 0.02-0.026 s.  (Until 2026-12-24 the assumption
#: was 0.02 s, 5 % below the interval.)
ARTICLE_TS_ASSUMED_S: float = 0.025
#: Estimate (A), the rated no-load speed: blended over its rules along its own response to the
#: identification staircase the TS model moves b 255 / (1 - p) = 13.8-14.8 deg/sample at full
#: PWM; equal to 120 rpm = 720 deg/s that is Ts = 0.0191-0.0205 s, widened by the +-10 %
#: tolerance of a data-sheet speed to 0.017-0.0225 s.  A joint driving its link runs BELOW its
#: no-load speed, so this is a LOWER bound on Ts, not an interval around it.
ARTICLE_TS_RATED_SPEED_S: tuple[float, float] = (0.017, 0.0225)
#: The lower bound on Ts (s) that the rated speed A alone gives (with the rating's tolerance);
#: the combined lower bound (the largest of all) is ARTICLE_TS_INTERVAL_S[0].
ARTICLE_TS_LOWER_BOUND_S: float = 0.017
#: Every piece of evidence on Ts (s) and what kind of statement it is (docs/sampling_period.md),
#: ``(kind, low, high)``: ``lower`` = a lower bound, ``low`` its weakest value (the rated speed's
#: +-10 % tolerance included), ``high`` its value at the nominal rating (A: the variants' spread
#: widened); ``upper`` = an upper bound (none); ``estimate`` = a value range that depends on an
#: assumption of the twin.  The free runs: identification.sampling.free_run_evidence (the model
#: from rest at +-255 while inside the universe of its staircase responses).
ARTICLE_TS_EVIDENCE_S: dict[str, tuple[str, float, float]] = {
    # (kind, low, high)
    "A rated no-load speed, blended model (loaded motor is slower)": ("lower", 0.017, 0.0225),
    "free run at -255: 16.6 deg per sample vs 720 deg/s (+10 %: 792)": ("lower", 0.0210, 0.0231),
    "free run at +255: 9.6 deg per sample vs 720 deg/s (+10 %: 792)": ("lower", 0.0121, 0.0133),
    "B bench twin's pole / gain / time constant = the model's (assumed rotor)": (
        "estimate",
        0.026,
        0.044,
    ),
    "C calibration of the bench twin with Ts free (flat optimum)": ("estimate", 0.023, 0.0345),
    "E Table 3's one-step RMSE by magnitude (noise-free twin)": ("estimate", 0.05, 0.05),
    "rule 1 alone at full PWM = 120 rpm (superseded)": ("estimate", 0.0486, 0.0486),
}
#: The interval the evidence allows (s), by identification.sampling.combine_bounds: the LARGEST
#: lower bound (the free run at -255 against the fastest motor the rating allows, 0.021 s; 0.0231
#: s at the nominal 120 rpm) to the smallest upper bound, of which there is none, so the largest
#: estimate closes it (Table 3 and the rule-1 figure, about 0.05 s: an estimate, not a bound).
ARTICLE_TS_INTERVAL_S: tuple[float, float] = (0.021, 0.05)
#: True while ARTICLE_TS_ASSUMED_S lies outside ARTICLE_TS_INTERVAL_S (a test checks the flag
#: against the interval).  False since the assumption moved to 0.025 s (it was True at 0.02 s,
#: a period the evidence excludes unless the motor ran >= 15.4 % above its 120 rpm rating).
ARTICLE_TS_ASSUMED_OUTSIDE_INTERVAL: bool = False
#: Physics timestep of the twin (s) [S]; the control period must be a whole multiple of it.
PHYSICS_TIMESTEP: float = 0.0005
#: Where a balancing counterweight sits behind the elbow on the coupler (m): the distance every
#: counterweight scenario uses (``rehabtwin deferred``, the coupled tuning set).
COUNTERWEIGHT_DISTANCE_M: float = 0.1
