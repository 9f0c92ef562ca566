"""The compiled TS-map inverse, PDC tick and read-outs against the numpy versions they replace
(frozen in tests/pdc_reference.py) and against closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from pdc_reference import ReferencePDC, reference_invert_input

from controllers.tracking_pdc import FF_STATES, tuned_pdc
from controllers.ts_inverse import TSMap, invert_input
from experiments.running import build_parts, build_stages
from identification.ts_model import TSModel
from twin.batch import BatchedPlant
from twin.config import TwinConfig
from twin.constants import ARTICLE_TS_ASSUMED_S as TS
from twin.plant import read_channels
from twin.references import EllipseReference


@pytest.fixture(scope="module")
def tsmap() -> TSMap:
    m = TSModel.article()
    m.Ts = None
    return TSMap(m, n_joints=2)


def _states(n: int, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    th = rng.uniform(-150, 150, (n, 2))
    th1 = th + rng.normal(0, 10, (n, 2))
    y = th + rng.normal(0, 15, (n, 2))
    hint = rng.uniform(-255, 255, (n, 2))
    return th, th1, y, hint


def test_inverse_equals_the_whole_grid_version_on_random_states(tsmap: TSMap) -> None:
    th, th1, y, hint = _states(3000, 0)
    new = invert_input(tsmap, th, th1, y, u_hint=hint)
    old = reference_invert_input(tsmap, th, th1, y, u_hint=hint)
    assert 0.05 < old.invertible.mean() < 0.95  # both branches are exercised
    np.testing.assert_array_equal(new.invertible, old.invertible)
    inv = old.invertible
    # the same root where invertible (the cell nearest the hint), to 1e-9 counts
    np.testing.assert_allclose(new.u[inv], old.u[inv], rtol=0, atol=1e-9)
    np.testing.assert_allclose(new.residual[inv], 0.0, atol=1e-9)
    # fallback: the same closest output (the minimiser itself is ill-conditioned: 1e-3 counts)
    np.testing.assert_allclose(new.residual[~inv], old.residual[~inv], rtol=0, atol=1e-9)
    np.testing.assert_allclose(new.u[~inv], old.u[~inv], rtol=0, atol=1e-3)


def test_inverse_with_the_hint_at_cell_edges_picks_the_same_cell(tsmap: TSMap) -> None:
    """Hints exactly on grid points and midpoints (distance ties between cells)."""
    th, th1, y, _ = _states(400, 1)
    grid = np.linspace(-255, 255, 33)
    pts = np.concatenate([grid, 0.5 * (grid[:-1] + grid[1:])])
    hint = np.resize(pts, th.shape)
    new = invert_input(tsmap, th, th1, y, u_hint=hint)
    old = reference_invert_input(tsmap, th, th1, y, u_hint=hint)
    inv = old.invertible
    np.testing.assert_array_equal(new.invertible, inv)
    np.testing.assert_allclose(new.u[inv], old.u[inv], rtol=0, atol=1e-9)


def _affine_model(b: float) -> TSModel:
    """8 rules with one consequent: f(θ, θ₁, u) = 0.9 θ + 0.05 θ₁ + b u + 0.3 whatever fires."""
    cons = np.tile([0.9, 0.05, b, 0.3], (8, 1))
    return TSModel(
        input_names=("theta_k", "theta_km1", "u_k"),
        centers=np.array([[-50.0, 60.0], [-40.0, 50.0], [-100.0, 120.0]]),
        sigmas=np.array([[40.0, 30.0], [35.0, 45.0], [80.0, 90.0]]),
        consequents=cons,
    )


@pytest.mark.parametrize("b", [0.02, -0.015])
def test_inverse_of_an_affine_map_is_the_closed_form(b: float) -> None:
    tm = TSMap(_affine_model(b))
    rng = np.random.default_rng(2)
    th, th1 = rng.uniform(-100, 100, 500), rng.uniform(-100, 100, 500)
    u_true = rng.uniform(-250, 250, 500)
    y = 0.9 * th + 0.05 * th1 + b * u_true + 0.3
    res = invert_input(tm, th[:, None], th1[:, None], y[:, None], u_hint=0.0)
    assert res.invertible.all()
    np.testing.assert_allclose(res.u[:, 0], (y - 0.9 * th - 0.05 * th1 - 0.3) / b, atol=1e-9)
    # beyond full PWM: the fallback returns the bracket end nearest the target (closed form)
    y_far = 0.9 * th + 0.05 * th1 + b * 300.0 + 0.3
    far = invert_input(tm, th[:, None], th1[:, None], y_far[:, None])
    assert not far.invertible.any()
    np.testing.assert_allclose(far.u[:, 0], 255.0, atol=1e-9)


def _pair(**kw):
    ref = EllipseReference()
    new = tuned_pdc(Ts=TS, reference=ref, **kw)
    old = tuned_pdc(Ts=TS, reference=ref, **kw)
    old.__class__ = ReferencePDC
    old.reset()
    return ref, new, old


@pytest.mark.parametrize("ff_state", FF_STATES)
@pytest.mark.parametrize("blend", ["input", "pdc"])
@pytest.mark.parametrize("nsim", [None, 6])
def test_pdc_tick_equals_the_numpy_tick(ff_state: str, blend: str, nsim: int | None) -> None:
    """Tick by tick from the same state: 1e-8 counts on every tick without a fallback."""
    ref, new, old = _pair(ff_state=ff_state, blend=blend)
    rng = np.random.default_rng(3)
    ticks = 60
    q = ref.joint(np.arange(ticks) * TS)
    shape = (ticks, 2) if nsim is None else (ticks, nsim, 2)
    meas = (q if nsim is None else q[:, None, :]) + rng.normal(0, 0.01, shape)
    strict = 0
    for k in range(ticks):
        fb = new.fallback
        un = new.compute(k * TS, meas[k], q[k])
        uo = old.compute(k * TS, meas[k], q[k])
        assert un.shape == uo.shape == meas[k].shape
        tol = 1e-8 if new.fallback == fb else 1e-2
        strict += new.fallback == fb
        np.testing.assert_allclose(un, uo, rtol=0, atol=tol, err_msg=f"tick {k}")
        # the numpy version continues from the compiled one's state
        s = new._state
        old._th1, old._r1, old._u1, old._z = (x.reshape(un.shape).copy() for x in s)
    assert strict >= ticks // 2
    assert new.ticks == ticks


def test_pdc_batch_with_per_twin_gains_equals_one_controller_per_twin() -> None:
    ref = EllipseReference()
    poles = np.array([[0.5, 0.6, 0.7], [0.4, 0.5, 0.9], [0.3, 0.3, 0.8]])[:, None, :]
    batch = tuned_pdc(Ts=TS, reference=ref, poles=np.broadcast_to(poles, (3, 2, 3)))
    singles = [tuned_pdc(Ts=TS, reference=ref, poles=np.broadcast_to(p, (2, 3))) for p in poles]
    q = ref.joint(np.arange(40) * TS)
    for k in range(40):
        y = q[k] + 0.01 * np.sin(k + np.arange(2))
        ub = batch.compute(k * TS, y, q[k])  # one measurement, three gain sets
        assert ub.shape == (3, 2)
        for i, c in enumerate(singles):
            np.testing.assert_allclose(ub[i], c.compute(k * TS, y, q[k]), rtol=0, atol=1e-12)


def _numpy_channels(p):
    """The numpy formulas over a plant's rows of twins (a single run: one row)."""
    from twin.driver import is_saturated

    sat = np.stack([is_saturated(p._pwm[i], c.driver) for i, c in enumerate(p.configs)])
    return read_channels(
        p.index,
        p._motor,
        pwm=p._pwm,
        saturated=sat,
        qpos=p._qpos,
        qvel=p._qvel,
        act=p._act,
        ctrl=p._ctrl,
        qacc=p._qacc,
        qfrc_actuator=p._qfrc_act,
        qfrc_passive=p._qfrc_pas,
        site_xpos=p._site_xpos.reshape(p.nsim, -1, 3),
    )


