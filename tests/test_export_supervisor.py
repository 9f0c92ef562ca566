"""The supervisor exported as C (``controllers.export.supervisor``): its trips equal to the Python
supervisor's.

* Over every fault kind the campaign injects (``experiments.fault_campaign.FAULTS``: the robot's
  and the patient's), the Python supervisor runs in the twin recording what it read and what it
  decided per tick and per instant; the C unit (host SIL) replays the inputs and must give the
  same state, reason, cause, trip instant, drive circuits and command at every call.  The
  reference is the Python supervisor (an independent implementation: numpy over twins).
* Hand-computed trips on scripted signals (no physics), as ``tests/test_supervisor_rules.py``
  states them: the instant a threshold is crossed, from the definitions.
* The twin with the C supervisor in the loop gives the Python run's metrics.
* Defined behaviour: NaN / inf / out-of-range inputs trip with the input reason and fault bits.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

import experiments.assemble as assemble
from controllers.export import ExportError
from controllers.export.sil_supervisor import (
    CSupervisor,
    RecordingSupervisor,
    SupervisorLibrary,
    now_us,
    replay,
)
from controllers.export.supervisor import REASON_INPUT, export_supervisor
from experiments.fault_campaign import FAULTS, PATIENT_FAULTS, with_patient
from experiments.running import run_spec
from experiments.spec import RunSpec
from twin.config import TwinConfig
from twin.supervisor import CHECKS, SAFE, STOPPING, YIELDING, Supervisor, SupervisorConfig

pytestmark = pytest.mark.skipif(
    shutil.which("gcc") is None, reason="needs gcc (apt-get install gcc)"
)

TWIN = {"payload": {"mass": 1.5}}
#: the runs' control period (the default: the article's assumed Ts)
TS_RUN = RunSpec(controller="pdc").Ts
#: the fault's instant and the run's length (s): the trip, a category-1 stop and a patient's
#: yield (1 s) all inside
T_FAULT, DURATION = 0.5, 1.8


def _run(
    kind: str,
    supervisor: dict[str, Any],
    monkeypatch: Any,
    *,
    cls: Any = None,
    start: float = T_FAULT,
    duration: float = DURATION,
    event: dict[str, Any] | None = None,
    **kw: Any,
) -> tuple[Any, Any]:
    """One run of ``kind`` with the supervisor replaced by ``cls`` (default the recording);
    ``event``: settings of the fault event over its defaults (:data:`FAULTS`)."""
    made: list[Supervisor] = []
    orig = assemble.fault_stages

    def stages(*a: Any, **k: Any) -> list[Any]:
        out = []
        for s in orig(*a, **k):
            if type(s) is Supervisor:
                args = dict(
                    calibration=s.cal, sensor=s.sensor, heartbeat=s.heartbeat_fn, seeds=s.seeds
                )
                s = (cls or RecordingSupervisor)(s.config, **args, **kw)
                made.append(s)
            out.append(s)
        return out

    monkeypatch.setattr(assemble, "fault_stages", stages)
    twin = with_patient(TWIN, "relaxed") if kind in PATIENT_FAULTS else TWIN
    spec = RunSpec(
        controller="pdc",
        duration=duration,
        twin=twin,
        supervisor=supervisor,
        faults=[{"kind": kind, "start": start, **FAULTS[kind], **(event or {})}],
        seed=7,
        score_start=0.0,
    )
    res = run_spec(spec)
    monkeypatch.undo()
    return res, made[0]


@pytest.fixture(scope="module")
def exports(tmp_path_factory: pytest.TempPathFactory) -> dict[str, SupervisorLibrary]:
    """The C unit for each settings variant the test runs (host SIL libraries)."""
    out = {}
    for name, cfg in VARIANTS.items():
        d = tmp_path_factory.mktemp(f"sv_{name}")
        export_supervisor(SupervisorConfig.from_dict(cfg), d, Ts=TS_RUN, measure=False)
        out[name] = SupervisorLibrary(d)
    return out


#: The one-channel supervisor (the controller's encoder, pwm_runaway over persist).
ONE_CHANNEL: dict[str, Any] = {"own_encoder_counts": 0.0, "runaway_persist": None}
#: settings variants: one channel with category 0 (open), category 1, the cause-aware reaction;
#: the defaults (its own encoder, pwm_runaway on one instant, cause-aware) and category 1 on them
VARIANTS: dict[str, dict[str, Any]] = {
    "category0": {**ONE_CHANNEL, "reaction": "category"},
    "category1": {**ONE_CHANNEL, "reaction": "category", "stop_category": 1},
    "cause": {**ONE_CHANNEL, "reaction": "cause"},
    # the defaults: its own encoder (a 14-bit joint-side one): every check reads it,
    # encoder_disagreement on; pwm_runaway on one instant; cause-aware
    "own": {},
    "own_category1": {"reaction": "category", "stop_category": 1},
}
#: (fault kind, variant): every kind the campaign injects under its default settings; the
#: stops that decelerate (category 1) and the cause-aware reactions on the kinds that reach them
CASES = [(k, "category0") for k in FAULTS if k not in PATIENT_FAULTS] + [
    ("overrun", "category1"),
    ("encoder_sign", "category1"),
    ("driver_stuck", "cause"),
    ("overrun", "cause"),
    *[(k, "cause") for k in PATIENT_FAULTS],
    # with its own encoder: the controller's encoder faults (caught by the disagreement), a
    # driver fault and a patient's event read on it, a category-1 stop braking on it
    *[(k, "own") for k in ("encoder_frozen", "encoder_jump", "encoder_noise", "encoder_sign")],
    ("driver_stuck", "own"),
    ("patient_spasm", "own"),
    ("overrun", "own_category1"),
    ("encoder_sign", "own_category1"),
]


def _compare(events: list[Any], outs: list[dict[str, Any]]) -> tuple[int, list[str]]:
    """The number of instants compared and the differences (empty: equal)."""
    diffs: list[str] = []
    n = 0
    for ev, o in zip(events, outs, strict=True):
        if ev.kind == "tick":
            if not np.allclose(ev.outputs["u"], o["u"], rtol=1e-4, atol=1e-3):
                diffs.append(f"tick t={ev.t:.4f}: u {ev.outputs['u']} vs C {o['u']}")
            continue
        n += 1
        p = ev.outputs
        for key in ("state", "reason", "cause", "override", "drive_changed"):
            if int(p[key]) != int(o[key]):
                diffs.append(f"t={ev.t:.4f}: {key} {int(p[key])} vs C {int(o[key])}")
        if p["state"] == SAFE and int(o["drive"]) != p["drive"]:
            diffs.append(f"t={ev.t:.4f}: drive {p['drive']} vs C {o['drive']}")
        if p["reason"] and now_us(p["trip_t"]) != o["trip_us"]:
            diffs.append(f"t={ev.t:.4f}: trip {p['trip_t']} s vs C {o['trip_us']} us")
        if not np.allclose(p["u"], o["u"], rtol=1e-4, atol=1e-3):
            diffs.append(f"t={ev.t:.4f}: u {p['u']} vs C {o['u']}")
    return n, diffs


@pytest.mark.parametrize(("kind", "variant"), CASES)
def test_c_supervisor_replays_python_trips(
    kind: str, variant: str, exports: dict[str, SupervisorLibrary], monkeypatch: Any
) -> None:
    _, sup = _run(kind, VARIANTS[variant], monkeypatch)
    assert isinstance(sup, RecordingSupervisor)
    n, diffs = _compare(sup.events, replay(sup.events, exports[variant]))
    assert n >= DURATION / sup.config.period - 1
    assert not diffs, f"{kind} ({variant}): {diffs[:5]}"


@pytest.mark.parametrize(
    ("target", "variant", "kind"),
    [
        ("atmega2560", "category0", "driver_stuck"),
        ("cortex-m4f", "category0", "driver_stuck"),
        ("atmega2560", "own", "encoder_frozen"),  # its own encoder in the frame
    ],
)
def test_pil_supervisor_replays_the_sil(
    target: str, variant: str, kind: str, tmp_path: Path, monkeypatch: Any
) -> None:
    """The firmware on the emulated target gives the host library's outputs call for call
    (bit for bit: the same float32 code) on a recorded fault run, with cycles per instant."""
    from controllers.export.pil_supervisor import PILSupervisor
    from controllers.export.targets import TARGETS, install_hint, require

    try:
        require(target, pil=True)
    except ExportError:
        pytest.skip(f"needs the {target} toolchain: {install_hint(TARGETS[target])}")
    d = tmp_path / target
    cfg = SupervisorConfig.from_dict(VARIANTS[variant])
    export_supervisor(cfg, d, Ts=TS_RUN, measure=False, target=target)
    _, sup = _run(kind, VARIANTS[variant], monkeypatch)
    sil = replay(sup.events, SupervisorLibrary(d))
    pil = PILSupervisor(d)
    try:
        got = replay(sup.events, pil)
        stats = pil.statistics()
    finally:
        pil.close()
    for a, b in zip(sil, got, strict=True):
        assert np.array_equal(a["u"], b["u"])
        assert all(a[k] == b[k] for k in a if k != "u")
    assert stats["instants"] == sum(e.kind == "instant" for e in sup.events)
    assert 0 < stats["cycles_median"] <= stats["cycles_max"]
    assert _compare(sup.events, got)[1] == []  # and the Python supervisor's


def test_the_cases_reach_every_reaction(
    exports: dict[str, SupervisorLibrary], monkeypatch: Any
) -> None:
    """The replayed cases are not all quiet: the patient's spasm yields while it lasts (0.5 s),
    then stops yield_time after the trip (held still by the yield's spring, the stop completes at
    once), a category-1 stop decelerates (so the equality covers every
    branch).  (The campaign's 40 N pull stays within every limit: no trip, replayed as such.)
    The spasm starts 0.1 s later than the other cases: at Ts = 0.025 s a spasm at 0.5 s trips
    emf_plausibility first (a sensor cause: shorted stop, no yield); 0.6 s yields."""
    _, sup = _run(
        "patient_spasm",
        VARIANTS["cause"],
        monkeypatch,
        start=T_FAULT + 0.1,
        duration=DURATION + 0.6,
        event={"duration": 0.5},
    )
    states = {e.outputs["state"] for e in sup.events if e.kind == "instant"}
    # the yield's spring holds the hand still, so the controlled stop after yield_time finds
    # every joint below stop_speed and completes at its first instant (STOPPING not seen)
    assert {YIELDING, SAFE} <= states
    _, sup = _run("overrun", VARIANTS["category1"], monkeypatch)
    states = {e.outputs["state"] for e in sup.events if e.kind == "instant"}
    assert STOPPING in states and SAFE in states
    last = [e for e in sup.events if e.kind == "instant"][-1].outputs
    assert CHECKS[last["reason"] - 1] == "watchdog"


def _close(a: Any, b: Any) -> bool:
    """Equal, floats to 1e-6 relative: the unit's own commands (the brake, the hold) are
    float32, the Python supervisor's float64; a command it only passes or cuts is the same."""
    if isinstance(b, dict):
        return isinstance(a, dict) and a.keys() == b.keys() and all(_close(a[k], b[k]) for k in b)
    if isinstance(b, (list, tuple)):
        return isinstance(a, (list, tuple)) and len(a) == len(b) and all(map(_close, a, b))
    if isinstance(b, float) and isinstance(a, float):
        return a == b or math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-9)
    return bool(a == b)


