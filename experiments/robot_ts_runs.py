"""``rehabtwin identify ts-model``: the article's TS structure identified on the coupled twin.

Excitation (both joints at once, so each joint's record carries the other's coupling): the
shipped ``pid`` tracks a random joint-space path around the article's ellipse — the ellipse's
joint path about its centre, scaled by a slowly varying factor in [0.3, 1.1] and run at a
random, sign-changing rate (pauses included: the friction's low-velocity regime) — while a
random binary dither of ±``DITHER_COUNTS`` counts (held 1–6 ticks) is added to each joint's
command.  The twins are the nominal coupled twin (friction, dead zone 6 counts, the sensing
defaults) at payloads :data:`TRAIN_PAYLOADS` (training) and :data:`CHECK_PAYLOADS` (held out,
other seeds).  The record's measured angle (encoder, deg) and the command the driver is given
(``u_ctrl``, counts) are the identification data: what a real controller has.

Everything is seeded; the same seed gives the same records and the same model.
"""

from __future__ import annotations

import argparse
import json
import time
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controllers.lmi_pdc import ROBOT_TS_FILES
from controllers.pid import tuned_pid
from experiments.assemble import assemble
from experiments.outputs import declare
from experiments.reports import markdown_table
from experiments.spec import RunSpec
from experiments.store import writing
from identification.robot_ts import K_STEP, JointRecord, RobotTSResult, identify_joint
from twin.config import TwinConfig
from twin.constants import ARTICLE_TS_ASSUMED_S
from twin.errors import ConfigError
from twin.record import atomic_write_text
from twin.references import ArrayReference, EllipseReference

__all__ = [
    "CHECK_PAYLOADS",
    "DITHER_COUNTS",
    "JOINT_INDEX",
    "TRAIN_PAYLOADS",
    "excitation_record",
    "run_ts_model",
]

#: Payloads (kg) of the training records.
TRAIN_PAYLOADS: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0)
#: Payloads (kg) of the held-out records (other seeds).
CHECK_PAYLOADS: tuple[float, ...] = (0.5, 2.5)
#: Dither amplitude on the command (PWM counts).
DITHER_COUNTS = 10.0
#: Column of each joint in the coupled twin's records.
JOINT_INDEX = {"q1": 0, "q12": 1}


def _path(duration: float, Ts: float, rng: np.random.Generator) -> tuple[NDArray, NDArray]:
    """Random joint path (rad) around the ellipse's joint path, sampled at Ts / 4."""
    ell = EllipseReference()
    period = 2 * np.pi / ell.omega
    loop = ell.joint(np.linspace(0.0, period, 721))
    centre = loop.mean(axis=0)
    t = np.arange(0.0, duration + Ts, Ts / 4)
    # piecewise-constant random rate (rad/s of the ellipse parameter) and scale, smoothed
    knots = np.arange(0.0, duration + 2.0, 1.5)
    rate = rng.uniform(-2.0, 2.0, knots.size)
    rate[rng.random(knots.size) < 0.2] = 0.0  # pauses
    scale = rng.uniform(0.3, 1.1, knots.size)
    w = np.interp(t, knots, rate)
    s = np.interp(t, knots, scale)
    kern = np.hanning(max(3, int(0.6 / (Ts / 4))))
    kern /= kern.sum()
    w = np.convolve(np.pad(w, kern.size, mode="edge"), kern, mode="same")[kern.size : -kern.size]
    s = np.convolve(np.pad(s, kern.size, mode="edge"), kern, mode="same")[kern.size : -kern.size]
    w[: int(1.0 / (Ts / 4))] *= np.linspace(0.0, 1.0, int(1.0 / (Ts / 4)))  # start at rest
    phi = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))])
    q0 = ell.joint(np.array([0.0]))[0]
    qe = ell.joint(phi / ell.omega)
    q = centre + s[:, None] * (qe - centre)
    q += q0 - q[0]  # the path starts where the twin rests (the ellipse's start)
    return t, q