def _same(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for k in a:
        assert np.shape(a[k]) == np.shape(b[k]), k
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=k)


@pytest.mark.parametrize(
    "over",
    [{}, {"motor.inductance": 0.0}, {"motor.thermal_resistance": 0.0, "payload.mass": 2.0}],
)
@pytest.mark.parametrize("scene", ["coupled", "bench"])
def test_compiled_readouts_equal_the_numpy_formulas(over: dict, scene: str) -> None:
    cfg = TwinConfig().with_overrides(over)
    p = BatchedPlant.from_scene(scene, cfg)
    q0 = [0.7, 0.5] if scene == "coupled" else [0.3]
    p.reset(q0)
    p.apply(np.resize([120.0, -255.0], p.n_joints))
    p.advance(60)
    a = p.readouts()
    _same(a, _numpy_channels(p))
    b = p.readouts()
    assert a["q"] is not b["q"] and not np.shares_memory(a["q"], b["q"])
    if scene == "coupled":
        configs = [
            cfg.with_overrides({"payload.mass": 0.4 * i, "motor.resistance": 2 + 0.2 * i})
            for i in range(3)
        ]
        bp = BatchedPlant("coupled", configs, nthread=1)
        bp.reset(q0)
        bp.apply(np.array([[255.0, -40.0], [10.0, 0.0], [-300.0, 90.0]]))
        bp.advance(40)
        _same(bp.readouts(), _numpy_channels(bp))


def test_ackermann_without_python_control_equals_control_acker() -> None:
    import control

    from controllers.ackermann import acker_gain, controllability_matrix

    rng = np.random.default_rng(5)
    for n in (2, 3, 4):
        for _ in range(20):
            A = rng.normal(0, 1, (n, n))
            B = rng.normal(0, 1, (n, 1))
            re = rng.uniform(-0.9, 0.9, n)
            poles = re.astype(complex)
            if n >= 2 and rng.random() < 0.5:  # a complex-conjugate pair
                poles[0], poles[1] = 0.5 + 0.3j, 0.5 - 0.3j
            K = acker_gain(A, B, poles)
            pp = poles.real if np.all(poles.imag == 0) else poles
            np.testing.assert_allclose(
                K[0], np.ravel(control.acker(A, B, pp)), rtol=1e-8, atol=1e-8
            )
            np.testing.assert_allclose(controllability_matrix(A, B), control.ctrb(A, B))
            eig = np.sort_complex(np.linalg.eigvals(A - B @ K))
            np.testing.assert_allclose(eig, np.sort_complex(poles), atol=1e-7)