@pytest.mark.parametrize(
    ("kind", "variant"), [("driver_stuck", "category0"), ("patient_spasm", "cause")]
)
def test_twin_with_c_supervisor_gives_python_metrics(
    kind: str, variant: str, tmp_path: Path, monkeypatch: Any
) -> None:
    """Closed loop: the twin with the C unit deciding gives the Python run's metrics (every
    key but the timing), its supervisor channels and its PWM and angles."""
    d = tmp_path / "sv"
    cfg = SupervisorConfig.from_dict(VARIANTS[variant])
    export_supervisor(cfg, d, Ts=TS_RUN, measure=False)
    py, _ = _run(kind, VARIANTS[variant], monkeypatch, cls=Supervisor)
    c, _ = _run(kind, VARIANTS[variant], monkeypatch, cls=CSupervisor, directory=d)
    assert len(py.metrics) > 10
    skip = {"timing", "wall_s", "version", "supervisor_margins"}
    diff = {k for k in py.metrics if k not in skip and not _close(c.metrics.get(k), py.metrics[k])}
    assert not diff, {k: (py.metrics[k], c.metrics.get(k)) for k in diff}
    assert py.metrics["supervisor"]["tripped"], py.metrics["supervisor"]
    for name in ("supervisor_state", "supervisor_reason", "supervisor_cause", "supervisor_trip_t"):
        assert np.array_equal(c.record[name], py.record[name], equal_nan=True), name
    for name in ("pwm", "q"):
        assert np.allclose(c.record[name], py.record[name], rtol=1e-5, atol=1e-6), name


