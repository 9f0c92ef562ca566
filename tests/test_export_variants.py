"""Cheaper PDC variants for a slow target (issue 28 item 3): a table-driven expf and a reduced
TS inverse.  Independent expectations: the variants run as the Python law within 1 duty count in
lockstep (the table's relative error is 2e-5; the inverse converges in fewer steps from the same
bracket), the sanitizer harness stays silent, and bad settings are refused."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from controllers.export import ExportError
from controllers.export.check import sanitizer_run
from experiments.exporting import export_controller
from experiments.running import build_parts, build_stages

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


@pytest.mark.parametrize(
    "opts",
    [{"expf": "table"}, {"expf": "table", "inverse": {"n_bisect": 0, "n_newton": 3}}],
    ids=["expf-table", "table-reduced-inverse"],
)
def test_variant_lockstep_and_sanitizers(opts, tmp_path):
    from controllers.export.sil import SILController
    from experiments.spec import RunSpec
    from twin.loop import ClosedLoop

    res = export_controller("pdc", tmp_path / "v", measure=False, **opts)
    src = res.source.read_text()
    assert "expf(" not in src.replace("exp_neg(", "")  # no libm expf left
    m = json.loads(res.manifest.read_text())
    assert m["expf"] == "table"
    assert m["parameters"]["inverse_reduced"] == ("inverse" in opts)
    assert "Not the twin's law" in res.readme.read_text()
    spec = RunSpec(controller="pdc", duration=0.6)
    plant, py, ref = build_parts(spec)
    sil = SILController(res.directory, reference=ref, Ts=spec.Ts)
    dd = []

    class Shadow:
        def reset(self):
            sil.reset()
            py.reset()

        def compute(self, t, y, r):
            out = sil.compute(t, y, r)
            dd.append(np.max(np.abs(out - np.rint(py.compute(t, y, r)))))
            return out

    loop = ClosedLoop(
        plant, Shadow(), ref, Ts=spec.Ts, duration=spec.duration, stages=build_stages(spec)
    )
    loop.reset()
    while not loop.done:
        loop.step()
    assert max(dd) <= 1
    assert sanitizer_run(res.directory, ticks=1500, seed=5)["numeric"] == 0


def test_bad_variant_settings_are_refused(tmp_path):
    with pytest.raises(ExportError, match="valid keys"):
        export_controller("pdc", tmp_path / "a", measure=False, inverse={"n_steps": 3})
    with pytest.raises(ExportError, match="n_grid must be >= 2"):
        export_controller("pdc", tmp_path / "b", measure=False, inverse={"n_grid": 1})
    with pytest.raises(ExportError, match="TrackingPDC"):
        export_controller("pid", tmp_path / "c", measure=False, inverse={"n_bisect": 2})
    with pytest.raises(ExportError, match="'libm' or 'table'"):
        export_controller("pid", tmp_path / "d", measure=False, expf="fast")
    assert not any(tmp_path.iterdir())
