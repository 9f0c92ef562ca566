"""Hand mutants of the supervisor's rules, each run against the rule tests: killed or survived.

Usage::

    .venv/bin/python scripts/supervisor_mutants.py [--tests tests/test_supervisor_rules.py]

Each mutant is one textual change of ``twin/supervisor.py`` (a threshold, a comparison, a clamp,
an escalation-set member, a completion rule, the trip's latch or priority).  The file is changed
in place for the test run and restored after it (also on Ctrl-C); the script refuses to start
when ``twin/supervisor.py`` has uncommitted changes, so a restored file is the committed one.
Prints one line per mutant and a total; exit 1 when a mutant survives or does not apply.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = ROOT / "twin" / "supervisor.py"

#: (name, old text, new text); the old text must occur exactly once.
MUTANTS: list[tuple[str, str, str]] = [
    # the three mutants that survived the suite (issue 25)
    (
        "i2t not clamped at 0",
        "self.i2t = np.maximum(0.0, self.i2t + (i**2 - c.i2t_current**2) * self.P)",
        "self.i2t = self.i2t + (i**2 - c.i2t_current**2) * self.P",
    ),
    (
        "current dropped from the escalation set",
        '"emf_plausibility", "current"})',
        '"emf_plausibility"})',
    ),
    (
        "stop done when ANY joint is slow",
        "done = (np.abs(self.w_enc) < c.stop_speed).all(axis=1)",
        "done = (np.abs(self.w_enc) < c.stop_speed).any(axis=1)",
    ),
    # escalation set: each member removed, each non-member added
    ("supply dropped from the escalation set", '{"supply", "encoder_frozen"', '{"encoder_frozen"'),
    ("encoder_frozen dropped", '"supply", "encoder_frozen", ', '"supply", '),
    (
        "pwm_runaway dropped",
        '"pwm_runaway", "emf_plausibility", "current"}',
        '"emf_plausibility", "current"}',
    ),
    (
        "emf_plausibility dropped",
        '"pwm_runaway", "emf_plausibility", "current"}',
        '"pwm_runaway", "current"}',
    ),
    *[
        (
            f"{c} added to the escalation set",
            '"emf_plausibility", "current"})',
            f'"emf_plausibility", "current", "{c}"}})',
        )
        for c in ("watchdog", "i2t", "following_error", "speed", "envelope")
    ],
    ("no escalation on a back-EMF mismatch at the trip", " or bool(emf_bad[s].any())", ""),
    # watchdog
    (
        "watchdog >= instead of >",
        "t - self.last_beat > c.watchdog_timeout + 1e-9",
        "t - self.last_beat >= c.watchdog_timeout - 1e-9",
    ),
    (
        "watchdog timeout doubled",
        "t - self.last_beat > c.watchdog_timeout + 1e-9",
        "t - self.last_beat > 2 * c.watchdog_timeout + 1e-9",
    ),
    # supply
    (
        "supply <= instead of <",
        "tj[:, 1] = bus < c.supply_min * nominal",
        "tj[:, 1] = bus <= 0.99 * c.supply_min * nominal",
    ),
    (
        "supply on all joints only",
        "tj[:, 1] = bus < c.supply_min * nominal",
        "tj[:, 1] = (bus < c.supply_min * nominal).all(axis=1)[:, None]",
    ),
    # encoder frozen
    (
        "frozen time > instead of >=",
        "tj[:, 2] = still >= c.frozen_time - 1e-12",
        "tj[:, 2] = still > c.frozen_time + 1e-12",
    ),
    (
        "frozen current < instead of <=",
        "ai <= c.frozen_current",
        "ai < c.frozen_current",
    ),
    (
        "frozen timer not restarted by a low current",
        "moved | (ai <= c.frozen_current)",
        "moved",
    ),
    (
        "frozen on all joints only",
        "tj[:, 2] = still >= c.frozen_time - 1e-12",
        "tj[:, 2] = (still >= c.frozen_time - 1e-12).all(axis=1)[:, None]",
    ),
    # pwm runaway
    ("runaway bound without the command's voltage", "bound = (np.abs(v_cmd) + ", "bound = ("),
    (
        "runaway bound without the back-EMF term",
        "+ self.KN * np.abs(self.w_enc)) / self.R",
        ") / self.R",
    ),
    ("runaway margin halved", "/ self.R + c.runaway_margin", "/ self.R + 0.5 * c.runaway_margin"),
    (
        "runaway counter not reset",
        "ai > bound, self.runaway_n + 1, 0)",
        "ai > bound, self.runaway_n + 1, self.runaway_n)",
    ),
    (
        "runaway persist > instead of >=",
        "tj[:, 3] = self.runaway_n >= self.n_persist",
        "tj[:, 3] = self.runaway_n > self.n_persist",
    ),
    # emf plausibility
    (
        "emf without a full window",
        "bad = full & (emf_gap",
        "bad = (emf_gap",
    ),
    (
        "emf tolerance x1.05",
        "bad = full & (emf_gap > c.emf_tol)",
        "bad = full & (emf_gap > 1.05 * c.emf_tol)",
    ),
    (
        "emf counter not reset",
        "np.where(bad, self.emf_n + 1, 0)",
        "np.where(bad, self.emf_n + 1, self.emf_n)",
    ),
    (
        "emf persist > instead of >=",
        "tj[:, 4] = self.emf_n >= self.n_persist",
        "tj[:, 4] = self.emf_n > self.n_persist",
    ),
    (
        "persist one instant longer",
        "self.n_persist = max(1, round(c.persist / self.P))",
        "self.n_persist = max(1, round(c.persist / self.P)) + 1",
    ),
    (
        "speed window one instant longer",
        "self.W = max(1, round(c.speed_window / self.P))",
        "self.W = max(1, round(c.speed_window / self.P)) + 1",
    ),
    (
        "back-EMF sign flipped",
        "w_emf = (v_cmd - self.R * i) / self.KN",
        "w_emf = (v_cmd + self.R * i) / self.KN",
    ),
    # current, i2t
    (
        "current x1.01",
        "tj[:, 5] = ai > c.current_max",
        "tj[:, 5] = ai > 1.01 * c.current_max",
    ),
    (
        "current >= instead of >",
        "tj[:, 5] = ai > c.current_max",
        "tj[:, 5] = ai >= c.current_max",
    ),
    (
        "current without abs",
        "tj[:, 5] = ai > c.current_max",
        "tj[:, 5] = i > c.current_max",
    ),
    ("i2t rating not squared", "(i**2 - c.i2t_current**2)", "(i**2 - c.i2t_current)"),
    (
        "i2t budget >= 1.1x",
        "tj[:, 6] = self.i2t > c.i2t_budget",
        "tj[:, 6] = self.i2t > 1.1 * c.i2t_budget",
    ),
    # following error
    (
        "following error without abs",
        "tj[:, 7] = follow > c.following_error_max",
        "tj[:, 7] = (q_ref - q) > c.following_error_max",
    ),
    (
        "following error x1.05",
        "tj[:, 7] = follow > c.following_error_max",
        "tj[:, 7] = follow > 1.05 * c.following_error_max",
    ),
    (
        "following error on all joints only",
        "tj[:, 7] = follow > c.following_error_max",
        "tj[:, 7] = (follow > c.following_error_max).all(axis=1)[:, None]",
    ),
    # speed
    ("speed x1.05", "full_s & (v > c.speed_max)", "full_s & (v > 1.05 * c.speed_max)"),
    (
        "speed without a full window",
        "tj[:, 8] = (full_s & (v > c.speed_max))[:, None]",
        "tj[:, 8] = (v > c.speed_max)[:, None]",
    ),
    (
        "speed filter one instant longer",
        "CommandedMotion(max(1, round(c.speed_filter / self.P)), self.P)",
        "CommandedMotion(max(1, round(c.speed_filter / self.P)) + 1, self.P)",
    ),
    (
        "speed filter = the 20 ms emf window",
        "CommandedMotion(max(1, round(c.speed_filter / self.P)), self.P)",
        "CommandedMotion(self.W, self.P)",
    ),
    (
        "speed on the measured motion (the shift not subtracted)",
        "w_robot = self.motion.robot_velocity()",
        "w_robot = self.w_enc",
    ),
    (
        "following error against the path, not the commanded reference",
        "q_ref = q_path if self.q_cmd is None else self.q_cmd",
        "q_ref = q_path",
    ),
    (
        "frozen encoder on a stalled shaft (back-EMF speed ignored)",
        "moved | (ai <= c.frozen_current) | ~turning",
        "moved | (ai <= c.frozen_current)",
    ),
    (
        "frozen back-EMF speed >= 2x",
        "turning = np.abs(w_emf_avg) > c.frozen_emf_speed",
        "turning = np.abs(w_emf_avg) > 2 * c.frozen_emf_speed",
    ),
    # envelope
    ("inner radius without the margin", "env = (r < lo + c.workspace_margin)", "env = (r < lo)"),
    ("outer radius without the margin", "| (r > hi - c.workspace_margin)", "| (r > hi)"),
    ("no inner radius", "env = (r < lo + c.workspace_margin) | ", "env = "),
    (
        "coupler without abs",
        "np.abs(q[:, b] - q[:, a]) > c.coupler_max",
        "(q[:, b] - q[:, a]) > c.coupler_max",
    ),
    ("joint range low only", "env |= (qj < lo) | (qj > hi)", "env |= qj < lo"),
    ("joint range high only", "env |= (qj < lo) | (qj > hi)", "env |= qj > hi"),
    # heartbeat counter
    ("heartbeat counter off", "| (missed > c.heartbeat_missed_max)", ""),
    (
        "heartbeat missed >= instead of >",
        "(missed > c.heartbeat_missed_max)",
        "(missed >= c.heartbeat_missed_max)",
    ),
    (
        "heartbeat window one tick longer",
        "maxlen=max(1, round(c.heartbeat_window / self.Ts))",
        "maxlen=max(1, round(c.heartbeat_window / self.Ts)) + 1",
    ),
    # the hand's force
    (
        "force x1.01",
        "tj[:, 10] = (self.hand_force > c.force_max)[:, None]",
        "tj[:, 10] = (self.hand_force > 1.01 * c.force_max)[:, None]",
    ),
    (
        "force cross-check tolerance x1.5",
        "gap > c.force_crosscheck_tol, self.cross_n + 1, 0",
        "gap > 1.5 * c.force_crosscheck_tol, self.cross_n + 1, 0",
    ),
    (
        "force cross-check counter not reset",
        "gap > c.force_crosscheck_tol, self.cross_n + 1, 0",
        "gap > c.force_crosscheck_tol, self.cross_n + 1, self.cross_n",
    ),
    (
        "force cross-check without persistence",
        "tj[:, 11] = (self.cross_n >= self.n_persist)[:, None]",
        "tj[:, 11] = (self.cross_n >= 1)[:, None]",
    ),
    (
        "current force without the motor mounting",
        "tau = self.drv_dir * self.KN * i",
        "tau = self.KN * i",
    ),
    (
        "force above ISO allowed without override",
        "if self.force_max > ISO_HAND_QUASI_STATIC and not self.force_override:",
        "if self.force_max > 2 * ISO_HAND_QUASI_STATIC and not self.force_override:",
    ),
    # cause-aware reactions
    (
        "patient cause: YIELD replaced by a stop",
        """        if cause == "patient":
            self.state[s] = YIELDING
            return False""",
        """        if cause == "patient":
            self.state[s] = SAFE
            return True""",
    ),
    (
        "timing cause stopped at once",
        """        if cause == "timing":
            self.state[s] = STOPPING
            return False""",
        """        if cause == "timing":
            self.state[s] = SAFE
            return True""",
    ),
    (
        "cause-aware stop left open",
        "self.safe_mode[s] = DRIVE_SHORT",
        "self.safe_mode[s] = DRIVE_OPEN",
    ),
    (
        "yield persists without the hand force",
        "persists &= self.hand_force > c.patient_force",
        "persists &= self.hand_force >= 0",
    ),
    (
        "yield time one period longer",
        "t - self.trip_t >= c.yield_time - 1e-12",
        "t - self.trip_t >= c.yield_time + c.period - 1e-12",
    ),
    ("yield not force-limited", "force_limit=c.yield_force,", "force_limit=1e9,"),
    ("yield gain halved", "gain=c.yield_gain,", "gain=0.5 * c.yield_gain,"),
    (
        "patient force ignored in the classification",
        "hand_force=float(self.hand_force[s]),",
        "hand_force=0.0,",
    ),
    (
        "the drive's plausibility ignored in the classification",
        "drive_plausible=plausible,",
        "drive_plausible=True,",
    ),
    # trip, latch, priority
    (
        "trip not latched (re-trips while stopped)",
        "new = (self.state == ARMED) & trips.any(axis=1)",
        "new = trips.any(axis=1)",
    ),
    (
        "reason = the last failing check",
        "first = np.argmax(trips, axis=1)",
        "first = trips.shape[1] - 1 - np.argmax(trips[:, ::-1], axis=1)",
    ),
    # stops
    (
        "category 0 open/short swapped",
        'DRIVE_OPEN if c.stop0 == "open" else DRIVE_SHORT',
        'DRIVE_SHORT if c.stop0 == "open" else DRIVE_OPEN',
    ),
    ("stop done at the trip instant", "done &= stopping & ~new", "done &= stopping"),
    (
        "decel time one period longer",
        "t - self.stop_t >= c.decel_time - 1e-12",
        "t - self.stop_t >= c.decel_time + c.period - 1e-12",
    ),
    (
        "stop speed doubled",
        "(np.abs(self.w_enc) < c.stop_speed)",
        "(np.abs(self.w_enc) < 2 * c.stop_speed)",
    ),
    (
        "brake gain halved",
        "np.clip(-self.config.decel_gain * self.w_enc",
        "np.clip(-0.5 * self.config.decel_gain * self.w_enc",
    ),
    (
        "brake not clipped",
        "return np.clip(-self.config.decel_gain * self.w_enc, -pm, pm)",
        "return -self.config.decel_gain * self.w_enc + 0 * pm",
    ),
    ("other twins' held command overwritten", "held[stopping] = u[stopping]", "held = u"),
]

#: Mutants no test can kill because they do not change behaviour, with the reason.
EQUIVALENT: dict[str, str] = {
    "emf_plausibility dropped": "an emf_plausibility trip needs the encoder/back-EMF mismatch at "
    "the trip instant, which escalates to category 0 by itself",
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tests", nargs="+", default=["tests/test_supervisor_rules.py"])
    ap.add_argument("--only", nargs="+", help="run the mutants whose name contains one of these")
    ap.add_argument(
        "--no-git-check",
        action="store_true",
        help="skip the uncommitted-changes check (a copy of the tree outside git)",
    )
    args = ap.parse_args(argv)
    mutants = [m for m in MUTANTS if args.only is None or any(o in m[0] for o in args.only)]
    dirty = (
        0
        if args.no_git_check
        else subprocess.run(["git", "diff", "--quiet", "--", str(TARGET)], cwd=ROOT).returncode
    )
    if dirty:
        print(f"error: {TARGET.relative_to(ROOT)} has uncommitted changes; commit them first")
        return 2
    original = TARGET.read_text()
    survived = 0
    # a kill (SIGTERM) restores the file too: it raises SystemExit, the finally below runs
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
    try:
        for name, old, new in mutants:
            if original.count(old) != 1:
                print(f"NOT APPLIED  {name} (the text occurs {original.count(old)} times)")
                survived += 1
                continue
            TARGET.write_text(original.replace(old, new))
            rc = subprocess.run(
                [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *args.tests],
                cwd=ROOT,
                capture_output=True,
            ).returncode
            if rc == 0 and name in EQUIVALENT:
                print(f"equivalent   {name} ({EQUIVALENT[name]})", flush=True)
                continue
            verdict = "killed  " if rc != 0 else "SURVIVED"
            survived += rc == 0
            print(f"{verdict}     {name}", flush=True)
    finally:
        TARGET.write_text(original)
    n_eq = sum(m[0] in EQUIVALENT for m in mutants)
    print(
        f"{len(mutants) - survived - n_eq} of {len(mutants) - n_eq} mutants killed "
        f"({n_eq} equivalent)"
    )
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
