"""Cross-compiled targets and processor in the loop (issue 28 items 1, 2).

Independent expectations: a loop of exactly 300 AVR cycles (ldi, 100 x dec, 99 taken + 1
untaken brne) measured by the simavr harness at the firmware's markers (+1: the second marker's
``out``); QEMU's SysTick at the board's 25 MHz under ``-icount shift=6`` (64 ns per instruction)
gives 64 / 40 counts per instruction, 0.625 instruction per count; and the Python controller
the twin runs, fed the same measurement every tick (lockstep: duty within 1 count).  The PIL
runs are short (0.5 s of the lap, 20 ticks at the assumed Ts).
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from controllers.export import ExportError
from controllers.export.targets import TARGETS, install_hint
from experiments.exporting import export_controller
from experiments.running import build_parts, build_stages
from twin.constants import ARTICLE_TS_ASSUMED_S

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


def _have(name: str, pil: bool = True) -> bool:
    from controllers.export.targets import _present

    t = TARGETS[name]
    return all(_present(x) for x in (t.cc, t.size, t.objdump, *(t.emulator if pil else ())))


def _needs(name: str):
    return pytest.mark.skipif(
        not _have(name), reason=f"needs the {name} toolchain: {install_hint(TARGETS[name])}"
    )


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("targets")
    out = {}
    for target in TARGETS:
        if _have(target):
            for name in ("pdc", "pid"):
                out[(target, name)] = export_controller(
                    name, root / f"{target}_{name}", target=target, measure=False
                )
    return out


@pytest.mark.parametrize("target", list(TARGETS))
def test_target_build_reports_code_const_stack_and_links_only_libm(built, target, tmp_path):
    if not _have(target):
        pytest.skip(f"needs the {target} toolchain: {install_hint(TARGETS[target])}")
    import subprocess

    res = built[(target, "pdc")]
    m = json.loads(res.manifest.read_text())
    tm = m["target_measurement"]
    assert m["target"] == target and tm["target"] == target
    assert tm["object"]["text"] > 1000 and tm["object"]["rodata"] > 500  # the PDC's tables
    assert tm["object"]["data"] == 0 and tm["object"]["bss"] == 0  # no static state
    # the stack of step: at least its own frame plus the deepest callee's
    frames = tm["stack_frames"]
    assert tm["stack_step_bytes"] >= frames[f"{res.prefix}_step"] + max(
        v for k, v in frames.items() if k != f"{res.prefix}_step"
    )
    assert tm["firmware"]["flash_bytes"] > tm["object"]["text"]
    t = TARGETS[target]
    obj = tmp_path / "x.o"
    subprocess.run([t.cc, *t.cflags, "-c", str(res.source), "-o", str(obj)], check=True)
    undefined = subprocess.run(
        [t.objdump.replace("objdump", "nm"), "-u", str(obj)], capture_output=True, text=True
    ).stdout.split()
    names = {u for u in undefined if u != "U"}
    soft = {
        n
        for n in names
        if n.startswith("__") and n.endswith(("sf3", "sf2", "si", "sisf", "sfsi", "sf"))
    }
    # libgcc's soft-float, libm's expf (avr-libc: exp, its double is float) and, on the AVR,
    # __do_copy_data: avr-gcc copies .rodata (the tables) into SRAM at reset
    allowed = {"expf", "fabsf", "exp", "fabs", "__do_copy_data", "memset", "memcpy"}
    assert names - soft <= allowed, names - soft
    assert (target == "atmega2560") == bool(soft)  # soft-float on the AVR only


def test_unknown_target_and_missing_toolchain_are_refused_before_writing(
    tmp_path, monkeypatch, capsys
):
    from experiments.cli import main

    assert (
        main(["export", "--controller", "pid", "--target", "z80", "--out", str(tmp_path / "a")])
        == 2
    )
    err = capsys.readouterr().err
    assert "unknown target 'z80'" in err and "atmega2560" in err and len(err.splitlines()) == 1
    import controllers.export.targets as tg

    monkeypatch.setattr(tg.shutil, "which", lambda name: None)
    with pytest.raises(ExportError, match="apt-get install gcc-avr avr-libc simavr"):
        export_controller("pid", tmp_path / "b", target="atmega2560", measure=False)
    assert (
        main(
            [
                "export",
                "--controller",
                "pid",
                "--target",
                "cortex-m4f",
                "--out",
                str(tmp_path / "c"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "apt-get install gcc-arm-none-eabi" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    assert not (tmp_path / "c").exists()


@_needs("atmega2560")
def test_simavr_counts_a_300_cycle_loop_exactly(built):
    from controllers.export.pil import PILController

    pil = PILController(built[("atmega2560", "pid")].directory)
    try:
        assert pil.probe("loop300") == 301.0  # 300 + the second marker's out
        assert 1500 < pil.probe("expf") < 4000  # avr-libc's expf (issue: about 2 470)
    finally:
        pil.close()


@_needs("cortex-m4f")
def test_qemu_systick_calibration_is_the_icount_closed_form(built):
    from controllers.export.pil import QEMU_SHIFT, PILController

    pil = PILController(built[("cortex-m4f", "pid")].directory)
    try:
        pil.probe("expf")
        assert pil.insn_per_count == pytest.approx((1 / 25e6) / (2**QEMU_SHIFT * 1e-9), rel=1e-4)
    finally:
        pil.close()


@pytest.mark.parametrize("target", list(TARGETS))
def test_pil_lockstep_duty_within_one_count(built, target):
    """The emulated firmware drives the coupled twin; on every tick the Python controller is fed
    the same measurement: duty within 1 count; cycles recorded on every tick."""
    if not _have(target):
        pytest.skip(f"needs the {target} toolchain: {install_hint(TARGETS[target])}")
    from controllers.export.pil import PILController
    from experiments.spec import RunSpec
    from twin.loop import ClosedLoop

    spec = RunSpec(controller="pdc", duration=0.5)
    plant, py, ref = build_parts(spec)
    pil = PILController(
        built[(target, "pdc")].directory, reference=ref, Ts=spec.Ts, joint_names=plant.joint_names
    )
    dd = []

    class Shadow:
        def reset(self):
            pil.reset()
            py.reset()

        def compute(self, t, y, r):
            out = pil.compute(t, y, r)
            dd.append(np.max(np.abs(out - np.rint(np.clip(py.compute(t, y, r), -255, 255)))))
            return out

    loop = ClosedLoop(
        plant, Shadow(), ref, Ts=spec.Ts, duration=spec.duration, stages=build_stages(spec)
    )
    loop.reset()
    while not loop.done:
        loop.step()
    st = pil.statistics()
    pil.close()
    assert len(dd) == round(0.5 / ARTICLE_TS_ASSUMED_S) and max(dd) <= 1
    assert (
        st["ticks"] == round(0.5 / ARTICLE_TS_ASSUMED_S)
        and st["cycles_max"] >= st["cycles_median"] > 1000
    )
    assert st["fault_ticks"] == 0 and st["stack_high_water_bytes"] > 100


@_needs("cortex-m4f")
def test_cli_ellipse_pil_writes_cycle_statistics_and_refuses_edited_folders(built, tmp_path):
    from experiments.cli import main

    d = tmp_path / "m4f"
    shutil.copytree(built[("cortex-m4f", "pid")].directory, d)
    assert (
        main(["ellipse", "--pil", str(d), "--duration", "0.3", "--out", str(tmp_path / "R")]) == 0
    )
    m = json.loads((tmp_path / "R" / "metrics.json").read_text())["metrics"]["pil"]
    assert m["target"] == "cortex-m4f" and m["ticks"] == round(0.3 / ARTICLE_TS_ASSUMED_S)
    assert m["cycles_median"] > 100
    assert 0 < m["share_of_Ts_max"] < 1 and m["fits"]
    (d / "pil_main.c").write_text((d / "pil_main.c").read_text() + "\n")
    assert main(["ellipse", "--pil", str(d), "--out", str(tmp_path / "R2")]) == 2
    assert not (tmp_path / "R2").exists()
    host = export_controller("pid", tmp_path / "host", measure=False)
    assert main(["ellipse", "--pil", str(host.directory), "--out", str(tmp_path / "R3")]) == 2
    assert not (tmp_path / "R3").exists()


@_needs("cortex-m4f")
@_needs("atmega2560")
def test_pil_delay_sets_the_measured_worst_tick_or_refuses_a_tick_beyond_ts(
    built, tmp_path, capsys
):
    from experiments.cli import main

    d = built[("cortex-m4f", "pid")].directory
    assert (
        main(
            [
                "ellipse",
                "--pil",
                str(d),
                "--pil-delay",
                "--duration",
                "0.2",
                "--out",
                str(tmp_path / "R"),
            ]
        )
        == 0
    )
    cfg = json.loads((tmp_path / "R" / "config.json").read_text())
    timing = cfg.get("spec", cfg)["twin"]["timing"]
    m = json.loads((tmp_path / "R" / "metrics.json").read_text())["metrics"]["pil"]
    # the delay is the measuring pass's worst tick; the run itself measures the same firmware
    assert timing["jitter"] == 0.0 and 0 < timing["delay"] < 0.02
    assert timing["delay"] == pytest.approx(m["time_max_s"], rel=0.05)
    capsys.readouterr()
    avr = built[("atmega2560", "pdc")].directory  # about 65 ms a tick at 16 MHz
    assert (
        main(
            [
                "ellipse",
                "--pil",
                str(avr),
                "--pil-delay",
                "--duration",
                "0.1",
                "--out",
                str(tmp_path / "R2"),
            ]
        )
        == 2
    )
    assert "does not fit" in capsys.readouterr().err and not (tmp_path / "R2").exists()


@_needs("cortex-m4f")
def test_pil_spec_round_trips_and_its_hash_covers_the_firmware(built, tmp_path):
    from experiments.spec import RunSpec, SpecError

    d = tmp_path / "fw"
    shutil.copytree(built[("cortex-m4f", "pid")].directory, d)
    s = RunSpec(controller="pid", pil=str(d))
    assert RunSpec.from_json(s.to_json()) == s and s.hash != RunSpec(controller="pid").hash
    assert "pil" not in RunSpec(controller="pid").to_dict()
    with pytest.raises(SpecError, match="holds the export of controller 'pid'"):
        RunSpec(controller="pdc", pil=str(d))
    with pytest.raises(SpecError, match="sil and pil"):
        RunSpec(controller="pid", pil=str(d), sil=str(d))
    other = built[("atmega2560", "pid")].directory if ("atmega2560", "pid") in built else None
    if other is not None:  # the same controller for another target: another case
        assert RunSpec(controller="pid", pil=str(other)).hash != s.hash


@_needs("cortex-m4f")
def test_sweep_pil_runs_each_case_on_the_emulator(built, tmp_path):
    from experiments.cli import main

    d = str(built[("cortex-m4f", "pid")].directory)
    args = [
        "sweep",
        "--controller",
        "pid",
        "--pil",
        d,
        "--grid",
        "payload.mass=0,1.5",
        "--duration",
        "0.25",
        "--Ts",
        str(ARTICLE_TS_ASSUMED_S),
    ]
    assert main([*args, "--out", str(tmp_path / "S")]) == 0
    rows = [json.loads(x) for x in (tmp_path / "S" / "results.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and all(r["metrics"]["pil"]["ticks"] == 10 for r in rows)
    assert main([*args, "--backend", "batch", "--out", str(tmp_path / "S2")]) == 2
    assert not (tmp_path / "S2").exists()
