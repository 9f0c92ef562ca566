"""``rehabtwin ellipse``: the main job — the coupled twin along the article's ellipse (Eq. 40).

Builds one run spec (experiments.spec.RunSpec), runs it through the one loop and writes a run
folder (experiments.store.RunFolder): config.json (the spec: everything needed to re-run),
status.json, metrics.json (joint RMSE in deg, handle error in mm, peak current, safety
violations, all over one scoring window: the second lap), record.npz (partial if the run failed)
and tracking.png.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from experiments.cli import (
    CONTROLLER_HELP,
    CONTROLLER_NAMES,
    DEFAULT_DURATION_S,
    DEFAULT_TS_S,
    HelpFormatter,
    add_reference_args,
    add_twin_args,
)
from experiments.outputs import declare

DESCRIPTION = """\
The main job: the coupled closed-chain twin (both motors, the parallelogram, the payload) tracks
the article's ellipse (Eq. 40) with the tuned tracking fuzzy PDC (pdc, default), the strong
PID (pid) or the article's own PDC law (pdc-article).

Writes OUT/config.json (the run spec), OUT/status.json (running / ok / failed / invalid, with the
reason), OUT/metrics.json (every metric and safety check over ONE window: the second lap),
OUT/record.npz (partial if the run failed) and OUT/tracking.png.  Bad input changes nothing in
OUT; a run first removes the files an earlier run wrote there (OUT/.rehabtwin-files.json lists
them) and never touches another file.  Exit status: 0 ok, 1 the run failed or is invalid, 2 bad
input (also: a file in OUT that rehabtwin did not write, another process writing OUT), 3 the run
finished but exceeded one of its safety limits somewhere in it (the summary names them), 4 the
run finished within its limits but the supervisor stopped the robot before any injected fault
(the summary names the check, time and state).

Precedence of twin parameters: defaults < --config FILE < --set KEY=VALUE < --payload.
"""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``ellipse`` subcommand."""
    p = sub.add_parser(
        "ellipse",
        help="coupled twin along the article's ellipse (the main job)",
        description=DESCRIPTION,
        formatter_class=HelpFormatter,
    )
    p.add_argument("--out", type=Path, default=Path("reports/ellipse"), help="run folder")
    p.add_argument(
        "--controller",
        default=None,
        help=f"controller registry name, one of {', '.join(CONTROLLER_NAMES)} ({CONTROLLER_HELP})",
    )
    p.add_argument(
        "--controller-param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a parameter of the controller's factory (repeatable), e.g. reading=NAME for "
        "pdc-article (controllers/article_readings.py); VALUE is a Python literal or a string",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=DEFAULT_DURATION_S,
        help="run length, s (default: two laps, 4 pi = 12.566 s)",
    )
    p.add_argument("--Ts", type=float, default=DEFAULT_TS_S, help="control period, s")
    p.add_argument(
        "--calibrate",
        action="store_true",
        help="run the start-up calibration motion first and tell the controller its estimate "
        "(metrics.json: calibration)",
    )
    p.add_argument(
        "--payload",
        type=float,
        default=None,
        metavar="KG",
        help="extra handle mass, kg (default: the config's payload.mass, else 0)",
    )
    _add_fault_and_loop_arguments(p)
    add_twin_args(p)
    add_reference_args(p)
    p.set_defaults(func=_main, outputs=declare(*OUTPUTS, command="ellipse", legacy=(*OUTPUTS,)))


#: The files ``ellipse`` writes in its run folder (experiments.store.RunFolder).
OUTPUTS: tuple[str, ...] = (
    "config.json",
    "status.json",
    "metrics.json",
    "record.npz",
    "tracking.png",
)


def _add_fault_and_loop_arguments(p: argparse.ArgumentParser) -> None:
    """Faults, the supervisor and the controller in the loop (SIL / PIL)."""
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="JSON",
        help="a timed fault event, repeatable (twin.faults, docs/faults.md), e.g. --fault "
        '\'{"kind": "driver_stuck", "joint": "q1", "start": 2.0, "pwm": 255}\'',
    )
    p.add_argument(
        "--supervisor",
        default=None,
        metavar="JSON",
        help="run the safety supervisor with these settings (twin.supervisor; '{}' for its "
        "defaults: 5 ms, its own encoder, cause-aware reactions)",
    )
    p.add_argument(
        "--sil",
        type=Path,
        default=None,
        metavar="DIR",
        help="software in the loop: run the compiled C export in DIR (rehabtwin export) instead "
        "of the Python controller (default: the Python controller)",
    )
    p.add_argument(
        "--pil",
        type=Path,
        default=None,
        metavar="DIR",
        help="processor in the loop: the firmware of an export built for a target (rehabtwin "
        "export --target atmega2560|cortex-m4f) computes every duty in its emulator; "
        "metrics.json gets its per-tick cycles (default controller: the export's)",
    )
    p.add_argument(
        "--pil-delay",
        action="store_true",
        help="with --pil: run a first pass to measure the target's worst tick, then the run "
        "with timing.delay set to that measured time (and no jitter)",
    )


def _json_arg(flag: str, text: str) -> Any:
    """A JSON flag value, or a :class:`ConfigError` naming the flag."""
    import json

    from twin.errors import ConfigError

    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{flag} must be JSON ({exc.msg} at char {exc.pos}): {text!r}") from None


