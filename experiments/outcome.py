"""What a finished run's one-line summary says about safety, and the exit status it earns.

A run that finished (status ``ok``) can still have done what the robot must not: exceeded one of
its own safety limits (:class:`twin.safety.SafetyLimits`, the spec's ``limits``) somewhere in the
run, or been stopped by its safety supervisor before any fault was injected (a false alarm, or a
controller the supervisor would not let run: the tracking metrics are then those of a stopped
robot).  Neither may read as a plain success, so :func:`safety_outcome` gives the summary's
words (the trip's check, time and state; the limits exceeded over the whole run and in the
scoring window) and the exit status:

=====  ====================================================================================
0      finished, within every safety limit over the whole run, no trip before a fault
3      :data:`EXIT_LIMITS`: finished, but a safety limit was exceeded somewhere in the run
4      :data:`EXIT_STOPPED`: finished within the limits, but the supervisor stopped the robot
       before any injected fault (or in a run without one)
=====  ====================================================================================

(1 stays a failed or invalid run, 2 bad input, 130 Ctrl-C; a run that both exceeds a limit and
was stopped before its fault gets 3.)  The safety limits are checked over the WHOLE run here (a
limit is not a score: a speed peak in the start transient or after a trip counts), while the
metrics' ``safety`` block stays over the scoring window.
"""

from __future__ import annotations

from typing import Any

from twin.safety import assess
from twin.supervisor import supervisor_summary

__all__ = ["EXIT_LIMITS", "EXIT_OK", "EXIT_STOPPED", "safety_outcome"]

EXIT_OK = 0
#: A safety limit of the run was exceeded (over the whole run).
EXIT_LIMITS = 3
#: The supervisor stopped the robot before any injected fault.
EXIT_STOPPED = 4

_STATE = {0: "armed", 1: "stopping", 2: "stopped", 3: "yielding"}


def safety_outcome(result: Any) -> tuple[str, int]:
    """The summary's safety words for a finished run and its exit status (module docstring).

    Parameters
    ----------
    result : experiments.scoring.RunResult
        A run with status ``ok`` (its record, spec and windowed ``safety``).

    Returns
    -------
    text : str
        ``"; supervisor: tripped speed at 0.045 s (stopped, before any fault); safety flags
        over the run: handle_speed (in the window: none)"``, or the words for a run without a
        supervisor / without a flag.
    code : int
        :data:`EXIT_OK`, :data:`EXIT_LIMITS` or :data:`EXIT_STOPPED`.
    """

    record, spec = result.record, result.spec
    parts: list[str] = []
    stopped_early = False
    sup = supervisor_summary(record) if record is not None else None
    if sup is not None:
        if sup["tripped"]:
            t_trip = float(sup["trip_time_s"])
            first = min((float(f["start"]) for f in spec.faults or ()), default=None)
            stopped_early = first is None or t_trip < first - 1e-9
            if first is None:
                when = "no fault injected"
            elif stopped_early:
                when = "before the fault"
            else:
                when = f"{(t_trip - first) * 1e3:.0f} ms after the fault"
            state = _STATE.get(int(sup["final_state"]), str(sup["final_state"]))
            cause = f", cause {sup['cause']}" if sup.get("cause") else ""
            parts.append(
                f"supervisor: tripped {sup['reason']} at {t_trip:.3f} s ({state}, {when}{cause})"
            )
        else:
            parts.append("supervisor: armed, no trip")
    window = sorted({v["name"] for v in (result.safety or {}).get("violations", [])})
    whole: list[str] = []
    if record is not None and len(record):
        full = assess(record, spec.safety_limits(), start=float(record.t[0]))
        whole = sorted({v["name"] for v in full["violations"]})
    if result.safety is not None or whole:
        parts.append(
            f"safety flags over the run: {', '.join(whole) or 'none'} "
            f"(in the window: {', '.join(window) or 'none'})"
        )
    text = "".join(f"; {p}" for p in parts)
    if whole:
        return text, EXIT_LIMITS
    if stopped_early:
        return text, EXIT_STOPPED
    return text, EXIT_OK