# ------------------------------------------------------------------ scripted, by hand
NJ = 2
CAL = TwinConfig()
RES = 2 * math.pi / CAL.encoder.counts_per_rev


def _lib(tmp_path: Path, **settings: Any) -> SupervisorLibrary:
    # the hand-worked numbers are at Ts = 20 ms and a 5-ms period, whatever the defaults
    export_supervisor(
        SupervisorConfig.from_dict(
            {"period": 0.005, **ONE_CHANNEL, "reaction": "category", **settings}
        ),
        tmp_path,
        Ts=0.02,
        measure=False,
    )
    return SupervisorLibrary(tmp_path)


def _quiet(**over: Any) -> dict[str, Any]:
    """An instant's inputs of a robot standing still at a pose inside the workspace."""
    q = np.array([0.8, 0.6])
    base = {
        "enc": np.rint(q / RES).astype(np.int32),
        "current": np.zeros(NJ),
        "bus": np.full(NJ, 24.0),
        "q_ref": q,
        "q_cmd": q,
        "force": None,
    }
    return base | over


def test_overcurrent_trips_at_the_first_instant_above(tmp_path: Path) -> None:
    """current_max = 10.4 A: 10.3 A holds (I2t budget 30 A^2 s: (10.3^2 - 16) * 0.005 a
    period, 0.45 A^2 s, not reached in 5 instants; the runaway and back-EMF checks out of reach),
    10.5 A trips at that instant, reason 6 (``current``), category 0 (the windings opened, the
    command 0)."""
    lib = _lib(tmp_path, runaway_margin=1e3, emf_tol=1e3)
    lib.init(0)
    t = 0
    for _ in range(5):
        lib.command(t, True, np.zeros(NJ))
        out = lib.instant(t, **_quiet(current=np.array([10.3, 0.0])))
        assert out["reason"] == 0
        t += 5000
    lib.command(t, True, np.array([100.0, 0.0]))
    out = lib.instant(t, **_quiet(current=np.array([10.5, 0.0])))
    assert (out["state"], out["reason"], out["drive"], out["trip_us"]) == (SAFE, 6, 1, t)
    assert out["drive_changed"] == 1
    assert np.array_equal(lib.command(t + 20000, True, np.array([50.0, 50.0])), np.zeros(NJ))


