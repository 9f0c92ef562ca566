"""Defined behaviour of the exported C on every input (issue 28 item 4).

Independent expectations: the sanitizers' silence (UBSan + ASan + float-cast-overflow), the
API's own promises checked by the harness (controllers/export/templates/fuzz.c.in), and
hand-worked ticks: a NaN reference gives duty 0, direction 0 and the reference fault bit; the
tick after it is the hand-worked first tick of a fresh controller; a 250 000-count encoder jump
through the fixed-point PID's derivative saturates the command in the direction that opposes the
jump (the derivative term -kd dy/(Tf+Ts) alone: -1000 x 250000 x 2 pi / 36000 = -43 633 counts).
"""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import pytest

from controllers.export import GCC_STRICT, export_object
from controllers.export.check import cppcheck_run, sanitizer_run
from controllers.export.common import ENC_LIMIT, FAULT_BITS
from experiments.exporting import export_controller

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

CASES = (("pdc", False), ("pid", False), ("pid", True), ("pdc-article", False))


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    root = tmp_path_factory.mktemp("defined")
    return {
        (n, fx): export_controller(n, root / f"{n}{'_fx' * fx}", fixed_point=fx, measure=False)
        for n, fx in CASES
    }


@pytest.mark.parametrize("case", CASES, ids=[f"{n}{'-fixed' * fx}" for n, fx in CASES])
def test_sanitizer_harness_over_random_and_adversarial_inputs(exports, case):
    out = sanitizer_run(exports[case].directory, ticks=4000, seed=7)
    assert out["ticks"] == 4000 and out["ok"] > 1000 and out["restarts"] > 50
    assert out["enc"] > 0 and out["numeric"] == 0
    assert (out["ref"] == 0) == case[1]  # an int32 reference (fixed point) is always defined
    assert out["faults"] == out["ticks"] - out["ok"]


def _pid(**gains):
    from controllers.pid import PID

    base = dict(kp=100.0, ki=50.0, kd=3.0, kv=20.0, kc=4.0, deadzone=5.0, coulomb_velocity=0.03)
    return PID(Ts=0.02, n_joints=1, **(base | gains))


def test_extreme_gains_saturate_without_overflow(tmp_path):
    """Gains and inputs where the old int64 products overflowed (kp 1e6 counts/rad against an
    error of 2^32 reference units): the sanitizer harness stays silent."""
    for fx in (True, False):
        res = export_object(
            _pid(kp=1e6, ki=1e5, kd=1e4),
            tmp_path / f"x{fx}",
            name="xg",
            counts_per_rev=36000,
            joint_names=("q1",),
            measure=False,
            fixed_point=fx,
        )
        assert sanitizer_run(res.directory, ticks=3000, seed=3)["ok"] > 500


def _run(res, body: str, tmp_path: Path, ref_t: str = "float") -> list[str]:
    p = res.prefix
    main = tmp_path / "main.c"
    main.write_text(
        f'#include "{p}.h"\n#include <stdio.h>\n#include <math.h>\n'
        f"static {p}_state s;\nstatic {p}_command c;\n"
        f"static void tick(int32_t e, {ref_t} rp, {ref_t} r, {ref_t} rn)\n{{\n"
        f"    const int32_t enc[1] = {{e}};\n    const {ref_t} a[1] = {{rp}}, b[1] = {{r}}, "
        f"n[1] = {{rn}};\n    {p}_step(&s, enc, a, b, n, &c);\n"
        '    printf("%.9g %d %d %d\\n", (double)c.u[0], (int)c.pwm[0], (int)c.dir[0], '
        "(int)c.fault);\n}\n"
        f"int main(void)\n{{\n    {p}_init(&s);\n{body}\n    return 0;\n}}\n"
    )
    exe = tmp_path / "t"
    subprocess.run(
        [
            "gcc",
            *GCC_STRICT,
            "-O2",
            f"-I{res.directory}",
            str(main),
            str(res.source),
            "-o",
            str(exe),
            "-lm",
        ],
        check=True,
        capture_output=True,
    )
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    return out.splitlines()


def test_nan_reference_turns_the_driver_off_and_the_next_tick_restarts(tmp_path):
    res = export_object(
        _pid(), tmp_path / "p", name="pn", counts_per_rev=36000, joint_names=("q1",), measure=False
    )
    lines = _run(
        res,
        "    tick(1000, NAN, 9.0f, 9.2f);\n    tick(1000, 8.8f, INFINITY, 9.2f);\n"
        "    tick(2000000000, 8.8f, 9.0f, 9.2f);\n    tick(1000, 8.8f, 9.0f, 9.2f);",
        tmp_path,
    )
    # the hand-worked first tick (tests/test_export.py::test_hand_worked_pid_tick)
    e = math.radians(9.0 - 10.0)
    rdot = math.radians((9.2 - 8.8) / (2 * 0.02))
    v = 100.0 * e + 20.0 * rdot + 4.0 * math.tanh(rdot / 0.03)
    u = v * (1 - 5 / 255) + 5 * max(-1.0, min(1.0, v))
    ref, enc = FAULT_BITS["reference"], FAULT_BITS["encoder"]
    want = [["0", "0", "0", str(bit)] for bit in (ref, ref, enc)]
    assert [ln.split() for ln in lines[:3]] == want
    last = lines[3].split()
    assert float(last[0]) == pytest.approx(u, abs=1e-4) and last[3] == "0"
    assert int(last[1]) == round(abs(u)) and int(last[2]) == (1 if u > 0 else -1)
    assert 2000000000 > ENC_LIMIT


def test_fixed_point_derivative_saturates_instead_of_wrapping(tmp_path):
    """kp = ki = kv = kc = 0, kd = 30: the derivative alone.  A 250 000-count jump gives a Q16
    derivative of -2.9e9 (beyond int32: the old state wrapped to a positive command)."""
    for fx, rt in ((True, "int32_t"), (False, "float")):
        res = export_object(
            _pid(kp=0.0, ki=0.0, kd=30.0, kv=0.0, kc=0.0, deadzone=0.0),
            tmp_path / f"d{fx}",
            name="dd",
            counts_per_rev=36000,
            joint_names=("q1",),
            measure=False,
            fixed_point=fx,
        )
        r = "0" if fx else "0.0f"
        lines = _run(
            res,
            f"    tick(0, {r}, {r}, {r});\n    tick(250000, {r}, {r}, {r});",
            tmp_path,
            ref_t=rt,
        )
        assert lines[0].split()[1:] == ["0", "0", "0"]
        d = -30.0 / 0.03 * 250000 * 2 * math.pi / 36000
        assert d < -255
        assert lines[1].split() == ["-255", "255", "-1", "0"]


@pytest.mark.skipif(
    shutil.which("cppcheck") is None,
    reason="needs cppcheck: apt-get install cppcheck (or make toolchains)",
)
@pytest.mark.parametrize("case", CASES, ids=[f"{n}{'-fixed' * fx}" for n, fx in CASES])
def test_cppcheck_finds_nothing(exports, case):
    assert cppcheck_run(exports[case].directory)["findings"] == []
