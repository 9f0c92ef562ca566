"""``rehabtwin render RUN``: offscreen video (MP4 or GIF) of a recorded run.

``RUN`` is a run record (``.npz``) or a report folder holding ``record.npz`` (as written by
``rehabtwin ellipse``).  The reference handle path and the handle trail are drawn into the scene;
``--ghost RUN2`` overlays a second run as a tinted translucent robot (e.g. the decoupled
prediction on the coupled run).  ``--speed 10`` is a 10x time-lapse.  Every frame carries a colour
key (top right) and a read-out (top left: run time, joint errors in deg, handle error in mm, the
safety state when the record has one).  ``--quality fast`` (default) suits software rendering,
``--quality high`` is the model's own shadow / anti-aliasing setting with the floor reflection.
Rendering is offscreen (EGL, or OSMesa where installed; ``MUJOCO_GL`` chooses).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from twin.record import RunRecord

#: Decoupled plants a coupled run can be re-run on, joint by joint (``--ghost-decoupled``).
DECOUPLED_PLANTS: tuple[str, ...] = ("bench", "ts")


def run_controller_name(record: RunRecord) -> str | None:
    """The registry name of the controller a run used: its run spec's ``controller``
    (``meta['spec']``, every run of a RunSpec), else an older record's ``meta['job']``; None when
    the record does not say."""
    for key in ("spec", "job"):
        entry = record.meta.get(key)
        if isinstance(entry, dict) and isinstance(entry.get("controller"), str):
            return entry["controller"]
    return None


def _controller_of(record: RunRecord) -> str:
    name = run_controller_name(record)
    if name is None:
        from twin.errors import ConfigError

        raise ConfigError(
            "the record does not name its controller (no meta['spec']['controller']); give one "
            "of the registry's names explicitly (--controller)"
        )
    return name


def decoupled_run(
    record: RunRecord, plant: str = "bench", controller: str | None = None
) -> RunRecord:
    """The decoupled prediction of a coupled run, as one record posable on the coupled robot.

    Each joint's reference (``q_ref`` of ``record``) is tracked alone, by the same controller, on
    a single-joint plant — the single-actuator bench twin (``"bench"``) or the article's TS fuzzy
    model (``"ts"``) — as the article validated its controller.  The joints' runs are joined into
    one record with the coupled run's joint names, so the robot can be drawn in the pose the
    decoupled model predicts (a ghost over the coupled run).

    Each joint runs on its own plant of the registry (the bench of that joint, carrying the
    coupled robot's d11 / d22, with the record's twin config; or the TS model) at the record's
    own control period ``meta['Ts']``, assembled by :func:`experiments.assemble.assemble` from a
    run spec of that joint (its controller told what the record's controller was told).

    Parameters
    ----------
    record : RunRecord
        A coupled run with ``q_ref`` and ``meta['Ts']``.
    plant : str
        One of :data:`DECOUPLED_PLANTS`.
    controller : str, optional
        Registry name; default the run's own (:func:`run_controller_name`).

    Raises
    ------
    RehabTwinError
        A one-line refusal when the plant or the controller cannot run at the record's Ts —
        the TS model holds at its identified period only (``TSModelError``), ``pid`` and
        ``pdc`` ship gains tuned at the assumed 0.025 s (``experiments.registry.RegistryError``).
    ValueError
        An unknown plant, or no controller name given or recorded.
    """
    from experiments.assemble import assemble
    from experiments.spec import RunSpec
    from twin.errors import RehabTwinError
    from twin.references import ArrayReference

    if plant not in DECOUPLED_PLANTS:
        from twin.errors import ConfigError

        raise ConfigError(f"unknown decoupled plant {plant!r}; valid: {DECOUPLED_PLANTS}")
    name = controller or _controller_of(record)
    Ts = record.Ts  # the record's own control period: the ghost runs at it or not at all
    t = record.t
    q_ref = np.asarray(record["q_ref"], dtype=float)
    twin_config = _record_twin(record) if plant == "bench" else None
    told = _record_told(record) if plant == "bench" else None
    # hold the last reference a little past the end (a PDC previews one tick ahead)
    t_ext = np.concatenate([t, t[-1] + Ts * np.arange(1, 4)])
    q_ext = np.vstack([q_ref, np.repeat(q_ref[-1:], 3, axis=0)])
    columns: dict[str, dict[str, Any]] = {}
    for j, joint in enumerate(record.joint_names):
        ref = ArrayReference(t=t_ext, q=q_ext[:, j], joint_names=(joint,))
        try:
            spec = RunSpec(
                plant=plant, joint=joint, controller=name, Ts=Ts, duration=len(t) * Ts,
                twin={} if twin_config is None else twin_config.to_dict(), controller_twin=told,
            )  # fmt: skip
            loop = assemble(spec, reference=ref)
        except RehabTwinError as exc:  # e.g. the TS model at another Ts: one clear line
            msg = " ".join(f"no decoupled {plant} run of this Ts = {Ts:g} s record: {exc}".split())
            try:
                err: RehabTwinError = type(exc)(msg)
            except TypeError:
                err = RehabTwinError(msg)
            raise err from exc
        rec = loop.run()
        columns[joint] = {k: rec[k][:, 0] for k in ("q", "q_meas", "pwm") if k in rec}
    chans = {
        k: np.stack([columns[j][k] for j in record.joint_names], axis=1)
        for k in ("q", "q_meas", "pwm")
        if all(k in columns[j] for j in record.joint_names)
    }
    chans["q_ref"] = q_ref.copy()
    meta = {
        "Ts": Ts,
        "joint_names": list(record.joint_names),
        "scene": record.meta.get("scene"),
        "controller": name,
        "decoupled_plant": plant,
        "decoupled_from": record.meta.get("model_hash"),
    }
    return RunRecord(t=t.copy(), channels=chans, meta=meta)


def _record_twin(record: RunRecord) -> Any:
    """The twin config of a record's spec (``meta['spec']['twin']``), else the defaults (None)."""
    spec = record.meta.get("spec")
    if isinstance(spec, dict) and isinstance(spec.get("twin"), dict):
        from twin.config import TwinConfig

        twin = {k: v for k, v in spec["twin"].items() if k != "patient"}  # no arm on a bench
        return TwinConfig.from_dict(twin, source="the record's spec")
    return None


def _record_told(record: RunRecord) -> Any:
    """What the record's controller was told (``meta['spec']['controller_twin']``; None: the
    truth)."""
    spec = record.meta.get("spec")
    told = spec.get("controller_twin") if isinstance(spec, dict) else None
    return told if isinstance(told, dict) else None


def resolve_run(path: Path) -> Path:
    """Return the record file of ``path``: the file itself or ``<folder>/record.npz``.

    Raises
    ------
    FileNotFoundError
        Naming what was looked for.
    """
    if path.is_dir():
        candidate = path / "record.npz"
        if not candidate.is_file():
            raise FileNotFoundError(f"folder {str(path)!r} holds no record.npz")
        return candidate
    if not path.is_file():
        raise FileNotFoundError(f"no run record at {str(path)!r} (give an .npz or a report folder)")
    return path


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``render`` subcommand."""
    p = sub.add_parser(
        "render",
        help="offscreen MP4/GIF video of a recorded run",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run", type=Path, help="record .npz or report folder with record.npz")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="video file, .mp4 or .gif (default: next to the record, same stem, .mp4)",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--ghost", type=Path, default=None, help="second run drawn as a ghost")
    g.add_argument(
        "--ghost-decoupled",
        choices=DECOUPLED_PLANTS,
        default=None,
        help="ghost: the run's references tracked joint by joint on the bench twin or TS model",
    )
    p.add_argument("--controller", default=None, help="controller for --ghost-decoupled")
    p.add_argument(
        "--ghost-layout",
        choices=("overlay", "side"),
        default="overlay",
        help="overlay: the ghost tinted over the robot (default); side: run | ghost side by side",
    )
    p.add_argument("--width", type=int, default=640, help="pixels (default 640)")
    p.add_argument("--height", type=int, default=480, help="pixels (default 480)")
    p.add_argument("--fps", type=float, default=30.0, help="video frames per second")
    p.add_argument(
        "--speed", type=float, default=1.0, help="run seconds per video second (time-lapse)"
    )
    p.add_argument("--start", type=float, default=None, help="first run time shown, s")
    p.add_argument("--end", type=float, default=None, help="last run time shown, s")
    p.add_argument(
        "--camera", default=None, help="a camera of the model ('top', 'perspective'); default free"
    )
    p.add_argument("--azimuth", type=float, default=None, help="free camera azimuth, deg")
    p.add_argument("--elevation", type=float, default=None, help="free camera elevation, deg")
    p.add_argument("--distance", type=float, default=None, help="free camera distance, m")
    p.add_argument(
        "--quality",
        choices=("fast", "high"),
        default="fast",
        help="fast (default): shadow map 1024, no MSAA, no reflection, fitted to software "
        "rendering; high: shadow map 4096, 4x MSAA, floor reflection",
    )
    p.add_argument("--no-shadow", action="store_true", help="no shadows (fastest)")
    p.add_argument("--no-reflection", action="store_true", help="no floor reflection")
    p.add_argument("--no-reference", action="store_true", help="do not draw the reference path")
    p.add_argument("--no-trail", action="store_true", help="do not draw the handle trail")
    p.add_argument("--no-label", action="store_true", help="no time / error read-out")
    p.add_argument("--no-key", action="store_true", help="no colour key")
    p.add_argument(
        "--at-handle",
        action="store_true",
        help="draw the paths at the handle's height (default: above the robot, never hidden)",
    )
    p.add_argument("--mp4-quality", type=int, default=7, help="MP4 quality 1-10")
    p.add_argument("--backend", choices=("egl", "osmesa", "glfw"), default=None)
    p.add_argument("--still", type=Path, default=None, help="also save the last frame as PNG")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace --out / --still even when rehabtwin did not write the file there "
        "(default: only its own earlier video is replaced)",
    )
    p.set_defaults(func=_main, outputs=_outputs)


def _outputs(args: argparse.Namespace) -> Any:
    """What ``render`` writes: the video (``--out``, default next to the record) and the
    ``--still`` PNG, each replaced only when it is rehabtwin's own or with ``--force``."""
    from experiments.store import Outputs

    out = args.out if args.out is not None else _default_out(resolve_run(args.run))
    video = Outputs.file(out, command="render", force=args.force)
    if args.still is None:
        return video
    still = Outputs.file(args.still, command="render", force=args.force, flag="--still")
    return Outputs(video.folder, video.names, command="render", clean=False,
                   force=args.force, also=(still,))  # fmt: skip


def _default_out(run_path: Path) -> Path:
    return run_path.with_name(run_path.stem + ".mp4")


def _run_label(record: RunRecord) -> str:
    """Title of a run in a side-by-side video: its scene and controller, where it says."""
    scene = record.meta.get("scene")
    ctrl = run_controller_name(record)
    parts = [f"{scene} twin" if scene else "run"] + ([f"({ctrl})"] if ctrl else [])
    return " ".join(parts)


#: Channels a drawn record must hold finite (those it has).
DRAWN_CHANNELS: tuple[str, ...] = ("q", "q_meas", "q_ref", "handle_xy", "handle_ref_xy")


def load_drawable(path: Path) -> RunRecord:
    """The record of ``path`` (:func:`resolve_run`), refused in one line when it is not a readable
    run record or a channel it draws holds NaN / inf (:meth:`RunRecord.require_finite`)."""
    record = RunRecord.load(resolve_run(path))
    record.require_finite(*DRAWN_CHANNELS)
    return record


def _main(args: argparse.Namespace) -> int:
    from twin.visual.render import VideoOptions, check_format

    run_path = resolve_run(args.run)
    out = args.out or _default_out(run_path)
    opts = VideoOptions(
        width=args.width,
        height=args.height,
        fps=args.fps,
        speed=args.speed,
        start=args.start,
        end=args.end,
        camera=args.camera,
        azimuth=args.azimuth,
        elevation=args.elevation,
        distance=args.distance,
        quality=args.quality,
        shadow=False if args.no_shadow else None,
        reflection=False if args.no_reflection else None,
        reference=not args.no_reference,
        trail=not args.no_trail,
        label=not args.no_label,
        key=not args.no_key,
        lift_paths=not args.at_handle,
        ghost_label="ghost",
        ghost_layout=args.ghost_layout,
        mp4_quality=args.mp4_quality,
        backend=args.backend,
    )
    # every argument is checked before a run is loaded, computed or a file written
    opts.validate()
    check_format(Path(out))
    if args.still is not None and args.still.suffix.lower() != ".png":
        from twin.errors import RenderOptionError

        raise RenderOptionError(f"--still must name a .png file, got {str(args.still)!r}")
    if args.controller is not None and not args.ghost_decoupled:
        from twin.errors import ConfigError

        raise ConfigError("--controller names the controller of --ghost-decoupled; give both")
    _check_camera(args)
    from experiments.store import writing

    record = load_drawable(run_path)
    ghost = load_drawable(args.ghost) if args.ghost else None
    _check_span(args, record)
    with writing(args.outputs(args)):
        return _render(args, opts, record, ghost, out)


def _check_camera(args: argparse.Namespace) -> None:
    """The free camera's angles finite (deg) and its distance a finite length > 0 (m)."""
    import math

    from twin.errors import RenderOptionError

    for flag, v in (("--azimuth", args.azimuth), ("--elevation", args.elevation)):
        if v is not None and not math.isfinite(v):
            raise RenderOptionError(f"{flag} must be a finite angle in deg, got {v}")
    if args.distance is not None and not (math.isfinite(args.distance) and args.distance > 0):
        raise RenderOptionError(f"--distance must be a length > 0 m, got {args.distance}")


def _check_span(args: argparse.Namespace, record: RunRecord) -> None:
    """``--start`` / ``--end`` inside the record's span, before anything is written."""
    from twin.errors import RenderOptionError

    if len(record.t) == 0:
        raise RenderOptionError("the record holds no samples; nothing to render")
    lo, hi = float(record.t[0]), float(record.t[-1])
    t0 = lo if args.start is None else float(args.start)
    t1 = hi if args.end is None else float(args.end)
    if not (lo <= t0 <= hi and t0 <= t1):
        raise RenderOptionError(
            f"start/end ({t0}, {t1}) s must satisfy {lo} <= start <= end, start <= {hi} (the "
            "record's span)"
        )


def _render(args: argparse.Namespace, opts: Any, record: RunRecord, ghost: Any, out: Path) -> int:
    from twin.visual.render import render_run

    ghost_label = f"ghost: {args.ghost.name}" if args.ghost else "ghost run"
    if args.ghost_decoupled:
        ghost = decoupled_run(record, args.ghost_decoupled, args.controller)
        ghost_label = f"decoupled ({args.ghost_decoupled})"
    opts.ghost_label = ghost_label
    opts.run_label = _run_label(record)
    last: dict[str, object] = {}
    res = render_run(
        record,
        out,
        ghost=ghost,
        options=opts,
        progress=not args.quiet,
        on_frame=(lambda k, f: last.__setitem__("frame", f.copy())) if args.still else None,
    )
    if args.still:
        import io

        import imageio.v3 as iio

        from twin.record import atomic_write_bytes

        buf = io.BytesIO()
        iio.imwrite(buf, np.asarray(last["frame"]), extension=".png")
        atomic_write_bytes(args.still, buf.getvalue())
    print(
        f"render: {res.frames} frames ({res.span[0]:.2f}-{res.span[1]:.2f} s of the run at "
        f"x{opts.speed:g}, quality {opts.quality}) -> {res.path}; "
        f"{res.frames / res.wall_s:.1f} frames/s"
    )
    return 0
