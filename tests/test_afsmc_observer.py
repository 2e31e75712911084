"""AFSMC's disturbance observer (``observer_bandwidth``): convergence, rejection, both modes.

The observer is an ESO on the measured force estimating the residual of the fuzzy model,
``d = x'' - f_hat - g_hat u``; the law subtracts it from the equivalent control. ROS-free.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_adrc import rk4_hold

from flap_force_control.controller_specs import groups
from flap_force_control.controllers import (
    AFSMCConfig,
    AFSMCController,
    NominalModel,
    make_controller,
)

NOMINAL = NominalModel(a1=120.0, a2=334.0, d=0.0, g_intake=2.6e5, g_exhaust=1.1e5)
#: A model with f_nom = 0: the fuzzy f_hat is then exactly 0 (no interpolation error).
ZERO_F = NominalModel(a1=0.0, a2=0.0, d=0.0, g_intake=2.6e5, g_exhaust=1.1e5)
#: No valve: no dead band, no limits (the ideal-plant tests).
FREE = {'neutral_voltage': 0.0, 'band': 0.0, 'command_min': -math.inf, 'command_max': math.inf}
FIELDS = ('command', 'command_raw', 'limited', 'error', 'error_rate', 'sliding_variable',
          'f_hat', 'g_hat', 'effort')
#: Adaptation off, so that only the observer can remove a model error.
FIXED = {'r1': 0.0, 'r2': 0.0, 'sigma': 0.0}


def _ideal_loop(ctrl, plant_f, b_true, r, t_end, h=1e-3, x0=(0.0, 0.0), sub=10):
    """Close the loop on ``x'' = plant_f(x, x') + b_true(u) u`` (RK4 sub-steps, ZOH on u).

    The controller gets the exact state (no rate filter, no noise). Returns the arrays of
    time, state, effort, the observer's ``z3`` and the law's ``f_hat`` at each instant.
    """
    x = np.array(x0, dtype=float)
    n = int(round(t_end / h))
    rec = {'t': [], 'x': [], 'u': [], 'z3': [], 'fh': []}
    for k in range(n):
        out = ctrl.update(x[0], x[1], r, 0.0, 0.0, h)
        u = out.command  # no valve: the command is the effort
        rec['fh'].append(out.f_hat)
        rec['t'].append(k * h)
        rec['x'].append(x.copy())
        rec['u'].append(u)
        rec['z3'].append(ctrl.z3)

        x = rk4_hold(plant_f, b_true, x, u, h, sub)
    return {k: np.array(v, dtype=float) for k, v in rec.items()}


def _b(model, ratio=1.0):
    return lambda u: ratio * (model.g_intake if u >= 0 else model.g_exhaust)


# --------------------------------------------------------------------------- observer
@pytest.mark.parametrize('wo', [50.0, 150.0])
@pytest.mark.parametrize('d', [3.0e4, -2.0e4])
def test_observer_converges_to_a_constant_disturbance(wo, d):
    """Known plant ``x'' = d + g u`` (the model's g, f_nom = 0): z3 converges to d.

    Adaptation off, so ``f_hat = 0`` and ``g_hat`` is the plant's: the residual is exactly d.
    After 14 observer time constants (a triple pole: about 1e-4 left of a step) z3 is within
    0.1 % of d and the force at its target.
    """
    cfg = AFSMCConfig(observer_bandwidth=wo, **FIXED)
    ctrl = make_controller('afsmc', cfg, ZERO_F, deadband=FREE)
    rec = _ideal_loop(ctrl, lambda x, v: d, _b(ZERO_F), 40.0, 14.0 / wo + 0.1, x0=(40.0, 0.0))
    late = rec['t'] >= 14.0 / wo
    assert np.max(np.abs(rec['z3'][late] - d)) < 1e-3 * abs(d)
    assert abs(rec['x'][-1, 0] - 40.0) < 1e-3


@pytest.mark.parametrize('g_ratio', [0.6, 1.5])
def test_zero_steady_error_under_a_wrong_g_and_a_disturbance(g_ratio):
    """``x'' = -a1 x - a2 x' + w + g_true u`` with g_true = ratio * the model's, w unknown.

    Without the observer (and without adaptation) the sat layer leaves a steady error of
    about a newton; with it the error goes to zero.
    """
    w = -2.0e4
    plant_f = lambda x, v: NOMINAL.f(x, v) + w  # noqa: E731
    on = make_controller('afsmc', AFSMCConfig(observer_bandwidth=80.0, **FIXED), NOMINAL,
                         deadband=FREE)
    rec = _ideal_loop(on, plant_f, _b(NOMINAL, g_ratio), 30.0, 1.5, x0=(25.0, 0.0))
    assert abs(rec['x'][-1, 0] - 30.0) < 1e-6
    assert np.max(np.abs(rec['x'][-200:, 0] - 30.0)) < 1e-5
    off = make_controller('afsmc', AFSMCConfig(observer_bandwidth=0.0, **FIXED), NOMINAL,
                          deadband=FREE)
    rec0 = _ideal_loop(off, plant_f, _b(NOMINAL, g_ratio), 30.0, 1.5, x0=(25.0, 0.0))
    assert abs(rec0['x'][-1, 0] - 30.0) > 0.1


def test_observer_is_fed_the_applied_effort_and_d_acts_only_inside_the_region():
    """Anti-windup: with the effort clipped, z3 still estimates the true residual.

    ``x'' = -1e4 x - 200 x' + g u`` with f_nom = 0 in the model: the residual is the plant's
    drift. Effort limited to +-0.05 V (holds at most 1.3 N), target 80 N: out of reach. |s| is
    far above ``adapt_limit`` all along, so the estimate does not act (the law reports
    ``f_hat`` 0, the fuzzy model's) although the observer runs (``observer_restart`` inf).
    """
    f = lambda x, v: -1.0e4 * x - 200.0 * v  # noqa: E731
    db = {**FREE, 'command_min': -0.05, 'command_max': 0.05}
    ctrl = make_controller('afsmc', AFSMCConfig(observer_bandwidth=300.0,
                                                observer_restart=math.inf, **FIXED), ZERO_F,
                           deadband=db)
    rec = _ideal_loop(ctrl, f, _b(ZERO_F), 80.0, 0.4)
    sat = rec['t'] > 0.2
    assert np.all(rec['u'][sat] == pytest.approx(0.05))
    f_true = f(rec['x'][:, 0], rec['x'][:, 1])
    assert np.max(np.abs(rec['z3'][sat] - f_true[sat])) < 1e-6 * np.max(np.abs(f_true))
    assert np.all(rec['fh'] == 0.0) and np.min(rec['z3']) < -1e4
    # inside the region (|s| <= adapt_limit) the law subtracts z3: f_hat reports it
    out = ctrl.update(rec['x'][-1, 0], 0.0, rec['x'][-1, 0] + 0.5, 0.0, 0.0, 1e-3)
    assert out.f_hat == ctrl.z3 and out.f_hat < -1e4


def test_observer_restarts_from_the_measurement_deep_in_the_reaching_phase():
    """Default ``observer_restart`` (1: outside the region): the observer holds the measurement.

    The same out-of-reach loop as above (|s| about 6e3 N/s all along): after every update the
    observer is at ``z1 = y``, ``z2 = y'``, ``z3 = 0``, so it enters the region fresh; the first
    update inside runs one observer step from there and the law uses that estimate.
    """
    f = lambda x, v: -1.0e4 * x - 200.0 * v  # noqa: E731
    db = {**FREE, 'command_min': -0.05, 'command_max': 0.05}
    cfg = AFSMCConfig(observer_bandwidth=300.0, **FIXED)
    assert cfg.observer_restart == 1.0
    ctrl = make_controller('afsmc', cfg, ZERO_F, deadband=db)
    rec = _ideal_loop(ctrl, f, _b(ZERO_F), 80.0, 0.4)
    assert np.all(rec['z3'] == 0.0) and np.all(rec['fh'] == 0.0)
    x_last, v_last = rec['x'][-1]
    assert (ctrl.z1, ctrl.z2) == (x_last, v_last)
    out = ctrl.update(x_last, 0.0, x_last + 0.5, 0.0, 0.0, 1e-3)  # inside the region
    assert out.f_hat == ctrl.z3 != 0.0
    assert abs(ctrl.z3) < 0.1 * abs(f(x_last, 0.0))  # one step from 0, not the held residual


@pytest.mark.parametrize('restart, runs', [(2.5, True), (1.0, False), (math.inf, True)])
def test_observer_runs_between_the_region_and_the_restart_threshold(restart, runs):
    """|s| = 400 N/s: outside the region (300 N/s), inside a restart threshold of 2.5 x 300.

    There the observer runs (its estimate is not used); with the threshold at the region's edge
    (the default factor 1) it restarts at every update instead.
    """
    ctrl = make_controller('afsmc', AFSMCConfig(observer_bandwidth=100.0, observer_restart=restart),
                           NOMINAL)
    for _ in range(5):
        out = ctrl.update(50.0, 0.0, 55.0, 0.0, 0.0, 1e-3)  # s = 80 * (50 - 55) = -400 N/s
        assert out.sliding_variable == pytest.approx(-400.0)
    assert (ctrl.z3 != 0.0) == runs
    assert (ctrl.z1 == 50.0 and ctrl.z2 == 0.0) != runs


def test_restart_clears_an_observer_a_nan_sample_poisoned():
    ctrl = make_controller('afsmc', {'observer_bandwidth': 50.0}, NOMINAL)
    ctrl.update(40.0, 0.0, 40.5, 0.0, 0.0, 1e-3)
    ctrl.update(math.nan, 0.0, 40.5, 0.0, 0.0, 1e-3)
    assert math.isnan(ctrl.z3)
    ctrl.update(40.0, 0.0, 60.0, 0.0, 0.0, 1e-3)  # |s| 1600 N/s: far outside the region
    assert (ctrl.z1, ctrl.z2, ctrl.z3) == (40.0, 0.0, 0.0)


@pytest.mark.parametrize('kw, words', [
    ({'observer_restart': 0.5}, 'observer_restart must be >= 1'),
    ({'observer_restart': -1.0}, r'a factor on adapt_limit.*got -1.0'),
    ({'observer_restart': True}, 'observer_restart must be >= 1'),
    ({'observer_restart': math.nan}, 'observer_restart must be >= 1'),
])
def test_validate_refuses_a_restart_inside_the_region(kw, words):
    with pytest.raises(ValueError, match=words):
        AFSMCConfig(**kw)


def test_on_by_default_and_the_composite_gain_inert_without_it():
    """Default: the observer at 50 rad/s, the gated composite law (3.0e-3 s), k 6.0e3, filter 1000.

    ``observer_bandwidth`` 0 is the paper's law; with the observer off the composite gain has
    nothing to act on, so the default's composite gain with ``observer_bandwidth`` 0 gives the
    same commands as the paper's law without it (``composite_gain`` 0), and the default differs
    from both.
    """
    c = AFSMCConfig()
    assert (c.observer_bandwidth, c.composite_gain, c.composite_effort_max, c.k,
            c.command_filter) == (50.0, 3.0e-3, 0.72, 6.0e3, 1000.0)
    a = make_controller('afsmc', {'observer_bandwidth': 0.0, 'composite_gain': 0.0}, NOMINAL)
    b = make_controller('afsmc', {'observer_bandwidth': 0.0}, NOMINAL)
    on = make_controller('afsmc', {}, NOMINAL)
    differ = False
    for k in range(30):
        oa = a.update(30.0 + k, 100.0, 35.0, 10.0, 0.0, 1e-3)
        ob = b.update(30.0 + k, 100.0, 35.0, 10.0, 0.0, 1e-3)
        assert oa == ob
        differ |= on.update(30.0 + k, 100.0, 35.0, 10.0, 0.0, 1e-3) != oa
    assert a.disturbance is None and b.disturbance is None and on.disturbance is not None
    assert differ


def test_start_and_reset():
    ctrl = make_controller('afsmc', {'observer_bandwidth': 100.0}, NOMINAL)
    ctrl.update(40.0, 5.0, 40.5, 0.0, 0.0, 1e-3)
    assert (ctrl.z1, ctrl.z2, ctrl.z3) == (40.0, 5.0, 0.0)
    ctrl.update(40.1, 6.0, 40.5, 0.0, 0.0, 1e-3)  # |s| 26 N/s: inside the adaptation region
    assert ctrl.disturbance != 0.0
    ctrl.reset()
    assert ctrl.z1 is None and ctrl.disturbance is None


# --------------------------------------------------------------------------- the two modes
def _atol(field, values):
    """Absolute tolerance of a field where a difference cancels.

    ``u = (R - f - z3)/g`` may be ~0 [V] (as in test_controllers); ``f_hat + z3`` and ``s``
    relative to the batch's largest value.
    """
    if field in ('command', 'command_raw', 'effort'):
        return 1e-11
    if field in ('f_hat', 'sliding_variable'):
        return 1e-12 * float(np.nanmax(np.abs(values)))
    return 0.0


@pytest.mark.parametrize('composite', [0.0, 3e-4, 3e-3])
@pytest.mark.parametrize('backend', ['numba', 'numpy'])
@pytest.mark.parametrize('seed', range(3))
def test_scalar_paths_equal_batch_path_at_random_states(backend, seed, composite):
    """One batch controller against n scalar ones: every output field, z1-z3 and theta, 1e-12.

    Random states, references and a random observer bandwidth; efforts that get clipped (the
    default valve), a take-over from a random command in the middle, a changed period.
    """
    if backend == 'numba':
        pytest.importorskip('numba')
    rng = np.random.default_rng(seed)
    n = 24
    cfg = AFSMCConfig(observer_bandwidth=float(rng.uniform(20.0, 400.0)),
                      r1=float(rng.uniform(1e3, 5e4)), r2=float(rng.uniform(1e3, 5e4)),
                      composite_gain=composite,
                      composite_effort_max=float(rng.uniform(0.2, 2.0)) if composite else math.inf,
                      adapt_effort_max=float(rng.uniform(0.5, 8.0)) if seed else math.inf)
    batch = make_controller('afsmc', cfg, NOMINAL, batch=n)
    singles = [AFSMCController(cfg, NOMINAL, backend=backend) for _ in range(n)]
    limited = []
    near = np.arange(n) < n // 2
    for k in range(40):
        x = rng.uniform(0.0, 150.0, n)
        dx = np.where(near, rng.normal(0.0, 50.0, n), rng.normal(0.0, 2000.0, n))
        xd = np.where(near, x + rng.normal(0.0, 0.3, n), rng.uniform(0.0, 150.0, n))
        dxd = np.where(near, dx + rng.normal(0.0, 5.0, n), rng.normal(0.0, 200.0, n))
        ddxd = rng.normal(0.0, 500.0, n)
        h = 1e-3 if k < 25 else 2.5e-3
        if k == 20:
            prev = rng.uniform(0.0, 10.0, n)
            batch.transfer(prev)
            for i, c in enumerate(singles):
                c.transfer(float(prev[i]))
        ob = batch.update(x, dx, xd, dxd, ddxd, h)
        limited.append(ob.limited)
        outs = [c.update(float(x[i]), float(dx[i]), float(xd[i]), float(dxd[i]), float(ddxd[i]),
                         h) for i, c in enumerate(singles)]
        for f in FIELDS:
            a = np.asarray(getattr(ob, f), dtype=float)
            b = np.array([getattr(o, f) for o in outs], dtype=float)
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=_atol(f, a), equal_nan=True,
                                       err_msg=f'{f} step {k}')
        for name in ('z1', 'z2', 'z3'):
            a = getattr(batch, name)
            np.testing.assert_allclose(a, [getattr(c, name) for c in singles], rtol=1e-12,
                                       atol=1e-12 * np.max(np.abs(a)), err_msg=f'{name} step {k}')
        for name in ('theta_f', 'theta_g_intake', 'theta_g_exhaust'):
            a = getattr(batch, name)
            np.testing.assert_allclose(a, np.vstack([getattr(c, name) for c in singles]),
                                       rtol=1e-12, atol=1e-12 * np.max(np.abs(a)), err_msg=name)
    assert np.any(limited) and not np.all(limited)
    assert singles[0].backend == backend


# --------------------------------------------------------------------------- take-over
@pytest.mark.parametrize('command_filter', [0.0, 1000.0])
@pytest.mark.parametrize('previous', ['pid', 'adrc', 'afsmc'])
@pytest.mark.parametrize('batch', [None, 4])
@pytest.mark.parametrize('target', [34.9, 60.0])  # |s| 100 N/s (d acts) or 2100 N/s (blend)
def test_take_over_is_bumpless(previous, batch, target, command_filter):
    """First command after transfer() equals the previous controller's last one (1e-9 V).

    Inside the adaptation region through z3, outside it through the blend; either way the next
    commands move on from there without a jump (0.2 V per period, the law's own pace here).
    """
    prev = make_controller(previous, {}, NOMINAL, batch=batch)
    for k in range(50):
        last = prev.update(34.0 + 0.01 * k, 20.0, 34.5, 0.0, 0.0, 1e-3).command
    ctrl = make_controller('afsmc', {'observer_bandwidth': 60.0, 'command_filter': command_filter},
                           NOMINAL, batch=batch)
    for _ in range(20):  # an AFSMC that ran before (its observer restarts on take-over)
        ctrl.update(10.0, 0.0, 60.0, 0.0, 0.0, 1e-3)
    ctrl.transfer(last)
    cmd = [ctrl.update(34.5 + 0.02 * k, 20.0, target, 0.0, 0.0, 1e-3).command for k in range(5)]
    np.testing.assert_allclose(cmd[0], last, atol=1e-9)
    assert np.max(np.abs(np.diff(cmd, axis=0))) < 0.2


# --------------------------------------------------------------------------- command filter
@pytest.mark.parametrize('observer', [0.0, 50.0])
@pytest.mark.parametrize('wf, h', [(300.0, 1e-3), (1000.0, 1e-3), (1000.0, 2.5e-3)])
def test_command_filter_is_a_first_order_lag_from_the_laws_first_effort(observer, wf, h):
    """The first effort is the law's; the next moves by ``1 - exp(-wf h)`` towards the law's.

    Both controllers apply the same first effort, so their observers and rule bases agree at the
    second update and the unfiltered one's effort there is the filtered one's target.
    """
    cfg = {'observer_bandwidth': observer, 'adapt_limit': math.inf, 'dead_zone': 0.0}
    plain = make_controller('afsmc', {**cfg, 'command_filter': 0.0}, NOMINAL)
    filt = make_controller('afsmc', {**cfg, 'command_filter': wf}, NOMINAL)
    u1 = [c.update(40.0, 5.0, 42.0, 0.0, 0.0, h).effort for c in (plain, filt)]
    assert u1[0] == u1[1]
    target = plain.update(40.5, 300.0, 42.0, 0.0, 0.0, h).effort
    u2 = filt.update(40.5, 300.0, 42.0, 0.0, 0.0, h).effort
    assert abs(target - u1[0]) > 0.01  # a move the filter has to slow down
    assert u2 == pytest.approx(u1[0] + (1.0 - math.exp(-wf * h)) * (target - u1[0]), rel=1e-12)


@pytest.mark.parametrize('value', [-1.0, math.nan, math.inf])
def test_command_filter_refuses_a_bandwidth_that_is_not_finite_and_nonnegative(value):
    with pytest.raises(ValueError, match='command_filter'):
        AFSMCConfig(command_filter=value)


# --------------------------------------------------------------------------- composite law
def test_composite_adaptation_moves_the_disturbance_into_the_rule_base():
    """``x'' = d + g u`` with f_nom = 0: with the composite law theta_f learns d, z3 goes to 0.

    Dead zone 0 (the ideal loop's s goes to 0, which would stop the plain law); g adaptation
    off. With the plain law (composite 0) the adaptation stops with s at 0 while z3 still holds
    a third of d (measured: f_hat 13.0e3, z3 7.0e3 N/s^2); the composite law ends with f_hat = d
    to 1e-12 and z3 at 0.
    """
    d = 2.0e4
    base = dict(r1=2.0e4, r2=0.0, sigma=0.0, dead_zone=0.0, observer_bandwidth=60.0)
    fh = {}
    for kc in (0.0, 0.01):
        ctrl = make_controller('afsmc', AFSMCConfig(composite_gain=kc, **base), ZERO_F,
                               deadband=FREE)
        rec = _ideal_loop(ctrl, lambda x, v: d, _b(ZERO_F), 40.0, 3.0, x0=(40.0, 0.0))
        f_hat = float(ctrl.estimates(40.0, 0.0)[0][0])
        fh[kc] = (f_hat, rec['z3'][-1])
        assert abs(rec['x'][-1, 0] - 40.0) < 1e-3
    assert abs(fh[0.01][0] - d) < 0.02 * d and abs(fh[0.01][1]) < 0.02 * d, fh
    assert fh[0.0][1] > 0.2 * d and fh[0.0][0] < 0.8 * d, fh


def test_composite_term_left_out_above_the_effort_limit():
    """``x'' = d + g u`` with d < 0: the held effort is +0.077 V (d / g_intake).

    With ``composite_effort_max`` 0.05 V the composite term acts only in the first
    milliseconds (effort below it) and the run ends as the plain law's (composite 0): measured
    f_hat -13.008e3 against -13.007e3, z3 -6.992e3 against -6.993e3 N/s^2; with 1 V it acts
    throughout and the rule base takes all of d (f_hat -20.000e3, z3 ~1e-9).
    """
    d = -2.0e4
    base = dict(r1=2.0e4, r2=0.0, sigma=0.0, dead_zone=0.0, observer_bandwidth=60.0)
    end = {}
    for name, kw in (('plain', {'composite_gain': 0.0}), ('gated', {'composite_gain': 0.01,
                                               'composite_effort_max': 0.05}),
                     ('open', {'composite_gain': 0.01, 'composite_effort_max': 1.0})):
        ctrl = make_controller('afsmc', AFSMCConfig(**base, **kw), ZERO_F, deadband=FREE)
        rec = _ideal_loop(ctrl, lambda x, v: d, _b(ZERO_F), 40.0, 2.0, x0=(40.0, 0.0))
        assert np.all(rec['u'][-500:] > 0.05)
        end[name] = (float(ctrl.estimates(40.0, 0.0)[0][0]), float(rec['z3'][-1]))
    assert abs(end['open'][0] - d) < 0.02 * abs(d), end
    assert abs(end['gated'][1]) > 0.2 * abs(d), end  # a share of d stays in z3, as plain
    assert abs(end['gated'][0] - end['plain'][0]) < 0.01 * abs(d), end


# --------------------------------------------------------------------------- effort gate
#: A weak nominal valve (g 2e4 N/(s^2 V)): a 3 N error asks for an effort of about 2.5 V.
WEAK = NominalModel(a1=0.0, a2=0.0, d=0.0, g_intake=2.0e4, g_exhaust=1.0e4)


@pytest.mark.parametrize('wo', [0.0, 25.0])
@pytest.mark.parametrize('backend', ['numba', 'numpy'])
def test_no_adaptation_while_the_effort_exceeds_the_gate(wo, backend):
    """``adapt_effort_max``: the rule base does not move while ``|u_applied|`` exceeds it.

    3 N below the reference (``|s|`` 240 N/s, inside the adaptation region) the law asks
    about 2.5 V: with the gate at 1 V (the default) theta stays at theta_0 (no leak, no dead
    zone); with 5 V or inf it moves. 0.1 N below (about 0.08 V) it adapts under every gate.
    """
    if backend == 'numba':
        pytest.importorskip('numba')
    moved = {}
    for gate in (1.0, 5.0, math.inf):
        for name, x in (('far', 37.0), ('near', 39.9)):
            cfg = AFSMCConfig(observer_bandwidth=wo, sigma=0.0, dead_zone=0.0,
                              adapt_effort_max=gate)
            ctrl = AFSMCController(cfg, WEAK, deadband=FREE, backend=backend)
            theta0 = ctrl._theta.copy()
            out = ctrl.update(x, 0.0, 40.0, 0.0, 0.0, 1e-3)
            if name == 'far':
                assert out.effort > 2.0, out
            else:
                assert 0.0 < out.effort < 0.2, out
            moved[gate, name] = float(np.max(np.abs(ctrl._theta - theta0)))
    assert moved[1.0, 'far'] == 0.0, moved
    assert moved[5.0, 'far'] > 0.0 and moved[math.inf, 'far'] > 0.0, moved
    assert all(moved[g, 'near'] > 0.0 for g in (1.0, 5.0, math.inf)), moved
    assert AFSMCConfig().adapt_effort_max == 1.0


# --------------------------------------------------------------------------- configuration
@pytest.mark.parametrize('value, words', [
    (-1.0, 'observer_bandwidth must be >= 0'), (math.nan, 'observer_bandwidth must be finite'),
    (math.inf, 'observer_bandwidth must be finite'), ('fast', 'observer_bandwidth must be a'),
    (True, 'observer_bandwidth must be a'),
])
def test_validate_refuses_bad_bandwidths_with_a_reason(value, words):
    bad = object.__new__(AFSMCConfig)
    bad.__dict__.update({**AFSMCConfig().to_dict(), 'observer_bandwidth': value})
    reason = bad.validate()
    assert reason is not None and words in reason, reason
    with pytest.raises(ValueError, match=words):
        AFSMCConfig(observer_bandwidth=value)


@pytest.mark.parametrize('kw, words', [
    ({'composite_gain': -1e-3, 'observer_bandwidth': 60.0}, 'composite_gain must be >= 0'),
    ({'composite_gain': math.nan, 'observer_bandwidth': 60.0}, 'composite_gain must be finite'),
    ({'composite_effort_max': 0.0}, 'composite_effort_max must be > 0'),
    ({'composite_effort_max': -1.0}, 'composite_effort_max must be > 0'),
    ({'composite_effort_max': math.nan}, 'composite_effort_max must be > 0'),
    ({'composite_effort_max': 'high'}, 'composite_effort_max must be > 0'),
    ({'adapt_effort_max': 0.0}, 'adapt_effort_max must be > 0'),
    ({'adapt_effort_max': -1.0}, 'adapt_effort_max must be > 0'),
    ({'adapt_effort_max': math.nan}, 'adapt_effort_max must be > 0'),
    ({'adapt_effort_max': True}, 'adapt_effort_max must be > 0'),
])
def test_validate_refuses_bad_composite_gains_with_a_reason(kw, words):
    with pytest.raises(ValueError, match=words):
        AFSMCConfig(**kw)


def test_node_parameter_spec():
    (spec,) = [s for s in groups()['afsmc'] if s.name == 'afsmc.observer_bandwidth']
    assert spec.unit == 'rad/s' and spec.default == 50.0
    assert spec.min == 0.0 and spec.max >= 1e3
    assert 'observer' in spec.description and '0: off' in spec.description
    (spec,) = [s for s in groups()['afsmc'] if s.name == 'afsmc.composite_gain']
    assert spec.unit == 's' and spec.default == 3.0e-3 and spec.min == 0.0
    (spec,) = [s for s in groups()['afsmc'] if s.name == 'afsmc.observer_restart']
    assert spec.default == 1.0 and spec.min == 1.0 and spec.allow_inf
    assert 'adapt_limit' in spec.description
    (spec,) = [s for s in groups()['afsmc'] if s.name == 'afsmc.command_filter']
    assert spec.unit == 'rad/s' and spec.default == 1000.0 and spec.min == 0.0
    assert '0: off' in spec.description


# --------------------------------------------------------------------------- long hold
def test_observer_variant_holds_its_parameters_on_a_long_hold_at_the_modbus_pace():
    """40 s at 40 N, 2.6 ms period and delay (tests/test_adaptation_drift.py's hardest case).

    Deterministic (harness, seed 0). Measured with observer_bandwidth 61: g_hat 255e3 after 1 s,
    257e3 at the end, last 10 s 0.175 N (the law without the observer: 0.132 N; with the
    observer and sigma 0 it drifts to 99e3 and 4.9 N).
    """
    from flap_force_control.harness import Experiment, run_controller
    from flap_force_sim.params import PlantParams

    dt = 2.6e-3
    exp = Experiment(name='hold', kind='step', amplitude=40.0, duration=40.0)
    r = run_controller('afsmc', AFSMCConfig(observer_bandwidth=61.0),
                       PlantParams(sensor_rate=1.0 / dt), exp, seed=0, dt=dt, delay=dt)
    g = r.g_hat[:, 0]
    k = int(round(1.0 / dt))
    assert g[-1] > 0.9 * g[k], f'g_hat drifted from {g[k]:.0f} to {g[-1]:.0f}'
    e_last = float(np.abs(r.measured - r.reference)[-10 * k:, 0].mean())
    assert e_last < 0.25, f'mean |e| over the last 10 s {e_last:.3f} N'
