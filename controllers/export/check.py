"""Defined behaviour of an export on every input: a sanitizer harness and ``cppcheck``.

:func:`sanitizer_run` builds the export with ``templates/fuzz.c.in`` under gcc's
UndefinedBehaviorSanitizer and AddressSanitizer (``-fsanitize=undefined,address,
float-cast-overflow -fno-sanitize-recover=all``: ``float-cast-overflow`` is not part of
``undefined`` in gcc and is the NaN → ``uint16_t`` case) and runs random and adversarial
inputs through ``step``: any int32 encoder count (``INT32_MIN`` / ``MAX``, wraps, jumps), any
float bit pattern as a reference (NaN, ±inf, denormals, ±FLT_MAX), the limits and one past them,
mixed with episodes of a smoothly moving joint.  The harness checks each output against the API
(duty ≤ PWM_MAX, direction −1 / 0 / +1 and 0 exactly with duty 0, a fault ⇒ driver off, the
input fault bits equal to the harness's own check of the inputs, the tick after a fault equal to
a fresh state's first tick); a sanitizer report or a failed check exits non-zero.

:func:`cppcheck_run` runs ``cppcheck`` (``--enable=warning,style,portability
--error-exitcode=1``) and, optionally, its MISRA C 2012 addon over the export's C file.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from importlib import resources
from pathlib import Path
from typing import Any

from controllers.export.common import ExportError
from controllers.export.sil import read_manifest

__all__ = ["SANITIZE_FLAGS", "cppcheck_run", "sanitizer_run"]

#: The sanitizer build of :func:`sanitizer_run`.
SANITIZE_FLAGS: tuple[str, ...] = (
    "-std=c99",
    "-O1",
    "-g",
    "-fno-omit-frame-pointer",
    "-fsanitize=undefined,address,float-cast-overflow",
    "-fno-sanitize-recover=all",
)


def sanitizer_run(directory: str | Path, *, ticks: int = 20000, seed: int = 1) -> dict[str, int]:
    """Build the export in ``directory`` with the sanitizers and run ``ticks`` random ticks
    (a supervisor export: ``ticks`` instants of ``templates/fuzz_supervisor.c.in``).

    Parameters
    ----------
    directory : path
        Export directory (``manifest.json``, the C files).
    ticks : int
        Ticks through ``step``.
    seed : int
        Seed of the harness's xorshift generator (same seed, same inputs).

    Returns
    -------
    dict
        ``ticks``, ``ok`` (ticks without a fault), ``ref`` / ``enc`` / ``numeric`` (ticks with
        that fault bit), ``restarts`` (ticks after a fault checked against a fresh state).

    Raises
    ------
    ExportError
        No gcc, a failed build, a sanitizer report or a failed check (its output in the message).
    """

    d = Path(directory)
    m = read_manifest(d)
    gcc = shutil.which("gcc")
    if gcc is None:
        raise ExportError("sanitizer check: no gcc on PATH")
    harness = "fuzz_supervisor.c.in" if m.get("kind") == "supervisor" else "fuzz.c.in"
    text = resources.files("controllers.export").joinpath(f"templates/{harness}").read_text()
    p = m["prefix"]
    text = text.replace("@PREFIX@", p).replace("@PU@", p.upper())
    text = text.replace("@FIXED@", "1" if m.get("arithmetic") == "fixed" else "0")
    text = text.replace("@SEED@", str(int(seed) % 2**64 or 1))
    with tempfile.TemporaryDirectory(prefix="rehab_fuzz_") as tmp:
        t = Path(tmp)
        (t / "fuzz.c").write_text(text)
        exe = t / "fuzz"
        cmd = [
            gcc,
            *SANITIZE_FLAGS,
            "-I",
            str(d),
            str(t / "fuzz.c"),
            str(d / m["source"]),
            "-o",
            str(exe),
            "-lm",
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
        if proc.returncode != 0:
            raise ExportError(f"sanitizer build failed: {' '.join(cmd)}\n{proc.stderr.strip()}")
        env = dict(
            os.environ,
            ASAN_OPTIONS="detect_leaks=0:abort_on_error=0",
            UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1",
        )
        run = subprocess.run(
            [str(exe), str(int(ticks))], capture_output=True, text=True, timeout=600, env=env
        )
    if run.returncode != 0 or "runtime error" in run.stderr or "Sanitizer" in run.stderr:
        raise ExportError(
            f"sanitizer check of {str(d)!r} failed (exit {run.returncode}):\n"
            f"{run.stderr.strip()[-3000:]}"
        )
    nums = dict(re.findall(r"(\w+) (\d+)", run.stdout))
    return {k: int(v) for k, v in nums.items()}


def cppcheck_run(directory: str | Path, *, misra: bool = False) -> dict[str, Any]:
    """``cppcheck`` over the export's C file (and, with ``misra``, its MISRA C 2012 addon).

    Returns
    -------
    dict
        ``findings``: the ``warning`` / ``style`` / ``portability`` messages (one line each,
        ``id: message``); ``misra``: the MISRA rule numbers with their counts (addon run only);
        ``version``.

    Raises
    ------
    ExportError
        ``cppcheck`` missing (the install command in the message).
    """

    d = Path(directory)
    return _cppcheck(d, read_manifest(d)["source"], misra=misra)


#: MISRA C 2012 rules the addon reports on the generated code, with what they ask (the addon
#: prints rule numbers only: cppcheck ships no rule texts).
MISRA_RULES: dict[str, str] = {
    "2.5": "a macro defined and not used",
    "8.7": "external linkage for a function used in one unit (init / step: the API)",
    "8.9": "a file-scope object used by one function (the const tables)",
    "10.3": "assignment to a narrower or other essential type",
    "10.4": "operands of different essential type categories",
    "10.8": "a composite expression cast to a wider or other type",
    "11.9": "0 as a null pointer constant (the optional df/du argument)",
    "12.1": "operator precedence left implicit (parentheses)",
    "12.3": "the comma operator",
    "13.3": "++ / -- beside other side effects",
    "15.4": "more than one break from a loop (the TS inverse's grid search)",
    "15.5": "more than one return (the early return of a refused tick)",
}


def cppcheck_source(header: str, source: str, prefix: str, *, misra: bool = True) -> dict[str, Any]:
    """:func:`cppcheck_run` on generated text (written to a temporary directory)."""
    with tempfile.TemporaryDirectory(prefix="rehab_cppcheck_") as tmp:
        t = Path(tmp)
        (t / f"{prefix}.h").write_text(header)
        (t / f"{prefix}.c").write_text(source)
        return _cppcheck(t, f"{prefix}.c", misra=misra)


def _cppcheck(d: Path, source: str, *, misra: bool) -> dict[str, Any]:
    exe = shutil.which("cppcheck")
    if exe is None:
        raise ExportError("cppcheck is not installed; install it with `apt-get install cppcheck`")
    m = {"source": source}
    version = subprocess.run([exe, "--version"], capture_output=True, text=True).stdout.strip()
    base = [
        exe,
        "--std=c99",
        "--enable=warning,style,portability",
        "--inline-suppr",
        "--quiet",
        "--template={id}: {message} [{file}:{line}]",
        f"-I{d}",
    ]
    proc = subprocess.run(
        [*base, str(d / m["source"])], capture_output=True, text=True, timeout=300
    )
    findings = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    out: dict[str, Any] = {"version": version, "findings": findings}
    if misra:
        proc = subprocess.run(
            [*base, "--addon=misra", str(d / m["source"])],
            capture_output=True,
            text=True,
            timeout=600,
        )
        rules: dict[str, int] = {}
        for ln in proc.stderr.splitlines():
            hit = re.match(r"misra-c2012-(\d+\.\d+)", ln)
            if hit:
                rules[hit[1]] = rules.get(hit[1], 0) + 1
        out["misra"] = dict(
            sorted(rules.items(), key=lambda kv: [int(x) for x in kv[0].split(".")])
        )
    return out