def test_zoh_plant_closed_form_equals_control_c2d() -> None:
    import control

    from controllers.pid import MotorModel, _zoh_plant

    rng = np.random.default_rng(6)
    for _ in range(20):
        k, tau, Ts = rng.uniform(0.5, 50), rng.uniform(0.005, 0.5), rng.uniform(0.001, 0.1)
        num, den = _zoh_plant(MotorModel(k=k, tau=tau), Ts)
        G = control.c2d(control.tf([k], [tau, 1.0, 0.0]), Ts, method="zoh")
        n_ref, d_ref = (np.asarray(x[0][0], dtype=float) for x in control.tfdata(G))
        np.testing.assert_allclose(num / den[0], n_ref / d_ref[0], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(den / den[0], d_ref / d_ref[0], rtol=1e-9, atol=1e-12)


def test_a_run_does_not_import_python_control() -> None:
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from experiments.running import run_spec\n"
        "from experiments.spec import RunSpec\n"
        "for c in ('pdc', 'pid', 'pdc-article'):\n"
        "    run_spec(RunSpec(plant='coupled', controller=c, duration=0.1))\n"
        "print('control' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_plant_build_cache_gives_the_same_model_and_hash_per_config() -> None:
    a = BatchedPlant.from_scene("coupled", TwinConfig().with_overrides({"payload.mass": 1.25}))
    b = BatchedPlant.from_scene("coupled", TwinConfig().with_overrides({"payload.mass": 1.25}))
    c = BatchedPlant.from_scene("coupled", TwinConfig().with_overrides({"payload.mass": 1.5}))
    assert a.model is not b.model and a.model_hash == b.model_hash != c.model_hash
    handle = a.model.body("handle").id
    assert a.model.body_mass[handle] == b.model.body_mass[handle] != c.model.body_mass[handle]
    a.model.body_mass[handle] = 99.0  # a plant's model is its own (the cache holds a copy)
    d = BatchedPlant.from_scene("coupled", TwinConfig().with_overrides({"payload.mass": 1.25}))
    assert d.model.body_mass[handle] == b.model.body_mass[handle]


def test_plant_apply_gives_the_driver_voltage_exactly() -> None:
    from twin.driver import pwm_to_voltage

    for over in ({"driver.deadzone": 6.0}, {"driver.direction_q12": -1}):
        cfg = TwinConfig().with_overrides(over)
        p = BatchedPlant.from_scene("coupled", cfg)
        mount = cfg.driver.direction(p.joint_names)
        rng = np.random.default_rng(7)
        for u in [*rng.uniform(-400, 400, (50, 2)), [0.0, -0.0], [6.0, -6.0], [255.0, -255.0]]:
            p.apply(u)
            want = mount * pwm_to_voltage(np.asarray(u), cfg.driver)
            np.testing.assert_array_equal(p.data.ctrl[p.index.actuators], want)


@pytest.mark.parametrize("controller", ["pdc", "pid"])
def test_advance_reusing_the_readouts_forward_is_bit_identical(controller: str) -> None:
    """advance() after readouts() finishes mj_step's first step from that forward pass: the
    record equals the one of plain mj_step (reuse disabled) bit for bit, stages included."""
    from experiments.spec import RunSpec
    from twin.loop import run_closed_loop

    spec = RunSpec(
        plant="coupled", controller=controller, duration=1.0, twin={"payload": {"mass": 1.0}}
    )
    recs = []
    for reuse in (True, False):
        plant, ctrl, ref = build_parts(spec)
        if not reuse:
            plant._integrate = None
        recs.append(
            run_closed_loop(
                plant,
                ctrl,
                ref,
                duration=spec.duration,
                Ts=spec.Ts,
                stages=build_stages(spec),
                single=True,
            )
        )
    a, b = recs
    assert set(a.channels) == set(b.channels)
    for name in a.channels:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_block_preview_equals_per_tick_sampling() -> None:
    from controllers.preview import BlockPreview

    ref = EllipseReference()
    pv = BlockPreview(ref, 0.02, columns=np.array([1]), block=16)
    for k in [0, 1, 15, 16, 17, 40, 3, 200]:  # within, across and back before a block
        t = k * 0.02
        q0, q1 = pv.around(t)
        want = ref.joint(np.array([t - 0.02, t + 0.02]))[:, [1]]
        np.testing.assert_allclose(np.stack([q0, q1]), want, rtol=0, atol=1e-15)
    q0, q1 = pv.around(0.013)  # off the tick grid: sampled directly
    np.testing.assert_allclose(
        np.stack([q0, q1]), ref.joint(np.array([-0.007, 0.033]))[:, [1]], atol=0
    )
