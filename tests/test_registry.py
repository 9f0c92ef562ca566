"""One parametrised test over every registry entry: each controller on each plant it supports."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.cli import CONTROLLER_NAMES, PLANT_NAMES
from experiments.registry import (
    CONTROLLERS,
    JOINTS,
    PLANTS,
    RMSE_TEST_DURATION_S,
    RegistryError,
    make_controller,
    make_plant,
)
from experiments.running import build_parts, run_spec
from experiments.spec import RunSpec
from twin.constants import ARTICLE_TS_ASSUMED_S as TS
from twin.protocols import Controller, Plant


def _cases():
    for name, entry in sorted(CONTROLLERS.items()):
        for plant in sorted(entry.plants):
            joints = JOINTS if PLANTS[plant].single_joint else (None,)
            for joint in joints:
                yield pytest.param(name, plant, joint, id=f"{name}-{plant}-{joint or 'both'}")


@pytest.mark.parametrize(("controller", "plant", "joint"), list(_cases()))
def test_every_controller_on_every_plant_it_supports(controller, plant, joint):
    spec = RunSpec(plant=plant, joint=joint, controller=controller, duration=RMSE_TEST_DURATION_S)
    first, second = run_spec(spec), run_spec(spec)
    assert first.status == "ok", first.reason
    # deterministic: two runs give the same record, bit for bit
    assert set(first.record.channels) == set(second.record.channels)
    for name, arr in first.record.channels.items():
        np.testing.assert_array_equal(arr, second.record[name], err_msg=name)
    # finite
    for name, arr in first.record.channels.items():
        if arr.dtype.kind == "f":
            assert np.all(np.isfinite(arr)), name
    # within the bound documented beside the entry
    bound = CONTROLLERS[controller].rmse_bound_deg[plant]
    rmse = first.metrics["joint_rmse_deg"]
    assert set(rmse) == ({joint} if joint else set(JOINTS))
    assert max(rmse.values()) <= bound, (rmse, bound)


def test_entries_build_protocol_objects_and_batchable_ones_broadcast():
    for name, entry in CONTROLLERS.items():
        assert entry.doc and set(entry.rmse_bound_deg) == set(entry.plants)
        ctrl = make_controller(name, Ts=TS, joint_names=JOINTS)
        assert isinstance(ctrl, Controller)
        if entry.batchable:  # compute() over a leading twin axis = per-twin compute()
            y = np.array([[0.1, 0.9], [0.2, 0.8], [0.0, 1.0]])
            r = np.array([0.15, 0.85])
            batched = [make_controller(name, Ts=TS, joint_names=JOINTS) for _ in range(2)]
            u = batched[0].compute(0.0, y, np.broadcast_to(r, y.shape))
            u2 = batched[0].compute(0.02, y * 1.01, np.broadcast_to(r, y.shape))
            for i in range(3):
                single = make_controller(name, Ts=TS, joint_names=JOINTS)
                np.testing.assert_allclose(single.compute(0.0, y[i], r), u[i])
                np.testing.assert_allclose(single.compute(0.02, y[i] * 1.01, r), u2[i])
    for name in PLANTS:
        joint = "q12" if PLANTS[name].single_joint else None
        plant = make_plant(name, joint=joint)
        assert isinstance(plant, Plant)
        assert plant.joint_names == ((joint,) if joint else JOINTS)


def test_cli_names_match_the_registries():
    assert tuple(sorted(CONTROLLERS)) == CONTROLLER_NAMES
    from experiments.cli import CONTROLLER_TABLE

    lines = CONTROLLER_TABLE.splitlines()
    described = {x.split()[0] for x in lines if x.startswith("  ") and x[2] != " "}
    assert described == set(CONTROLLERS)  # --help describes every name, and only those
    assert tuple(sorted(PLANTS)) == PLANT_NAMES


def test_unknown_names_and_parameters_are_refused():
    with pytest.raises(RegistryError, match="valid controllers"):
        make_controller("nope", Ts=TS, joint_names=JOINTS)
    with pytest.raises(RegistryError, match="valid plants"):
        make_plant("nope")
    with pytest.raises(RegistryError, match="valid"):
        make_controller("pid", Ts=TS, joint_names=JOINTS, gain=3.0)
    with pytest.raises(RegistryError, match="joint must be one of"):
        make_plant("bench", joint="q2")


def test_pdc_gains_are_the_article_printed_blocks():
    """q1: the first printed block of §4.2, q12: the second (magnitudes, 3 decimals)."""
    from experiments.registry import article_gains
    from identification.reconstruction import load_printed

    blocks = load_printed()["gain_blocks"]
    K = article_gains(("q1", "q12"))
    np.testing.assert_allclose(np.abs(K[0]).ravel(), np.ravel(blocks["sec42_first"]), rtol=2e-3)
    np.testing.assert_allclose(np.abs(K[1]).ravel(), np.ravel(blocks["sec42_second"]), rtol=2e-3)
    # the default reading (controllers.article_readings.BEST_READING) puts Table 6's block on
    # q12 too (`_q6`): both joints carry the first printed block
    ctrl = make_controller("pdc-article", Ts=TS, joint_names=JOINTS)
    for j in (0, 1):
        np.testing.assert_allclose(
            np.abs(ctrl.K[j]).ravel(), np.ravel(blocks["sec42_first"]), rtol=2e-3
        )


def test_one_name_one_controller():
    """pid = the strong tuned PID, pdc = the tuned tracking PDC, pdc-article = the article's law."""
    from controllers.pid import PID, load_tuned_pid
    from controllers.tracking_pdc import TUNED_PDC_RULES_FILE, TrackingPDC, load_tuned_pdc

    pid = make_controller("pid", Ts=TS, joint_names=JOINTS)
    assert type(pid) is PID
    shipped = load_tuned_pid()["params"]
    np.testing.assert_array_equal(pid.kp, shipped["kp"])
    np.testing.assert_array_equal(pid.kv, shipped["kv"])
    pdc = make_controller("pdc", Ts=TS, joint_names=JOINTS)
    assert type(pdc) is TrackingPDC and pdc.integral
    params = load_tuned_pdc()["params"]
    assert pdc.ff_state == params["ff_state"]
    np.testing.assert_array_equal(pdc.ff_scale, params["ff_scale"])
    rules = make_controller("pdc-rules", Ts=TS, joint_names=JOINTS)
    assert type(rules) is TrackingPDC and rules.ff_state == "inverse"
    poles = np.asarray(load_tuned_pdc(default_file=TUNED_PDC_RULES_FILE)["params"]["poles"])
    assert poles.shape == (2, 8, 3)  # its own poles per rule and joint
    assert not np.allclose(rules.K, rules.K[:, :1])  # so its rules' gains differ
    from controllers.article_readings import BEST_READING, ReadingPDC

    art = make_controller("pdc-article", Ts=TS, joint_names=JOINTS)
    assert type(art) is ReadingPDC and art.reading.name == BEST_READING
    assert all(e.batchable for e in CONTROLLERS.values())


@pytest.mark.parametrize("name", ["pid", "pdc", "pdc-rules"])
def test_tuned_controllers_refuse_another_period_clearly(name):
    with pytest.raises(RegistryError, match=rf"{TS:g} s.*rehabtwin tune coupled") as info:
        make_controller(name, Ts=0.05, joint_names=JOINTS)
    assert f"controller {name!r}" in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(RegistryError, match="tuned"):
        build_parts(RunSpec(controller=name, Ts=0.05, duration=1.0))
