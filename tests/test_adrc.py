"""Linear ADRC (controllers/adrc.py): one written law in both modes, ESO, rejection, take-over."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flap_force_control.controllers import (
    ADRCConfig,
    ADRCController,
    NominalModel,
    config_class,
    make_controller,
)
from flap_force_control.controllers.adrc import eso_gains

NOMINAL = NominalModel(a1=120.0, a2=334.0, d=0.0, g_intake=2.6e5, g_exhaust=1.1e5)
#: No valve: no dead band, no limits (the ideal-plant tests).
FREE = {'neutral_voltage': 0.0, 'band': 0.0, 'command_min': -math.inf, 'command_max': math.inf}
FIELDS = ('command', 'command_raw', 'limited', 'error', 'error_rate', 'sliding_variable',
          'f_hat', 'g_hat', 'effort')


def rk4_hold(plant_f, b_true, x, u, h, sub):
    """Integrate ``x'' = f(x, x') + b(u) u`` over ``h`` [s] with ``u`` held, ``sub`` RK4 steps."""
    def rhs(s):
        return np.array([s[1], plant_f(s[0], s[1]) + b_true(u) * u])
    dt = h / sub
    for _ in range(sub):
        k1 = rhs(x)
        k2 = rhs(x + 0.5 * dt * k1)
        k3 = rhs(x + 0.5 * dt * k2)
        k4 = rhs(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def _ideal_loop(ctrl, plant_f, b_true, r, t_end, h=1e-3, x0=(0.0, 0.0), sub=20):
    """Close the loop on ``x'' = plant_f(x, x') + b_true(u) u`` (RK4 sub-steps, ZOH on u).

    Returns the arrays of time, state and of the controller's ``f_hat`` (z3) and effort.
    """
    x = np.array(x0, dtype=float)
    n = int(round(t_end / h))
    rec = {'t': [], 'x': [], 'z3': [], 'u': [], 'f': []}
    for k in range(n):
        out = ctrl.update(x[0], x[1], r, 0.0, 0.0, h)
        u = out.command  # no valve: the command is the applied effort
        rec['t'].append(k * h)
        rec['x'].append(x.copy())
        rec['z3'].append(out.f_hat)
        rec['u'].append(u)
        rec['f'].append(plant_f(x[0], x[1]) + (b_true(u) - ctrl._b(u)) * u)

        x = rk4_hold(plant_f, b_true, x, u, h, sub)
    return {k: np.array(v) for k, v in rec.items()}


def _with_b(ctrl):
    ctrl._b = lambda u: ctrl._b_in if u >= 0 else ctrl._b_ex
    return ctrl


# --------------------------------------------------------------------------- the two modes
@pytest.mark.parametrize('command_filter', [0.0, 300.0])
@pytest.mark.parametrize('disc', ['zoh', 'euler'])
@pytest.mark.parametrize('transfer_time', [0.0, 0.02])
@pytest.mark.parametrize('seed', range(4))
def test_scalar_path_equals_batch_path_at_random_states(disc, transfer_time, seed,
                                                        command_filter):
    """One batch controller against n scalar ones: every output field and the ESO to 1e-12.

    Random states around the operating range, random references (steps, rates, accelerations),
    efforts that get clipped, a take-over from a random command in the middle.
    """
    rng = np.random.default_rng(seed)
    n = 30
    cfg = ADRCConfig(wc=float(rng.uniform(20, 150)), wo=float(rng.uniform(100, 900)),
                     b0_scale=float(rng.uniform(0.5, 2.0)), discretisation=disc,
                     transfer_time=transfer_time, command_filter=command_filter)
    batch = make_controller('adrc', cfg, NOMINAL, batch=n)
    singles = [make_controller('adrc', cfg, NOMINAL) for _ in range(n)]
    limited = []
    near = np.arange(n) < n // 2  # half the plants near their reference, half far from it
    for k in range(10):
        x = rng.uniform(0.0, 150.0, n)
        dx = np.where(near, rng.normal(0.0, 5.0, n), rng.normal(0.0, 2000.0, n))
        xd = np.where(near, x + rng.normal(0.0, 0.05, n), rng.uniform(0.0, 150.0, n))
        dxd = np.where(near, dx, rng.normal(0.0, 200.0, n))
        ddxd = rng.normal(0.0, 500.0, n)
        if k == 5:
            prev = rng.uniform(0.0, 10.0, n)
            batch.transfer(prev)
            for i, c in enumerate(singles):
                c.transfer(float(prev[i]))
        ob = batch.update(x, dx, xd, dxd, ddxd, 1e-3)
        limited.append(ob.limited)
        outs = [c.update(float(x[i]), float(dx[i]), float(xd[i]), float(dxd[i]), float(ddxd[i]),
                         1e-3) for i, c in enumerate(singles)]
        for f in FIELDS:
            a = np.asarray(getattr(ob, f), dtype=float)
            b = np.array([getattr(o, f) for o in outs], dtype=float)
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=0.0, equal_nan=True,
                                       err_msg=f'{f} step {k}')
        for name in ('z1', 'z2', 'z3'):
            np.testing.assert_allclose(getattr(batch, name),
                                       [getattr(c, name) for c in singles], rtol=1e-12,
                                       err_msg=f'{name} step {k}')
    assert np.any(limited) and not np.all(limited)


def test_scalar_mode_returns_floats_and_batch_arrays():
    s = make_controller('adrc', {}, NOMINAL).update(10.0, 0.0, 20.0, 0.0, 0.0, 1e-3)
    assert all(isinstance(getattr(s, f), (float, bool)) for f in FIELDS)
    assert math.isnan(s.sliding_variable)
    b = make_controller('adrc', {}, NOMINAL, batch=3).update(10.0, 0.0, 20.0, 0.0, 0.0, 1e-3)
    assert all(np.shape(getattr(b, f)) == (3,) for f in FIELDS)


# --------------------------------------------------------------------------- observer
@pytest.mark.parametrize('wo, h', [(300.0, 1e-3), (3000.0, 1e-3), (50.0, 1e-3), (300.0, 2e-4)])
def test_zoh_gains_put_every_error_pole_at_the_image_of_minus_wo(wo, h):
    l1, l2, l3 = eso_gains(wo, h, 'zoh')
    phi = np.array([[1.0, h, h * h / 2.0], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    m = (np.eye(3) - np.outer([l1, l2, l3], [1.0, 0.0, 0.0])) @ phi
    np.testing.assert_allclose(np.poly(m), np.poly([math.exp(-wo * h)] * 3), atol=1e-12)
    # Euler: h times the continuous bandwidth gains 3 wo, 3 wo^2, wo^3
    assert eso_gains(wo, h, 'euler') == pytest.approx((3 * wo * h, 3 * wo ** 2 * h, wo ** 3 * h))


@pytest.mark.parametrize('disc', ['zoh', 'euler'])
def test_eso_converges_on_a_known_second_order_plant(disc):
    """ESO states converge to x, x' and the total disturbance f of a known plant.

    Plant ``x'' = -a1 x - a2 x' + d + b u`` with b = b0 (the nominal), tracking 50 N; the ESO is
    started wrong (z3 from f_nom with d = 0, the plant's d = 3e4): after 0.3 s z1, z2, z3
    match x, x', f to well within their scales.
    """
    a1, a2, d = 120.0, 30.0, 3.0e4
    cfg = ADRCConfig(wc=40.0, wo=400.0, b0_scale=1.0, discretisation=disc)
    ctrl = _with_b(ADRCController(cfg, NOMINAL, deadband=FREE))
    rec = _ideal_loop(ctrl, lambda x, v: -a1 * x - a2 * v + d,
                      lambda u: NOMINAL.g_intake if u >= 0 else NOMINAL.g_exhaust, 50.0, 0.6)
    late = rec['t'] >= 0.3
    f_true = -a1 * rec['x'][:, 0] - a2 * rec['x'][:, 1] + d
    # z3 is the estimate at the control instant: compare with the disturbance there
    assert np.max(np.abs(rec['z3'][late] - f_true[late])) < 1e-3 * np.max(np.abs(f_true))
    assert abs(ctrl.z1 - rec['x'][-1, 0]) < 0.05
    assert np.max(np.abs(rec['x'][late, 0] - 50.0)) < 0.05


@pytest.mark.parametrize('b_ratio', [1.0, 0.6, 1.5])
def test_constant_disturbance_rejected_with_zero_steady_state_error(b_ratio):
    """``x'' = w + b u`` with an unknown constant w and a wrong b: no steady-state error."""
    w = -2.0e4
    cfg = ADRCConfig(wc=40.0, wo=300.0, b0_scale=1.0)  # b0 = the nominal gains
    ctrl = _with_b(ADRCController(cfg, NOMINAL, deadband=FREE))
    rec = _ideal_loop(ctrl, lambda x, v: w,
                      lambda u: b_ratio * (NOMINAL.g_intake if u >= 0 else NOMINAL.g_exhaust),
                      30.0, 1.5)
    assert abs(rec['x'][-1, 0] - 30.0) < 1e-6
    assert np.max(np.abs(rec['x'][-200:, 0] - 30.0)) < 1e-5


def test_applied_effort_feeds_the_observer_under_saturation():
    """Anti-windup: with the effort clipped, z3 keeps estimating the real disturbance.

    Plant ``x'' = -a1 x - a2 x' + b u`` (poles at -100), effort limited to +-0.05 V, which holds
    at most 1.3 N: the 80 N target is out of reach for 0.5 s. z3 converges to the true ``f``
    all the same (the ESO is fed the applied effort), and when the target drops within reach the
    force moves there without the overshoot a wound-up estimate would cause.
    """
    a1, a2 = 1.0e4, 200.0
    db = {**FREE, 'command_min': -0.05, 'command_max': 0.05}
    cfg = ADRCConfig(wc=40.0, wo=300.0, b0_scale=1.0)
    ctrl = _with_b(ADRCController(cfg, NOMINAL, deadband=db))
    b = lambda u: NOMINAL.g_intake if u >= 0 else NOMINAL.g_exhaust  # noqa: E731
    f = lambda x, v: -a1 * x - a2 * v  # noqa: E731
    rec = _ideal_loop(ctrl, f, b, 80.0, 0.5)
    sat = rec['t'] > 0.2
    assert np.all(rec['u'][sat] == pytest.approx(0.05))
    f_true = f(rec['x'][:, 0], rec['x'][:, 1])
    assert np.max(np.abs(rec['z3'][sat] - f_true[sat])) < 1e-6 * np.max(np.abs(f_true))
    x_end = rec['x'][-1]
    rec2 = _ideal_loop(ctrl, f, b, 1.0, 0.5, x0=x_end)
    assert np.max(rec2['x'][:, 0]) <= x_end[0] + 1e-6  # no wind-up overshoot upwards
    assert abs(rec2['x'][-1, 0] - 1.0) < 0.01


# --------------------------------------------------------------------------- command filter
@pytest.mark.parametrize('wf, h', [(100.0, 1e-3), (1000.0, 1e-3), (300.0, 2e-3)])
def test_command_filter_is_a_first_order_lag_from_the_laws_first_effort(wf, h):
    """The first effort is the law's; the next moves by ``1 - exp(-wf h)`` towards the law's.

    Both controllers are fed the same first effort, so their observers agree at the second
    update and the unfiltered one's effort there is the filtered one's target.
    """
    plain = make_controller('adrc', {}, NOMINAL, deadband=FREE)
    filt = make_controller('adrc', {'command_filter': wf}, NOMINAL, deadband=FREE)
    u1 = [c.update(40.0, 5.0, 60.0, 0.0, 0.0, h).effort for c in (plain, filt)]
    assert u1[0] == u1[1]
    target = plain.update(41.0, 400.0, 60.0, 0.0, 0.0, h).effort
    u2 = filt.update(41.0, 400.0, 60.0, 0.0, 0.0, h).effort
    a = 1.0 - math.exp(-wf * h)
    assert abs(target - u1[0]) > 0.1  # a move the filter has to slow down
    assert u2 == pytest.approx(u1[0] + a * (target - u1[0]), rel=1e-12)


def test_command_filter_rejects_a_constant_disturbance_and_cuts_the_noise_on_the_valve():
    """With the filter the loop still removes a constant disturbance, and moves the valve less.

    The disturbance with ``b`` wrong by 0.6x; the valve's movement under sensor noise against
    the same gains without the filter.
    """
    w = -2.0e4
    b = lambda u: 0.6 * (NOMINAL.g_intake if u >= 0 else NOMINAL.g_exhaust)  # noqa: E731
    ctrl = _with_b(ADRCController(ADRCConfig(wc=40.0, wo=300.0, b0_scale=1.0,
                                             command_filter=200.0), NOMINAL,
                                  deadband=FREE))
    rec = _ideal_loop(ctrl, lambda x, v: w, b, 30.0, 1.5)
    assert abs(rec['x'][-1, 0] - 30.0) < 1e-6
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 0.1, 2000)
    tv = {}
    for wf in (0.0, 200.0):
        c = make_controller('adrc', {'wc': 40.0, 'wo': 300.0, 'b0_scale': 1.0,
                                     'command_filter': wf}, NOMINAL,
                            deadband=FREE)
        u = [c.update(30.0 + n, 0.0, 30.0, 0.0, 0.0, 1e-3).effort for n in noise]
        tv[wf] = float(np.sum(np.abs(np.diff(u[1000:]))))
    assert tv[200.0] < 0.7 * tv[0.0], tv


# --------------------------------------------------------------------------- take-over
@pytest.mark.parametrize('command_filter', [0.0, 200.0])
@pytest.mark.parametrize('transfer_time', [0.0, 0.05])
@pytest.mark.parametrize('batch', [None, 4])
def test_take_over_is_bumpless(transfer_time, batch, command_filter):
    """First command after transfer() equals the previous controller's last one (1e-9 V)."""
    prev = make_controller('pid', {}, NOMINAL, batch=batch)
    for _ in range(50):
        last = prev.update(30.0, 100.0, 35.0, 0.0, 0.0, 1e-3).command
    ctrl = make_controller('adrc', {'transfer_time': transfer_time,
                                    'command_filter': command_filter}, NOMINAL, batch=batch)
    for _ in range(20):  # an ADRC that ran before (its ESO is re-initialised on take-over)
        ctrl.update(10.0, 0.0, 60.0, 0.0, 0.0, 1e-3)
    ctrl.transfer(last)
    first = ctrl.update(30.0, 100.0, 35.0, 0.0, 0.0, 1e-3).command
    np.testing.assert_allclose(first, last, atol=1e-9)


def test_reset_starts_the_observer_from_the_measurement_and_the_nominal_model():
    ctrl = make_controller('adrc', {}, NOMINAL)
    ctrl.update(40.0, 5.0, 60.0, 0.0, 0.0, 1e-3)
    assert ctrl.z1 == 40.0 and ctrl.z2 == 5.0
    assert ctrl.z3 == pytest.approx(NOMINAL.f(40.0, 5.0))
    ctrl.reset()
    assert ctrl.z1 is None


# --------------------------------------------------------------------------- configuration
@pytest.mark.parametrize('kw, words', [
    ({'wc': 0.0}, 'wc'), ({'wc': -1.0}, 'wc'), ({'wo': math.nan}, 'wo'), ({'wo': math.inf}, 'wo'),
    ({'b0': -1.0}, 'b0'), ({'b0_scale': 0.0}, 'b0_scale'), ({'transfer_time': -0.1}, 'transfer'),
    ({'discretisation': 'tustin'}, 'discretisation'), ({'wc': 'fast'}, 'wc'),
    ({'command_filter': -1.0}, 'command_filter'), ({'command_filter': math.nan}, 'command_filter'),
])
def test_validate_refuses_with_a_reason(kw, words):
    cfg = ADRCConfig()
    bad = object.__new__(ADRCConfig)
    bad.__dict__.update({**cfg.to_dict(), **kw})
    reason = bad.validate()
    assert reason is not None and words in reason, reason
    with pytest.raises(ValueError, match=words):
        ADRCConfig(**kw)


def test_config_registration_and_model_requirements():
    assert config_class('adrc') is ADRCConfig
    assert ADRCConfig().validate() is None
    with pytest.raises(ValueError, match='nope'):
        ADRCConfig.from_dict({'nope': 1.0})
    with pytest.raises(ValueError, match='NominalModel'):
        make_controller('adrc', {}, None)
    fixed = make_controller('adrc', {'b0': 2.0e5, 'b0_scale': 0.5}, None)
    assert fixed._b_in == fixed._b_ex == 1.0e5
    c = make_controller('adrc', {'wc': 50.0, 'b0_scale': 2.0}, NOMINAL)
    assert c.gains == (2500.0, 100.0)
    assert c._b_in == 2 * NOMINAL.g_intake and c._b_ex == 2 * NOMINAL.g_exhaust


# --------------------------------------------------------------------------- node
@pytest.mark.ros
@pytest.mark.parametrize('start, target', [('pid', 'adrc'), ('adrc', 'afsmc')])
def test_node_switches_to_and_from_adrc_live_and_bumpless(ros_context, start, target):
    """The controller node switches to 'adrc' at run time, the command jumping < 0.3 V."""
    from rclpy.parameter import Parameter
    from test_controller_node import Rig
    rig = Rig(ros_context, {'controller_type': start})
    try:
        rig.force = 30.0
        rig.setpoint(30.0)
        assert rig.spin(lambda: rig.node.last_mode == 'track', 5)
        rig.spin_for(0.3)
        before = rig.node.last_command
        res = rig.node.set_parameters([Parameter('controller_type', value=target)])[0]
        assert res.successful, res.reason
        n = rig.node.loop_count
        assert rig.spin(lambda: rig.node.loop_count > n, 2)
        assert rig.node.law.name == target
        assert abs(rig.node.last_command - before) < 0.3, (before, rig.node.last_command)
        res = rig.node.set_parameters([Parameter('adrc.wc', value=0.0)])[0]
        assert not res.successful and 'wc' in res.reason
    finally:
        rig.close()