class _Dithered:
    """The shipped ``pid`` plus a seeded random binary dither on each joint's command."""

    def __init__(self, inner: Any, n_ticks: int, rng: np.random.Generator) -> None:
        self.inner = inner
        hold = rng.integers(1, 7, n_ticks)
        levels = rng.choice((-1.0, 1.0), size=(n_ticks, 2))
        idx = np.repeat(np.arange(n_ticks), hold)[:n_ticks]
        self.dither = DITHER_COUNTS * levels[idx]
        self.k = 0

    def reset(self) -> None:
        self.inner.reset()
        self.k = 0

    def compute(self, t: float, measurement: Any, reference: Any) -> NDArray[np.float64]:
        u = np.asarray(self.inner.compute(t, measurement, reference), dtype=float)
        d = self.dither[min(self.k, self.dither.shape[0] - 1)]
        self.k += 1
        return u + d


def excitation_record(
    payload: float, *, seed: int, duration: float, Ts: float = ARTICLE_TS_ASSUMED_S
) -> Any:
    """One excitation run of the coupled twin at ``payload`` kg (a :class:`twin.record.RunRecord`).

    Raises
    ------
    twin.plant.SimulationError
        If the twin fails (the excitation is then wrong, not the data).
    """
    rng = np.random.default_rng(seed)
    cfg = TwinConfig.from_dict(TwinConfig().to_dict() | {"payload": {"mass": float(payload)}})
    t, q = _path(duration, Ts, rng)
    ref = ArrayReference(t=t, q=q, joint_names=("q1", "q12"))
    n_ticks = round(duration / Ts) + 2
    spec = RunSpec(
        plant="coupled", twin=cfg.to_dict(), controller="pid", Ts=Ts, duration=duration, seed=seed
    )

    def builder(*, plant: Any, reference: Any, told: Any) -> Any:
        return _Dithered(tuned_pid(Ts=Ts, reference=reference, twin_config=told), n_ticks, rng)

    return assemble(spec, controller=builder, reference=ref).run()


def _joint_record(rec: Any, joint: str, name: str) -> JointRecord:
    j = JOINT_INDEX[joint]
    return JointRecord(
        theta=np.degrees(np.asarray(rec["q_meas"])[:, j]),
        u=np.asarray(rec["u_ctrl"])[:, j],
        name=name,
    )


def run_ts_model(
    out: Path | None,
    *,
    joint: str,
    epochs: int = 60,
    duration: float = 20.0,
    seed: int = 0,
    Ts: float = ARTICLE_TS_ASSUMED_S,
    log: Any = print,
) -> RobotTSResult:
    """Excite the coupled twin, identify ``joint``'s TS model, write ``out`` (if given).

    Writes ``ts_model.json`` (the model, the schema of ``article_ts_model.json``),
    ``ts_model_fit.json`` (learning curve, per-record validation), ``ts_model.md`` and
    ``learning_curve.csv``.
    """
    if joint not in JOINT_INDEX:
        raise ConfigError(f"--joint must be one of {sorted(JOINT_INDEX)}, got {joint!r}")
    t0 = time.perf_counter()
    train, check = [], []
    for i, p in enumerate(TRAIN_PAYLOADS):
        rec = excitation_record(p, seed=seed * 100 + i, duration=duration, Ts=Ts)
        train.append(_joint_record(rec, joint, f"train {p:g} kg (seed {seed * 100 + i})"))
    for i, p in enumerate(CHECK_PAYLOADS):
        s = seed * 100 + 50 + i
        rec = excitation_record(p, seed=s, duration=duration, Ts=Ts)
        check.append(_joint_record(rec, joint, f"held-out {p:g} kg (seed {s})"))
    t_exc = time.perf_counter() - t0
    meta = {
        "source": "coupled twin (nominal: friction on, dead zone 6 counts, sensing defaults), "
        "the shipped pid tracking a random path around the ellipse plus a binary dither "
        f"(±{DITHER_COUNTS:g} counts); experiments/robot_ts_runs.py",
        "train_payloads_kg": list(TRAIN_PAYLOADS),
        "check_payloads_kg": list(CHECK_PAYLOADS),
        "duration_s": duration,
        "seed": seed,
    }
    res = identify_joint(train, check, joint=joint, Ts=Ts, epochs=epochs, meta=meta)
    res.model.meta["wall_s"] = {"excitation": t_exc, "total": time.perf_counter() - t0}
    if out is not None:
        write_outputs(Path(out), res)
    log(
        f"ts-model {joint}: check RMSE {res.model.meta['check_rmse_deg']:.4f} deg "
        f"(best epoch {res.model.meta['best_epoch']}, plateau {res.plateau_epoch}) in "
        f"{time.perf_counter() - t0:.1f} s"
    )
    return res