def test_watchdog_trips_after_the_timeout(tmp_path: Path) -> None:
    """watchdog_timeout = 0.05 s: the last beat at 0 s; instants every 5 ms; 50 ms since the
    beat holds (``>`` the timeout), 55 ms trips (reason 1)."""
    lib = _lib(tmp_path, heartbeat_missed_max=100.0)
    lib.init(0)
    lib.command(0, True, np.zeros(NJ))
    for t in range(0, 55000, 5000):
        assert lib.instant(t, **_quiet())["reason"] == 0, t
    out = lib.instant(55000, **_quiet())
    assert (out["reason"], out["trip_us"]) == (1, 55000)


def test_i2t_integral_trips_when_the_budget_is_spent(tmp_path: Path) -> None:
    """i2t: x' = i^2 - 4^2 with i = 8 A: 48 A^2 per s, 0.24 A^2 s a 5-ms instant; the budget
    30 A^2 s is exceeded at the 126th instant (125 x 0.24 = 30.0, not above; 126 x 0.24 =
    30.24).  The counts move (no frozen encoder), the command drives the current (no runaway:
    a full-scale command)."""
    lib = _lib(tmp_path, emf_tol=1e3, runaway_margin=1e3)
    lib.init(0)
    q0 = np.rint(np.array([0.8, 0.6]) / RES).astype(np.int32)
    for n in range(1, 127):
        t = (n - 1) * 5000
        lib.command(t, True, np.array([255.0, 0.0]))
        enc = q0 + np.array([n % 2, 0], dtype=np.int32)
        out = lib.instant(t, **_quiet(enc=enc, current=np.array([8.0, 0.0])))
        if n < 126:
            assert out["reason"] == 0, n
    assert CHECKS[out["reason"] - 1] == "i2t"