def run_ellipse(out: Path, spec: Any) -> Any:
    """Run ``spec`` into the run folder ``out`` and return its :class:`RunResult`.

    Only the run's own files change (:class:`experiments.store.RunFolder`): a foreign file where
    it would write is refused before anything changes.
    """
    import time

    from experiments.assemble import assemble
    from experiments.scoring import drive
    from experiments.self_calibration import calibrate_specs
    from experiments.store import RunFolder

    t0 = time.perf_counter()
    # built first: a spec that cannot be built (a controller refusing the period, a timing
    # error) is refused before anything in OUT changes
    calibrate_specs(spec)  # --calibrate: the start-up calibration, told to the controller
    loop = assemble(spec)
    folder = RunFolder(out)
    folder.begin(spec, figures=("tracking.png",))
    try:
        try:
            result = drive(spec, loop, t0)
        except BaseException as exc:
            folder.status(
                "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed",
                f"{type(exc).__name__}: {exc}",
            )
            raise
        folder.finish(result)
        if result.record is not None and len(result.record) > 1:
            from experiments.plots import tracking_figure

            tracking_figure(
                result.record,
                out / "tracking.png",
                title=f"coupled twin, ellipse, {spec.controller}",
            )
    finally:
        folder.close()
    return result


def controller_params(items: list[str]) -> dict[str, Any]:
    """``["k=v", ...]`` -> ``{k: literal(v) or v}``; refuses an item without ``=``."""
    import ast

    from twin.config import ConfigError

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--controller-param takes KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key.strip()] = value
    return out


def spec_from_args(args: argparse.Namespace) -> Any:
    """The run spec of the ``ellipse`` flags."""
    from experiments.cli import reference_from_args, twin_from_args
    from experiments.spec import RunSpec

    pil = getattr(args, "pil", None)
    controller = args.controller
    if controller is None:  # an export's own controller, else the default
        controller = _export_controller(args.sil if args.sil is not None else pil) or "pdc"
    if getattr(args, "pil_delay", False) and pil is None:
        from twin.errors import ConfigError

        raise ConfigError("--pil-delay needs --pil DIR (the target whose time it measures)")
    return RunSpec(
        plant="coupled",
        twin=twin_from_args(args, **{"payload.mass": args.payload}),
        reference=reference_from_args(args),
        controller=controller,
        controller_params=controller_params(getattr(args, "controller_param", [])),
        Ts=args.Ts,
        duration=args.duration,
        faults=[_json_arg("--fault", f) for f in getattr(args, "fault", [])],
        supervisor=(
            None
            if getattr(args, "supervisor", None) is None
            else _json_arg("--supervisor", args.supervisor)
        ),
        sil=None if args.sil is None else str(args.sil),
        pil=None if pil is None else str(pil),
        calibrate=bool(getattr(args, "calibrate", False)),
    )


def _export_controller(directory: Path | None) -> str | None:
    """The controller an export directory holds (None: no directory or no manifest there)."""
    import json

    if directory is None:
        return None
    try:
        manifest = json.loads((Path(directory) / "manifest.json").read_text())
        kind, controller = manifest.get("kind"), str(manifest["controller"])
    except (OSError, ValueError, KeyError, AttributeError):
        return None  # the spec's own check names what is wrong
    if kind == "supervisor":
        from twin.errors import ConfigError

        raise ConfigError(
            f"{directory} holds the supervisor's export (rehabtwin export --supervisor), not a "
            "controller's: --sil / --pil take a folder of `rehabtwin export --controller NAME`"
        )
    return controller


def _with_measured_delay(spec: Any) -> Any:
    """``spec`` with ``timing.delay`` = the worst tick its PIL target measures (one pass)."""
    import dataclasses

    from experiments.running import run_spec

    first = run_spec(spec)
    stats = (first.metrics or {}).get("pil")
    if not stats:
        from twin.errors import ConfigError

        raise ConfigError(f"--pil-delay: the measuring pass did not finish ({first.reason})")
    if stats["time_max_s"] >= spec.Ts:
        from twin.errors import ConfigError

        raise ConfigError(
            f"--pil-delay: the worst tick on the {stats['target']} takes "
            f"{1e3 * stats['time_max_s']:.1f} ms, beyond Ts = {1e3 * spec.Ts:g} ms: the "
            "controller does not fit this target (run without --pil-delay for its cycles)"
        )
    twin = dict(spec.to_dict().get("twin", {}))
    twin["timing"] = dict(twin.get("timing", {})) | {"delay": stats["time_max_s"], "jitter": 0.0}
    return dataclasses.replace(spec, twin=twin)


def _main(args: argparse.Namespace) -> int:
    spec = spec_from_args(args)  # bad input is refused here, before OUT changes
    if getattr(args, "pil_delay", False):
        spec = _with_measured_delay(spec)
    result = run_ellipse(args.out, spec)
    if not result.ok:
        print(
            f"rehabtwin ellipse: run {result.status}: {result.reason}; partial record and "
            f"status in {args.out}/"
        )
        return 1
    m = result.metrics
    rmse = ", ".join(f"{k} {v:.4f} deg" for k, v in m["joint_rmse_deg"].items())
    a, b = result.window
    from experiments.outcome import safety_outcome

    flags, code = safety_outcome(result)  # the trip and the limits exceeded: exit 3 / 4
    sil = f", SIL {spec.sil}" if spec.sil else ""
    if spec.pil and m.get("pil"):
        st = m["pil"]
        sil = (
            f", PIL {st['target']}: {st['cycles_median']:.0f} / {st['cycles_max']:.0f} "
            f"cycles median / max, {100 * st['share_of_Ts_max']:.1f} % of Ts"
            + ("" if st["fits"] else ", the worst tick does NOT fit Ts")
        )
    print(
        f"ellipse ({spec.controller}{sil}): joint RMSE {rmse}; handle RMS error "
        f"{m['handle_error_mm']['rms_mm']:.3f} mm (window {a:.3f}-{b:.3f} s){flags}; "
        f"report in {args.out}/"
    )
    return code