def _fit(v: float | None) -> str:
    """A fit % for a table: "diverged" for a free run that blew up, "< −100" below −100 %."""
    if v is None:
        return "diverged"
    return "< −100" if v < -100.0 else f"{v:.1f}"


def fit_markdown(res: RobotTSResult) -> str:
    """The validation table of one joint's model."""
    rows = [
        [
            v["record"],
            v["samples"],
            f"{v['one_step_rmse_deg']:.4f}",
            _fit(v["free_run_fit_pct"]),
            f"{v[f'k{K_STEP}_fit_pct']:.1f}",
        ]
        for v in res.validation
    ]
    m = res.model.meta
    head = (
        f"TS model of {m['joint']} (8 rules, θ(k), θ(k−1), u(k), 2 Gaussian MFs each), "
        f"Ts = {res.model.Ts} s; training RMSE {m['train_rmse_deg']:.4f} deg, checking RMSE "
        f"{m['check_rmse_deg']:.4f} deg at epoch {m['best_epoch']} of {m['epochs']}; the "
        f"checking curve levels off (< 0.1 % further gain) at epoch {res.plateau_epoch}.\n\n"
    )
    return head + markdown_table(
        [
            "held-out record",
            "samples",
            "one-step RMSE (deg)",
            "free-run fit (%)",
            f"{K_STEP}-step fit (%)",
        ],
        rows,
    )


def write_outputs(out: Path, res: RobotTSResult) -> None:
    """Write the model, its fit and the learning curve into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    res.model.to_json(out / "ts_model.json")
    atomic_write_text(out / "ts_model_fit.json", json.dumps(res.report(), indent=2) + "\n")
    atomic_write_text(out / "ts_model.md", fit_markdown(res) + "\n")
    lines = ["epoch,train_rmse_deg,check_rmse_deg"] + [
        f"{i},{a:.6g},{b:.6g}"
        for i, (a, b) in enumerate(zip(res.train_rmse, res.check_rmse, strict=True))
    ]
    atomic_write_text(out / "learning_curve.csv", "\n".join(lines) + "\n")


# ---------------------------------------------------------------------------- command line
def register_cli(sub: Any) -> None:
    """Add ``identify ts-model`` to the ``identify`` subparsers."""
    p = sub.add_parser(
        "ts-model",
        help="identify the article's TS structure (8 rules) on one joint of the coupled twin",
    )
    p.add_argument("--joint", required=True, choices=sorted(JOINT_INDEX), help="joint to model")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--epochs", type=int, default=300, help="ANFIS epochs (default 300)")
    p.add_argument(
        "--duration", type=float, default=20.0, help="seconds per excitation record (default 20)"
    )
    p.add_argument("--seed", type=int, default=0, help="excitation seed (default 0)")
    p.add_argument(
        "--ship",
        action="store_true",
        help="also write the model as the package data of pdc-lmi "
        "(controllers/data/robot_ts_<joint>.json)",
    )
    p.set_defaults(
        func=_cli,
        outputs=declare(
            "ts_model.json",
            "ts_model_fit.json",
            "ts_model.md",
            "learning_curve.csv",
            command="identify ts-model",
        ),
    )
    assert isinstance(p, argparse.ArgumentParser)


def _cli(args: Any) -> int:
    if args.epochs < 1 or args.epochs > 100_000:
        raise ConfigError(f"--epochs must be in 1..100000, got {args.epochs}")
    if not (args.duration >= 5.0 and args.duration <= 600.0):
        raise ConfigError(f"--duration must be in [5, 600] s, got {args.duration}")
    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {args.seed}")
    with writing(args.outputs(args)):
        res = run_ts_model(
            args.out, joint=args.joint, epochs=args.epochs, duration=args.duration, seed=args.seed
        )
    print(fit_markdown(res))
    if args.ship:
        target = Path(str(resources.files("controllers").joinpath(ROBOT_TS_FILES[args.joint])))
        res.model.to_json(target)
        print(f"shipped {target}")
    print(
        f"written to {args.out}/ (ts_model.json, ts_model_fit.json, ts_model.md, "
        "learning_curve.csv)"
    )
    return 0