def test_wrapped_timer_and_counts_are_defined(tmp_path: Path) -> None:
    """The microsecond timer wraps at 2^32: a beat 10 ms before the wrap, an instant 10 ms
    after it is 20 ms later (no watchdog trip); encoder counts differenced modulo 2^32."""
    lib = _lib(tmp_path)
    start = 2**32 - 10000
    lib.init(start)
    lib.command(start, True, np.zeros(NJ))
    assert lib.instant(start, **_quiet())["reason"] == 0
    out = lib.instant(10000, **_quiet())
    assert out["reason"] == 0 and out["fault"] == 0


@pytest.mark.parametrize(
    ("field", "value", "bit"),
    [
        ("current", [math.nan, 0.0], 2),
        ("current", [math.inf, 0.0], 2),
        ("bus", [24.0, -math.inf], 4),
        ("q_ref", [math.nan, 0.6], 8),
        ("force", [1e9, 0.0], 16),
        ("enc", [2**24, 0], 1),
    ],
)
def test_bad_input_trips_with_a_fault_bit(
    tmp_path: Path, field: str, value: list[float], bit: int
) -> None:
    lib = _lib(tmp_path)
    lib.init(0)
    lib.command(0, True, np.zeros(NJ))
    val: Any = np.array(value, dtype=np.int64 if field == "enc" else float)
    out = lib.instant(0, **_quiet(**{field: val}))
    assert (out["state"], out["reason"], out["fault"]) == (SAFE, REASON_INPUT, bit)
    assert np.array_equal(out["u"], np.zeros(NJ))


def test_nan_command_is_not_let_through(tmp_path: Path) -> None:
    lib = _lib(tmp_path)
    lib.init(0)
    assert np.array_equal(lib.command(0, True, np.array([math.nan, 10.0])), [0.0, 10.0])
    out = lib.instant(0, **_quiet())
    assert (out["reason"], out["fault"]) == (REASON_INPUT, 32)


def test_a_controller_export_is_not_a_supervisor(tmp_path: Path) -> None:
    from experiments.exporting import export_controller

    export_controller("pid", tmp_path, Ts=TS_RUN, measure=False)
    with pytest.raises(ExportError, match="not a supervisor export"):
        SupervisorLibrary(tmp_path)


def test_edited_supervisor_source_is_refused(tmp_path: Path) -> None:
    export_supervisor(SupervisorConfig(), tmp_path, Ts=TS_RUN, measure=False)
    src = tmp_path / "rehab_supervisor.c"
    src.write_text(src.read_text().replace("10.3999996f", "20.0f"))
    with pytest.raises(ExportError, match="differ from the ones exported"):
        SupervisorLibrary(tmp_path)


