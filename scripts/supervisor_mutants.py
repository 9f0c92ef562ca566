"""Hand mutants of the supervisor's rules, each run against the rule tests: killed or survived.

Usage::

    .venv/bin/python scripts/supervisor_mutants.py [--tests tests/test_supervisor_rules.py]

Each mutant is one textual change of the code that runs the rule: ``twin/supervisor_kernel.py``
for the checks' arithmetic (thresholds, comparisons, clamps, counters, the latch: the compiled
instant), ``twin/supervisor.py`` for the settings' windows, the escalation set, the reactions and
the completion rules.  The file is changed in place for the test run and restored after it (also
on Ctrl-C); a mutated kernel is compiled into a fresh numba cache of its own (the project's cache
is never written by a mutant); the script refuses to start when either file has uncommitted
changes, so a restored file is the committed one.
Prints one line per mutant and a total; exit 1 when a mutant survives or does not apply.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SUPERVISOR = "twin/supervisor.py"
KERNEL = "twin/supervisor_kernel.py"

#: (name, file, old text, new text); the old text must occur exactly once in the file.
MUTANTS: list[tuple[str, str, str, str]] = [
    # the three mutants that survived the suite (issue 25)
    (
        "i2t not clamped at 0",
        KERNEL,
        "fj[I2T, s, j] = _max(0.0, fj[I2T, s, j] + (i**2 - i2t_current**2) * P)",
        "fj[I2T, s, j] = fj[I2T, s, j] + (i**2 - i2t_current**2) * P",
    ),
    (
        "current dropped from the escalation set",
        SUPERVISOR,
        '"emf_plausibility", "current"}\n)',
        '"emf_plausibility"}\n)',
    ),
    (
        "stop done when ANY joint is slow",
        SUPERVISOR,
        "done = (np.abs(self.w_enc) < c.stop_speed).all(axis=1)",
        "done = (np.abs(self.w_enc) < c.stop_speed).any(axis=1)",
    ),
    # escalation set: each member removed, each non-member added
    (
        "supply dropped from the escalation set",
        SUPERVISOR,
        '{"supply", "encoder_frozen"',
        '{"encoder_frozen"',
    ),
    ("encoder_frozen dropped", SUPERVISOR, '"supply", "encoder_frozen", ', '"supply", '),
    (
        "pwm_runaway dropped",
        SUPERVISOR,
        '"pwm_runaway", "emf_plausibility", "current"}',
        '"emf_plausibility", "current"}',
    ),
    (
        "emf_plausibility dropped",
        SUPERVISOR,
        '"pwm_runaway", "emf_plausibility", "current"}',
        '"pwm_runaway", "current"}',
    ),
    (
        "watchdog added to the escalation set",
        SUPERVISOR,
        '"emf_plausibility", "current"}\n)',
        '"emf_plausibility", "current", "watchdog"}\n)',
    ),
    (
        "i2t added to the escalation set",
        SUPERVISOR,
        '"emf_plausibility", "current"}\n)',
        '"emf_plausibility", "current", "i2t"}\n)',
    ),
    (
        "following_error added to the escalation set",
        SUPERVISOR,
        '"emf_plausibility", "current"}\n)',
        '"emf_plausibility", "current", "following_error"}\n)',
    ),
    (
        "speed added to the escalation set",
        SUPERVISOR,
        '"emf_plausibility", "current"}\n)',
        '"emf_plausibility", "current", "speed"}\n)',
    ),
    (
        "envelope added to the escalation set",
        SUPERVISOR,
        '"emf_plausibility", "current"}\n)',
        '"emf_plausibility", "current", "envelope"}\n)',
    ),
    (
        "no escalation on a back-EMF mismatch at the trip",
        SUPERVISOR,
        " or bool(emf_bad[s].any())",
        "",
    ),
    # watchdog
    (
        "watchdog >= instead of >",
        KERNEL,
        "t - last_beat > watchdog_timeout + 1e-9",
        "t - last_beat >= watchdog_timeout - 1e-9",
    ),
    (
        "watchdog timeout doubled",
        KERNEL,
        "t - last_beat > watchdog_timeout + 1e-9",
        "t - last_beat > 2 * watchdog_timeout + 1e-9",
    ),
    # supply
    (
        "supply <= instead of <",
        KERNEL,
        "if bus[s, j] < supply_min * nominal:",
        "if bus[s, j] <= 0.99 * supply_min * nominal:",
    ),
    (
        "supply on all joints only",
        KERNEL,
        "if bus[s, j] < supply_min * nominal:\n            trip[1] = True",
        "trip[1] = (j == 0 or trip[1]) and bus[s, j] < supply_min * nominal",
    ),
    # encoder frozen
    (
        "frozen time > instead of >=",
        KERNEL,
        "if still >= frozen_time - 1e-12:",
        "if still > frozen_time + 1e-12:",
    ),
    ("frozen current < instead of <=", KERNEL, "ai <= frozen_current", "ai < frozen_current"),
    (
        "frozen timer not restarted by a low current",
        KERNEL,
        "moved | (ai <= frozen_current)",
        "moved",
    ),
    (
        "frozen on all joints only",
        KERNEL,
        "if still >= frozen_time - 1e-12:\n            trip[2] = True",
        "trip[2] = (j == 0 or trip[2]) and still >= frozen_time - 1e-12",
    ),
    # pwm runaway
    (
        "runaway bound without the command's voltage",
        KERNEL,
        "bound = (abs(v_cmd[j]) + ",
        "bound = (",
    ),
    ("runaway bound without the back-EMF term", KERNEL, "+ kn * abs(w_enc)) / res", ") / res"),
    ("runaway margin halved", KERNEL, "/ res + runaway_margin", "/ res + 0.5 * runaway_margin"),
    (
        "runaway counter not reset",
        KERNEL,
        "ij[RUNAWAY_N, s, j] + 1 if ai > bound else 0",
        "ij[RUNAWAY_N, s, j] + 1 if ai > bound else ij[RUNAWAY_N, s, j]",
    ),
    (
        "runaway persist > instead of >=",
        KERNEL,
        "if ij[RUNAWAY_N, s, j] >= n_persist:",
        "if ij[RUNAWAY_N, s, j] > n_persist:",
    ),
    # emf plausibility
    ("emf without a full window", KERNEL, "bad = full & (emf_gap", "bad = (emf_gap"),
    (
        "emf tolerance x1.05",
        KERNEL,
        "bad = full & (emf_gap > emf_tol)",
        "bad = full & (emf_gap > 1.05 * emf_tol)",
    ),
    (
        "emf counter not reset",
        KERNEL,
        "ij[EMF_N, s, j] + 1 if bad else 0",
        "ij[EMF_N, s, j] + 1 if bad else ij[EMF_N, s, j]",
    ),
    (
        "emf persist > instead of >=",
        KERNEL,
        "if ij[EMF_N, s, j] >= n_persist:",
        "if ij[EMF_N, s, j] > n_persist:",
    ),
    (
        "persist one instant longer",
        SUPERVISOR,
        "self.n_persist = max(1, round(c.persist / self.P))",
        "self.n_persist = max(1, round(c.persist / self.P)) + 1",
    ),
    (
        "speed window one instant longer",
        SUPERVISOR,
        "self.W = max(1, round(c.speed_window / self.P))",
        "self.W = max(1, round(c.speed_window / self.P)) + 1",
    ),
    (
        "back-EMF sign flipped",
        KERNEL,
        "w_emf = (v_cmd[j] - res * i) / kn",
        "w_emf = (v_cmd[j] + res * i) / kn",
    ),
    # current, i2t
    ("current x1.01", KERNEL, "if ai > current_max:", "if ai > 1.01 * current_max:"),
    ("current >= instead of >", KERNEL, "if ai > current_max:", "if ai >= current_max:"),
    ("current without abs", KERNEL, "if ai > current_max:", "if i > current_max:"),
    ("i2t rating not squared", KERNEL, "(i**2 - i2t_current**2)", "(i**2 - i2t_current)"),
    (
        "i2t budget >= 1.1x",
        KERNEL,
        "if fj[I2T, s, j] > i2t_budget:",
        "if fj[I2T, s, j] > 1.1 * i2t_budget:",
    ),
    # following error
    (
        "following error without abs",
        KERNEL,
        "if follow > following_error_max:",
        "if (q_ref - q) > following_error_max:",
    ),
    (
        "following error x1.05",
        KERNEL,
        "if follow > following_error_max:",
        "if follow > 1.05 * following_error_max:",
    ),
    (
        "following error on all joints only",
        KERNEL,
        "if follow > following_error_max:\n            trip[7] = True",
        "trip[7] = (j == 0 or trip[7]) and follow > following_error_max",
    ),
    # speed
    ("speed x1.05", KERNEL, "full_s & (v > speed_max)", "full_s & (v > 1.05 * speed_max)"),
    ("speed without a full window", KERNEL, "if full_s & (v > speed_max):", "if v > speed_max:"),
    (
        "speed filter one instant longer",
        SUPERVISOR,
        "n_filter = filter_instants(c.speed_filter, self.P)",
        "n_filter = filter_instants(c.speed_filter, self.P) + 1",
    ),
    (
        "speed filter = the 20 ms emf window",
        SUPERVISOR,
        "n_filter = filter_instants(c.speed_filter, self.P)",
        "n_filter = self.W",
    ),
    (
        "speed on the measured motion (the shift not subtracted)",
        KERNEL,
        "wa = ((qa - qr[o, s, a]) - (sr[ish, s, a] - sr[os_, s, a])) / (m * P)\n"
        "            wb = ((qb - qr[o, s, b]) - (sr[ish, s, b] - sr[os_, s, b])) / (m * P)",
        "wa = (qa - qr[o, s, a]) / (m * P)\n            wb = (qb - qr[o, s, b]) / (m * P)",
    ),
    (
        "following error against the path, not the commanded reference",
        KERNEL,
        "q_ref = q_cmd[s, j] if ipar[USE_CMD] else q_path[j]",
        "q_ref = q_path[j]",
    ),
    (
        "frozen encoder on a stalled shaft (back-EMF speed ignored)",
        KERNEL,
        "moved | (ai <= frozen_current) | (not turning)",
        "moved | (ai <= frozen_current)",
    ),
    (
        "frozen back-EMF speed >= 2x",
        KERNEL,
        "turning = abs(w_emf_avg[j]) > frozen_emf_speed",
        "turning = abs(w_emf_avg[j]) > 2 * frozen_emf_speed",
    ),
    # envelope
    ("inner radius without the margin", KERNEL, "(r < lo + workspace_margin) |", "(r < lo) |"),
    ("outer radius without the margin", KERNEL, "| (r > hi - workspace_margin)", "| (r > hi)"),
    (
        "no inner radius",
        KERNEL,
        "if (r < lo + workspace_margin) | (r > hi - workspace_margin):",
        "if r > hi - workspace_margin:",
    ),
    (
        "coupler without abs",
        KERNEL,
        "if abs(qb - qa) > par[COUPLER_MAX]:",
        "if (qb - qa) > par[COUPLER_MAX]:",
    ),
    (
        "joint range low only",
        KERNEL,
        "if (q < pj[JR_LO, j]) | (q > pj[JR_HI, j]):",
        "if q < pj[JR_LO, j]:",
    ),
    (
        "joint range high only",
        KERNEL,
        "if (q < pj[JR_LO, j]) | (q > pj[JR_HI, j]):",
        "if q > pj[JR_HI, j]:",
    ),
    # heartbeat counter
    ("heartbeat counter off", KERNEL, " | (missed > heartbeat_missed_max)", ""),
    (
        "heartbeat missed >= instead of >",
        KERNEL,
        "(missed > heartbeat_missed_max)",
        "(missed >= heartbeat_missed_max)",
    ),
    (
        "heartbeat window one tick longer",
        SUPERVISOR,
        "(max(1, round(c.heartbeat_window / self.Ts)), self.nsim)",
        "(max(1, round(c.heartbeat_window / self.Ts)) + 1, self.nsim)",
    ),
    # the hand's force
    ("force x1.01", KERNEL, "if hand > force_max:", "if hand > 1.01 * force_max:"),
    (
        "force cross-check tolerance x1.5",
        KERNEL,
        "if gap > force_crosscheck_tol else 0",
        "if gap > 1.5 * force_crosscheck_tol else 0",
    ),
    (
        "force cross-check counter not reset",
        KERNEL,
        "if gap > force_crosscheck_tol else 0",
        "if gap > force_crosscheck_tol else it[CROSS_N, s]",
    ),
    (
        "force cross-check without persistence",
        KERNEL,
        "if it[CROSS_N, s] >= ipar[N_PERSIST]:",
        "if it[CROSS_N, s] >= 1:",
    ),
    (
        "current force without the motor mounting",
        KERNEL,
        "tau_a = pj[DRV_DIR, a] * kn * cur[s, a]\n        tau_b = pj[DRV_DIR, b] * kn * cur[s, b]",
        "tau_a = kn * cur[s, a]\n        tau_b = kn * cur[s, b]",
    ),
    (
        "force above ISO allowed without override",
        SUPERVISOR,
        "if self.force_max > ISO_HAND_QUASI_STATIC and not self.force_override:",
        "if self.force_max > 2 * ISO_HAND_QUASI_STATIC and not self.force_override:",
    ),
    # cause-aware reactions
    (
        "patient cause: YIELD replaced by a stop",
        SUPERVISOR,
        '        if cause == "patient":\n            self.state[s] = YIELDING\n',
        '        if cause == "patient":\n'
        "            self.state[s] = SAFE\n"
        "            return True\n",
    ),
    (
        "timing cause stopped at once",
        SUPERVISOR,
        '        if cause == "timing":\n'
        "            self.state[s] = STOPPING\n"
        "            return False",
        '        if cause == "timing":\n            self.state[s] = SAFE\n            return True',
    ),
    (
        "cause-aware stop left open",
        SUPERVISOR,
        "self.safe_mode[s] = DRIVE_SHORT",
        "self.safe_mode[s] = DRIVE_OPEN",
    ),
    (
        "yield ends without the hand force",
        SUPERVISOR,
        "over &= self.hand_force <= c.patient_force",
        "over &= self.hand_force >= 0",
    ),
    (
        "encoder_disagreement: >= on the tolerance",
        SUPERVISOR,
        "np.where(gap > c.encoder_disagreement_max,",
        "np.where(gap >= c.encoder_disagreement_max,",
    ),
    (
        "encoder_disagreement: one instant fewer",
        SUPERVISOR,
        "bad = self._disagree_n >= self.n_persist",
        "bad = self._disagree_n >= self.n_persist - 1",
    ),
    (
        "encoder_disagreement: the checks on the controller's encoder",
        SUPERVISOR,
        "            y = self.own_encoder.read(self._2d(q_true)) * self.enc_dir\n",
        "            _ = self.own_encoder.read(self._2d(q_true)) * self.enc_dir\n",
    ),
    (
        "encoder_disagreement dropped from the escalation set",
        SUPERVISOR,
        'ESCALATING_CHECKS |= {"encoder_disagreement"}',
        "ESCALATING_CHECKS |= set()",
    ),
    (
        "yield ends only below patient_force",
        SUPERVISOR,
        "over &= self.hand_force <= c.patient_force",
        "over &= self.hand_force < c.patient_force",
    ),
    (
        "yield time one period longer",
        SUPERVISOR,
        "t - self.trip_t >= c.yield_time - 1e-12",
        "t - self.trip_t >= c.yield_time + c.period - 1e-12",
    ),
    ("yield not force-limited", SUPERVISOR, "force_limit=c.yield_force,", "force_limit=1e9,"),
    ("yield gain halved", SUPERVISOR, "gain=c.yield_gain,", "gain=0.5 * c.yield_gain,"),
    (
        "patient force ignored in the classification",
        SUPERVISOR,
        "hand_force=float(self.hand_force[s]),",
        "hand_force=0.0,",
    ),
    (
        "the drive's plausibility ignored in the classification",
        SUPERVISOR,
        "drive_plausible=plausible,",
        "drive_plausible=True,",
    ),
    # trip, latch, priority
    (
        "trip not latched (re-trips while stopped)",
        KERNEL,
        "flags[s, nc + nj] = armed & any_trip",
        "flags[s, nc + nj] = any_trip",
    ),
    (
        "reason = the last failing check",
        SUPERVISOR,
        "first = np.argmax(trips, axis=1)",
        "first = trips.shape[1] - 1 - np.argmax(trips[:, ::-1], axis=1)",
    ),
    # stops
    (
        "category 0 open/short swapped",
        SUPERVISOR,
        'DRIVE_OPEN if c.stop0 == "open" else DRIVE_SHORT',
        'DRIVE_SHORT if c.stop0 == "open" else DRIVE_OPEN',
    ),
    ("stop done at the trip instant", SUPERVISOR, "done &= stopping & ~new", "done &= stopping"),
    (
        "decel time one period longer",
        SUPERVISOR,
        "t - self.stop_t >= c.decel_time - 1e-12",
        "t - self.stop_t >= c.decel_time + c.period - 1e-12",
    ),
    (
        "stop speed doubled",
        SUPERVISOR,
        "(np.abs(self.w_enc) < c.stop_speed)",
        "(np.abs(self.w_enc) < 2 * c.stop_speed)",
    ),
    (
        "brake gain halved",
        SUPERVISOR,
        "np.clip(-self.config.decel_gain * self.w_enc",
        "np.clip(-0.5 * self.config.decel_gain * self.w_enc",
    ),
    (
        "brake not clipped",
        SUPERVISOR,
        "return np.clip(-self.config.decel_gain * self.w_enc, -pm, pm)",
        "return -self.config.decel_gain * self.w_enc + 0 * pm",
    ),
    (
        "other twins' held command overwritten",
        SUPERVISOR,
        "held[stopping] = u[stopping]",
        "held = u",
    ),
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
    targets = (SUPERVISOR, KERNEL)
    dirty = (
        0
        if args.no_git_check
        else subprocess.run(["git", "diff", "--quiet", "--", *targets], cwd=ROOT).returncode
    )
    if dirty:
        print(f"error: {' or '.join(targets)} has uncommitted changes; commit them first")
        return 2
    original = {f: (ROOT / f).read_text() for f in targets}
    survived = 0
    # a kill (SIGTERM) restores the file too: it raises SystemExit, the finally below runs
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
    try:
        for name, target, old, new in mutants:
            text = original[target]
            if text.count(old) != 1:
                print(f"NOT APPLIED  {name} (the text occurs {text.count(old)} times in {target})")
                survived += 1
                continue
            env = dict(os.environ)
            with tempfile.TemporaryDirectory() as cache:
                if target == KERNEL:  # the mutated kernel compiles into a cache of its own
                    env["NUMBA_CACHE_DIR"] = cache
                (ROOT / target).write_text(text.replace(old, new))
                rc = subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "pytest",
                        "-q",
                        "-x",
                        "-p",
                        "no:cacheprovider",
                        *args.tests,
                    ],
                    cwd=ROOT,
                    capture_output=True,
                    env=env,
                ).returncode
                (ROOT / target).write_text(text)
            if rc == 0 and name in EQUIVALENT:
                print(f"equivalent   {name} ({EQUIVALENT[name]})", flush=True)
                continue
            verdict = "killed  " if rc != 0 else "SURVIVED"
            survived += rc == 0
            print(f"{verdict}     {name}", flush=True)
    finally:
        for f, text in original.items():
            if (ROOT / f).read_text() != text:
                (ROOT / f).write_text(text)
    n_eq = sum(m[0] in EQUIVALENT for m in mutants)
    print(
        f"{len(mutants) - survived - n_eq} of {len(mutants) - n_eq} mutants killed "
        f"({n_eq} equivalent)"
    )
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