# ------------------------------------------------------------------ bad input
def _snapshot(folder: Path) -> dict[str, bytes]:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--supervisor", '{"bogus": 1}'], "unknown key(s) ['bogus']; valid keys: ['period'"),
        (["--supervisor", '{"current_max": "high"}'], "supervisor.current_max must be a finite"),
        (["--supervisor", '{"period": 0.007}'], "supervisor.period = 0.007 s must be Ts / m"),
        (["--supervisor", "{oops"], "--supervisor must be JSON"),
        (["--supervisor", "--target", "z80"], "unknown target 'z80'; valid: host, atmega2560"),
        (["--supervisor", "--fixed-point"], "--fixed-point applies to a controller's export"),
    ],
)
def test_export_supervisor_bad_input_is_one_line_exit_2_nothing_written(
    extra: list[str], match: str, tmp_path: Path, capsys: Any
) -> None:
    from experiments.cli import main

    (tmp_path / "afile.txt").write_text("a user's file\n")
    before = _snapshot(tmp_path)
    capsys.readouterr()
    assert main(["export", *extra, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("rehabtwin export: error: ") and match in err, err
    assert _snapshot(tmp_path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile.txt"]


def test_export_supervisor_cli_writes_the_unit(tmp_path: Path) -> None:
    from experiments.cli import main

    out = tmp_path / "sv"
    assert main(["export", "--supervisor", '{"reaction": "cause"}', "--out", str(out)]) == 0
    names = {p.name for p in out.iterdir() if not p.name.startswith(".")}
    assert names == {"rehab_supervisor.h", "rehab_supervisor.c", "README.md", "manifest.json"}
    lib = SupervisorLibrary(out)
    assert lib.manifest["supervisor"]["reaction"] == "cause"
    assert "#define REACTION_CAUSE 1" in (out / "rehab_supervisor.c").read_text()


@pytest.mark.parametrize("flag", ["--sil", "--pil"])
def test_ellipse_names_a_supervisor_export_given_as_a_controller(
    flag: str, tmp_path: Path, capsys: Any
) -> None:
    """``ellipse --pil SUPERVISOR_DIR``: one line that says what the folder is, exit 2, nothing."""
    from experiments.cli import main

    sv = tmp_path / "sv"
    assert main(["export", "--supervisor", "--out", str(sv)]) == 0
    capsys.readouterr()
    assert main(["ellipse", flag, str(sv), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "holds the supervisor's export" in err and "--controller NAME" in err, err
    assert not (tmp_path / "run").exists()


def _target_export(tmp_path: Path, target: str) -> Path:
    from controllers.export.targets import TARGETS, install_hint, require

    try:
        require(target, pil=True)
    except ExportError:
        pytest.skip(f"needs the {target} toolchain: {install_hint(TARGETS[target])}")
    d = tmp_path / target
    export_supervisor(SupervisorConfig(), d, Ts=TS_RUN, measure=False, target=target)
    return d


def test_pil_refuses_a_host_export_a_controller_and_edited_firmware(tmp_path: Path) -> None:
    from controllers.export.pil_supervisor import PILSupervisor

    host = tmp_path / "host"
    export_supervisor(SupervisorConfig(), host, Ts=TS_RUN, measure=False)
    with pytest.raises(ExportError, match="exported for the host, with no firmware"):
        PILSupervisor(host)
    d = _target_export(tmp_path, "atmega2560")
    elf = d / "firmware.elf"
    data = bytearray(elf.read_bytes())
    data[-1] ^= 0xFF
    elf.write_bytes(bytes(data))
    with pytest.raises(ExportError, match=r"firmware\.elf in .* differs from the one exported"):
        PILSupervisor(d)


def test_pil_refuses_a_supervisor_relabelled_for_another_target(tmp_path: Path) -> None:
    """An AVR export whose manifest says cortex-m4f: its ELF is not an ARM one."""
    import json

    from controllers.export.pil_supervisor import PILSupervisor

    d = _target_export(tmp_path, "atmega2560")
    m = json.loads((d / "manifest.json").read_text())
    m["target"] = "cortex-m4f"
    (d / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ExportError, match=r"holds no firmware\.elf built for it"):
        PILSupervisor(d)


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_sanitizers_find_nothing_on_random_and_adversarial_instants(
    variant: str, tmp_path: Path
) -> None:
    """UBSan + ASan (float-cast-overflow included) over 20 000 instants: any float bit pattern,
    NaN / inf / FLT_MAX, counts at INT32_MIN / MAX, a wrapping timer, NaN commands; the harness
    checks the API's promises (fault bits equal to its own check of the inputs, a fault stops,
    a latched stop stays, safe means u = 0 and the drive's circuits changed, overrides within
    full scale).  The harness caught a removed current check (tried)."""
    from controllers.export.check import sanitizer_run

    export_supervisor(
        SupervisorConfig.from_dict(VARIANTS[variant]), tmp_path, Ts=TS_RUN, measure=False
    )
    out = sanitizer_run(tmp_path, ticks=20000, seed=3)
    assert out["instants"] == 20000
    assert out["fault"] > 100 and out["trips"] > 100 and out["safe"] < 15000


def test_the_own_encoder_cases_trip_on_the_disagreement(
    exports: dict[str, SupervisorLibrary], monkeypatch: Any
) -> None:
    """The replayed own-encoder cases exercise the unit's second channel: a frozen and a
    sign-flipped controller encoder trip ``encoder_disagreement`` (reason 13, the twin's code),
    the C unit with it at the same instant (the replay's equality, above)."""
    for kind in ("encoder_frozen", "encoder_sign"):
        _, sup = _run(kind, VARIANTS["own"], monkeypatch)
        last = [e for e in sup.events if e.kind == "instant"][-1]
        c = replay(sup.events, exports["own"])[-1]
        assert CHECKS[last.outputs["reason"] - 1] == "encoder_disagreement", kind
        assert c["reason"] == CHECKS.index("encoder_disagreement") + 1
        assert last.inputs["y_own"] is not None


def test_disagreement_trips_after_persist_instants_of_a_gap_above(tmp_path: Path) -> None:
    """encoder_disagreement_max = 0.01 rad, persist = 15 ms (3 instants of 5 ms): the
    controller's encoder 0.0099 rad off its own holds for ever; 0.0101 rad trips at the third
    instant of the gap (reason 13, category 0: the windings opened).  The gap is formed in
    counts: 4096 counts per rev on the controller's encoder (1.534 mrad per count), 16384 on
    its own (0.3835 mrad); the angles compared are count x rad per count."""
    lib = _lib(tmp_path, own_encoder_counts=16384.0, persist=0.015)
    res_own = 2 * math.pi / 16384.0
    q = np.array([0.8, 0.6])
    enc = np.rint(q / RES).astype(np.int32)
    q_ctrl = enc * RES

    def own_for(gap: float) -> NDArray[np.int32]:
        # the own encoder's count whose angle is q_ctrl - gap on q1 (the nearest count)
        own = np.rint(q_ctrl / res_own).astype(np.int32)
        own[0] = np.int32(np.rint((q_ctrl[0] - gap) / res_own))
        return own

    small, big = own_for(0.0095), own_for(0.0104)
    g_small = abs(q_ctrl[0] - small[0] * res_own)
    g_big = abs(q_ctrl[0] - big[0] * res_own)
    assert g_small < 0.01 < g_big  # the counts' gaps straddle the threshold
    lib.init(0)
    t = 0
    for _ in range(10):
        lib.command(t, True, np.zeros(NJ))
        assert lib.instant(t, **_quiet(enc=enc, enc_own=small))["reason"] == 0, t
        t += 5000
    for n in range(1, 4):
        lib.command(t, True, np.zeros(NJ))
        out = lib.instant(t, **_quiet(enc=enc, enc_own=big))
        if n < 3:
            assert out["reason"] == 0, n
        t += 5000
    assert CHECKS[out["reason"] - 1] == "encoder_disagreement"
    assert (out["state"], out["trip_us"]) == (SAFE, t - 5000)


def test_an_own_encoder_unit_reads_only_its_own_for_the_checks(tmp_path: Path) -> None:
    """With its own encoder the motion checks read it, not the controller's: a controller's
    encoder that stands still while its own moves 0.2 rad from the reference trips
    following_error (0.1 rad: reason 8) at once, before the disagreement's persistence (it
    trips first in priority order anyway: following_error is check 8, the disagreement 13)."""
    lib = _lib(tmp_path, own_encoder_counts=16384.0)
    res_own = 2 * math.pi / 16384.0
    q = np.array([0.8, 0.6])
    lib.init(0)
    lib.command(0, True, np.zeros(NJ))
    far = np.rint((q + np.array([0.2, 0.0])) / res_own).astype(np.int32)
    out = lib.instant(0, **_quiet(enc_own=far))
    assert CHECKS[out["reason"] - 1] == "following_error"


def test_own_encoder_inputs_must_match_the_unit(tmp_path: Path) -> None:
    """A unit with its own encoder given none, or one without it given one: refused by name."""
    from controllers.export.sil_supervisor import own_counts

    with pytest.raises(ExportError, match="has own encoder"):
        own_counts(None, 16384.0, NJ)
    with pytest.raises(ExportError, match="has no own encoder"):
        own_counts(np.zeros(NJ), 0.0, NJ)
    assert np.array_equal(own_counts(None, 0.0, NJ), np.zeros(NJ, dtype=np.int32))
    assert np.array_equal(
        own_counts(np.array([res := 2 * math.pi / 16384, -2 * res]), 16384, NJ),
        np.array([1, -2], dtype=np.int32),
    )


@pytest.mark.parametrize(("runaway_persist", "n"), [(None, 3), (0.005, 1), (0.01, 2)])
def test_pwm_runaway_trips_after_its_own_persistence(
    runaway_persist: float | None, n: int, tmp_path: Path
) -> None:
    """At rest with no command the runaway bound is runaway_margin (1.5 A): 3 A on q1 trips
    pwm_runaway (reason 4) at the n-th instant, n = runaway_persist / 5 ms (None: persist,
    15 ms, 3 instants); the back-EMF check is out of reach (emf_tol 1e3)."""
    lib = _lib(tmp_path, runaway_persist=runaway_persist, emf_tol=1e3)
    lib.init(0)
    for k in range(1, 6):
        lib.command((k - 1) * 5000, True, np.zeros(NJ))
        out = lib.instant((k - 1) * 5000, **_quiet(current=np.array([3.0, 0.0])))
        if k < n:
            assert out["reason"] == 0, k
        else:
            assert (CHECKS[out["reason"] - 1], out["trip_us"]) == ("pwm_runaway", (n - 1) * 5000)
            break


def test_a_recording_records_every_instant_of_a_fault_free_run() -> None:
    """A fault-free run's ticks are fused (twin.fused) unless a stage says otherwise: the
    recording supervisor keeps its instants Python's, so it records all of them (5 a tick)."""
    from experiments.running import build_parts, build_stages
    from twin.loop import ClosedLoop

    spec = RunSpec(controller="pdc", duration=0.5, twin=TWIN, supervisor={}, seed=7)
    plant, ctrl, ref = build_parts(spec)
    stages = [
        RecordingSupervisor.like(s) if type(s) is Supervisor else s for s in build_stages(spec)
    ]
    loop = ClosedLoop(plant, ctrl, ref, Ts=spec.Ts, duration=spec.duration, stages=stages)
    loop.reset()
    while not loop.done:
        loop.step()
    rec = next(s for s in stages if isinstance(s, RecordingSupervisor))
    n_ticks = round(spec.duration / spec.Ts)
    n_instants = sum(1 for e in rec.events if e.kind == "instant")
    assert n_instants == n_ticks * round(spec.Ts / 0.005)
