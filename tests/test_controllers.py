"""Controllers core: PID, SMC (sgn/sat), AFSMC, dead-band compensation, rate filters, transfer."""

import math

import numpy as np
import pytest

from flap_force_control.controllers import (
    CONTROLLER_NAMES,
    AFSMCConfig,
    AFSMCController,
    DeadbandCompensator,
    DeadbandConfig,
    DirtyDerivative,
    NominalModel,
    PIDConfig,
    RateFilterConfig,
    SecondOrderDifferentiator,
    SMCConfig,
    make_controller,
    make_rate_filter,
)

DT = 1e-3
NOMINAL = NominalModel(a1=10.0, a2=300.0, d=50.0, g_intake=2.0e5, g_exhaust=1.0e5)
NO_VALVE = DeadbandConfig(
    neutral_voltage=0.0, band=0.0, command_min=-math.inf, command_max=math.inf
)


# --------------------------------------------------------------------------- configuration
@pytest.mark.parametrize(
    'cls,bad,word',
    [
        (PIDConfig, {'kp': -1.0}, 'kp'),
        (PIDConfig, {'anti_windup': 'clamp'}, 'anti_windup'),
        (PIDConfig, {'effort_min': 1.0, 'effort_max': 0.0}, 'effort_min'),
        (SMCConfig, {'c1': 0.0}, 'c1'),
        (SMCConfig, {'switching': 'tanh'}, 'switching'),
        (AFSMCConfig, {'g_min': 0.0}, 'g_min'),
        (AFSMCConfig, {'centres_1': (0.0, 0.0)}, 'centres_1'),
        (AFSMCConfig, {'widths_2': (1.0, 2.0)}, 'widths_2'),
        (AFSMCConfig, {'law': 'textbook'}, 'law'),
        (NominalModel, {'g_exhaust': -1.0}, 'g_exhaust'),
        (DeadbandConfig, {'neutral_voltage': 11.0}, 'neutral_voltage'),
        (RateFilterConfig, {'cutoff_hz': math.nan}, 'cutoff_hz'),
    ],
)
def test_invalid_configs_give_a_reason(cls, bad, word):
    with pytest.raises(ValueError, match=word):
        cls.from_dict(bad)


@pytest.mark.parametrize(
    'cls', [PIDConfig, SMCConfig, AFSMCConfig, NominalModel, DeadbandConfig, RateFilterConfig]
)
def test_defaults_validate_and_unknown_keys_are_refused_by_name(cls):
    assert cls().validate() is None
    with pytest.raises(ValueError, match='no_such_gain'):
        cls.from_dict({'no_such_gain': 1.0})
    round_trip = cls.from_dict(cls().to_dict())
    assert round_trip == cls()


def test_from_yaml_section(tmp_path):
    p = tmp_path / 'c.yaml'
    p.write_text(
        'pid:\n  kp: 0.5\n  anti_windup: conditional\n'
        'afsmc:\n  centres_1: [0, 1, 2]\n  widths_1: [0.5]\n'
    )
    assert PIDConfig.from_yaml(p, 'pid').kp == 0.5
    assert AFSMCConfig.from_yaml(p, 'afsmc').centres_1 == (0, 1, 2)
    with pytest.raises(ValueError, match='smc'):
        SMCConfig.from_yaml(p, 'smc')


def test_packaged_controller_yaml_loads():
    from pathlib import Path

    import yaml

    path = (
        Path(__file__).resolve().parents[1] / 'src/flap_force_control/config/controller_gains.yaml'
    )
    data = yaml.safe_load(path.read_text())
    for name in CONTROLLER_NAMES:
        make_controller(name, data[name], NOMINAL, deadband=data['deadband'])
    make_controller('pid', data['pid_tuned'], NOMINAL)
    RateFilterConfig.from_dict(data['rate_filter'])


def test_make_controller_names_and_switching():
    assert make_controller('smc_sat', {}, NOMINAL).config.switching == 'sat'
    assert make_controller('smc_sgn', None, NOMINAL).config.switching == 'sgn'
    with pytest.raises(ValueError, match='switching'):
        make_controller('smc_sat', {'switching': 'sgn'}, NOMINAL)
    with pytest.raises(ValueError, match='unknown controller'):
        make_controller('lqr', {}, NOMINAL)
    with pytest.raises(ValueError, match='NominalModel'):
        make_controller('smc_sgn', {}, None)

    class StateForm:  # duck-typed plant state form
        a1, a2, d, g_intake, g_exhaust = 1.0, 2.0, 3.0, 4.0, 5.0

    c = make_controller('afsmc', {}, StateForm())
    assert c.nominal == NominalModel(1.0, 2.0, 3.0, 4.0, 5.0)


# --------------------------------------------------------------------------- dead band
def test_deadband_compensation_and_inverse():
    db = DeadbandCompensator(DeadbandConfig(neutral_voltage=5.0, band=0.2, smoothing=0.05))
    u = np.array([-6.0, -1.0, -0.01, 0.0, 0.02, 1.0, 6.0])
    cmd = db.command(u)
    np.testing.assert_allclose(cmd, 5.0 + u + 0.2 * np.tanh(u / 0.05))
    np.testing.assert_allclose(db.inverse(cmd), u, atol=1e-10)
    lo, hi = db.effort_limits()
    np.testing.assert_allclose(db.command([lo, hi]), [0.0, 10.0], atol=1e-10)
    np.testing.assert_allclose([lo, hi], [-4.8, 4.8], atol=1e-9)


# --------------------------------------------------------------------------- PID
def test_pid_hand_computed_steps():
    cfg = PIDConfig(
        kp=0.1,
        ki=1.0,
        kd=0.01,
        derivative_tau=0.01,
        anti_windup='back_calculation',
        tracking_gain=10.0,
    )
    c = make_controller('pid', cfg)
    o1 = c.update(50.0, 3.0, 60.0, 0.0, 0.0, DT)
    # P = 0.1 * 10 = 1, I = 0, D = 0 (no previous sample)
    assert o1.effort == pytest.approx(1.0)
    assert o1.command == pytest.approx(5.0 + 1.0 + 0.2 * math.tanh(1.0 / 0.05))
    assert o1.error == pytest.approx(-10.0) and o1.error_rate == pytest.approx(3.0)
    assert math.isnan(o1.sliding_variable) and math.isnan(o1.f_hat) and math.isnan(o1.g_hat)
    o2 = c.update(51.0, 3.0, 60.0, 0.0, 0.0, DT)
    p = 0.1 * 9.0
    i = DT * 1.0 * 10.0
    d = -(0.01 / (0.01 + DT)) * 1.0
    assert o2.effort == pytest.approx(p + i + d, rel=1e-12)
    assert not o2.limited


@pytest.mark.parametrize('mode', ['back_calculation', 'conditional'])
def test_pid_integral_stays_bounded_under_saturation(mode):
    c = make_controller('pid', {'kp': 0.05, 'ki': 2.0, 'anti_windup': mode})
    for _ in range(20000):  # 20 s with an unreachable reference: command pinned at 10 V
        o = c.update(0.0, 0.0, 1000.0, 0.0, 0.0, DT)
    assert o.limited and o.command == 10.0
    # without anti-windup the integrator would hold 2 * 1000 * 20 = 40000 V
    assert abs(c.integral) < 60.0


def test_pid_without_anti_windup_winds_up():
    c = make_controller('pid', {'kp': 0.05, 'ki': 2.0, 'anti_windup': 'none'})
    for _ in range(2000):
        c.update(0.0, 0.0, 1000.0, 0.0, 0.0, DT)
    assert c.integral == pytest.approx(2.0 * 1000.0 * 2.0, rel=1e-9)


def test_pid_effort_limits_apply():
    c = make_controller('pid', {'kp': 0.05, 'ki': 0.0, 'effort_max': 1.5})
    o = c.update(0.0, 0.0, 60.0, 0.0, 0.0, DT)
    assert o.effort == pytest.approx(3.0)  # unlimited PID output
    assert o.limited
    assert o.command == pytest.approx(5.0 + 1.5 + 0.2 * math.tanh(1.5 / 0.05))  # below 10 V
    assert c.integral < 0.0  # back-calculation bleeds the integrator


# --------------------------------------------------------------------------- SMC
@pytest.mark.parametrize('switching', ['sgn', 'sat'])
def test_smc_hand_computed(switching):
    cfg = {'c1': 40.0, 'k': 2.0e4, 'tau': 20.0, 'phi': 0.02, 'force_scale': 60.0}
    c = make_controller('smc_' + switching, cfg, NOMINAL, deadband=NO_VALVE)
    x, dx, xd, dxd, ddxd = 59.5, 5.0, 60.0, 2.0, 1.0
    e, de = x - xd, dx - dxd
    s = 40.0 * e + de  # -17 N/s: inside the sat layer of 0.02 * 40 * 60 = 48 N/s
    sw = math.copysign(1.0, s) if switching == 'sgn' else s / 48.0
    r = ddxd - 40.0 * de - 2.0e4 * sw - 20.0 * s
    f = -10.0 * x - 300.0 * dx + 50.0
    g = 2.0e5 if r - f >= 0 else 1.0e5
    o = c.update(x, dx, xd, dxd, ddxd, DT)
    assert o.sliding_variable == pytest.approx(s)
    assert o.f_hat == pytest.approx(f) and o.g_hat == g
    assert o.effort == pytest.approx((r - f) / g, rel=1e-12)
    assert o.command == pytest.approx(o.effort)


def test_smc_sat_layer_scale_is_stated():
    assert SMCConfig(c1=40.0, phi=0.02, force_scale=60.0).layer == pytest.approx(48.0)
    assert SMCConfig(phi=0.02, sat_scale=1000.0).layer == pytest.approx(20.0)


# --------------------------------------------------------------------------- AFSMC
def test_afsmc_first_step_and_adaptation_step_by_hand():
    nominal = NominalModel(a1=0.0, a2=0.0, d=500.0, g_intake=2.0e5, g_exhaust=1.0e5)
    # sigma 0: the adaptive laws alone (the default leak is checked by test_adaptation_drift)
    cfg = AFSMCConfig(r1=1.0e4, r2=2.0e2, k=1.0e3, tau=20.0, c1=40.0, switching='sat',
                      sigma=0.0)
    c = make_controller('afsmc', cfg, nominal, deadband=NO_VALVE)
    np.testing.assert_allclose(c.theta_f, 500.0)
    x, dx, xd = 58.0, 30.0, 60.0
    xi = cfg.fuzzy_system().basis([x, dx])
    o = c.update(x, dx, xd, 0.0, 0.0, DT)
    s = 40.0 * (x - xd) + dx  # -50 N/s
    r = -40.0 * dx - 1.0e3 * max(-1.0, s / cfg.layer) - 20.0 * s
    assert o.f_hat == pytest.approx(500.0)
    assert o.g_hat == pytest.approx(2.0e5 if r - 500.0 >= 0 else 1.0e5)
    u = (r - 500.0) / o.g_hat
    assert o.effort == pytest.approx(u, rel=1e-12)
    # corrected laws: theta_f += r1 s xi dt, theta_g(used side) += r2 s xi u dt
    np.testing.assert_allclose(c.theta_f[0], 500.0 + 1.0e4 * s * xi * DT, rtol=1e-12)
    side = c.theta_g_intake if u >= 0 else c.theta_g_exhaust
    other = c.theta_g_exhaust if u >= 0 else c.theta_g_intake
    g0 = 2.0e5 if u >= 0 else 1.0e5
    np.testing.assert_allclose(side[0], g0 + 2.0e2 * s * xi * u * DT, rtol=1e-12)
    np.testing.assert_allclose(other[0], 1.0e5 if u >= 0 else 2.0e5)


def _ideal_plant_run(law, dt=1e-3, t_end=3.0):
    """Plant exactly representable by the fuzzy system with known theta*; returns V(t)."""
    centres = [-1.0, -0.5, 0.0, 0.5, 1.0]
    r1, r2, c1 = 20.0, 5.0, 5.0
    cfg = dict(
        c1=c1,
        k=0.2,
        tau=2.0,
        switching='sat',
        phi=0.05,
        sat_scale=1.0,
        r1=r1,
        r2=r2,
        g_min=0.1,
        dead_zone=0.0,
        adapt_limit=math.inf,
        separate_g=False,
        freeze_when_limited=False,
        sigma=0.0,   # the Lyapunov argument is the unmodified law's (the leak pulls V down)
        observer_bandwidth=0.0,  # and without the disturbance observer
        law=law,
        centres_1=centres,
        widths_1=[0.3],
        centres_2=centres,
        widths_2=[0.3],
    )
    c = make_controller('afsmc', cfg, NominalModel(g_intake=1.0, g_exhaust=1.0), deadband=NO_VALVE)
    fz = c.fuzzy
    rc = fz.rule_centres()
    th_f = -2.0 * rc[:, 0] - rc[:, 1] + 0.5 * np.sin(3 * rc[:, 0])
    th_g = 1.5 + 0.5 * np.cos(2 * rc[:, 1])

    def plant(z, u):
        xi = fz.basis(z)
        return np.array([z[1], th_f @ xi + (th_g @ xi) * u])

    z = np.array([0.3, 0.0])
    v = []
    for i in range(int(round(t_end / dt))):
        t = i * dt
        xd, dxd, ddxd = 0.5 * math.sin(t), 0.5 * math.cos(t), -0.5 * math.sin(t)
        s = c1 * (z[0] - xd) + (z[1] - dxd)
        pf = c.theta_f[0] - th_f
        pg = c.theta_g_intake[0] - th_g
        v.append(0.5 * s * s + pf @ pf / (2 * r1) + pg @ pg / (2 * r2))
        u = c.update(z[0], z[1], xd, dxd, ddxd, dt).command
        k1 = plant(z, u)
        k2 = plant(z + dt / 2 * k1, u)
        k3 = plant(z + dt / 2 * k2, u)
        k4 = plant(z + dt * k3, u)
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(v)


def test_lyapunov_function_decreases_on_ideal_plant():
    v = _ideal_plant_run('corrected')
    # continuous time: dV/dt = -k s sat(s/phi) - tau s^2 <= 0; Euler adaptation adds O(dt^2)
    assert np.max(np.diff(v)) <= 1e-5 * v[0]
    assert v[-1] < 0.9 * v[0]


def test_printed_sign_law_increases_lyapunov_function():
    v = _ideal_plant_run('printed')
    assert v[-1] > 10.0 * v[0]


def test_projection_holds_g_hat_at_floor():
    cfg = AFSMCConfig(
        r1=0.0,
        r2=1.0e6,
        g_min=5.0e4,
        k=0.0,
        tau=20.0,
        freeze_when_limited=False,
        adapt_effort_max=math.inf,   # the efforts here exceed the 1 V gate
        adapt_limit=math.inf,
        dead_zone=0.0,
    )
    c = make_controller('afsmc', cfg, NOMINAL)
    # x above the reference: s > 0 and the effort is negative -> s*u < 0 lowers theta_g (exhaust)
    for _ in range(500):
        o = c.update(80.0, 0.0, 60.0, 0.0, 0.0, DT)
        assert o.effort < 0
    assert np.all(c.theta_g_exhaust >= 5.0e4)
    assert np.min(c.theta_g_exhaust) == pytest.approx(5.0e4)
    assert o.g_hat >= 5.0e4 - 1e-9


def test_nan_measurement_does_not_poison_adaptation():
    c = make_controller('afsmc', {'r1': 1.0e4, 'r2': 10.0}, NOMINAL, batch=3)
    x = np.array([55.0, math.nan, 65.0])
    c.update(x, 0.0, 60.0, 0.0, 0.0, DT)
    assert np.all(np.isfinite(c.theta_f)) and np.all(np.isfinite(c.theta_g_intake))
    s = make_controller('afsmc', {'r1': 1.0e4}, NOMINAL)
    s.update(math.nan, 0.0, 60.0, 0.0, 0.0, DT)
    assert np.all(np.isfinite(s.theta_f))


@pytest.mark.parametrize('name', CONTROLLER_NAMES)
def test_scalar_and_batch_modes_agree(name):
    cfg = {'afsmc': {'r1': 5.0e4, 'r2': 50.0, 'dead_zone': 1.0}}.get(name, {})
    scalar = [make_controller(name, cfg, NOMINAL) for _ in range(3)]
    batch = make_controller(name, cfg, NOMINAL, batch=3)
    rng = np.random.default_rng(3)
    for k in range(200):
        x = 60.0 + 5 * np.sin(0.01 * k + np.arange(3)) + rng.normal(0, 0.2, 3)
        dx = rng.normal(0, 50.0, 3)
        ob = batch.update(x, dx, 60.0, 0.0, 0.0, DT)
        os_ = [c.update(x[i], dx[i], 60.0, 0.0, 0.0, DT) for i, c in enumerate(scalar)]
        np.testing.assert_allclose(ob.command, [o.command for o in os_], rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(ob.limited, [o.limited for o in os_])


# --------------------------------------------------------------------------- genericity
def _pendulum(z, u):
    x1, x2 = z
    g0, mc, m, ell = 9.8, 1.0, 0.1, 0.5
    den = ell * (4.0 / 3.0 - m * math.cos(x1) ** 2 / (mc + m))
    f = (g0 * math.sin(x1) - m * ell * x2 * x2 * math.cos(x1) * math.sin(x1) / (mc + m)) / den
    g = (math.cos(x1) / (mc + m)) / den
    return np.array([x2, f + g * u])


def _track_pendulum(law, t_end=15.0, dt=1e-3):
    c6 = [-math.pi / 6, -math.pi / 12, 0.0, math.pi / 12, math.pi / 6]
    cfg = dict(
        c1=15.0,
        k=0.5,
        tau=5.0,
        switching='sat',
        phi=0.02,
        force_scale=0.1,
        r1=50.0,
        r2=1.0,
        g_min=0.1,
        dead_zone=0.0,
        adapt_limit=math.inf,
        law=law,
        observer_bandwidth=0.0,  # the paper's example with the paper's law
        separate_g=False,
        freeze_when_limited=False,
        adapt_effort_max=math.inf,  # the gate is in valve volts; here the input is a torque
        centres_1=c6,
        widths_1=[math.pi / 24],
        centres_2=c6,
        widths_2=[math.pi / 24],
    )
    # nothing known but g > 0: f_nom = 0, g_nom = 1
    c = make_controller('afsmc', cfg, NominalModel(), deadband=NO_VALVE)
    z = np.array([math.pi / 60, 0.0])
    err = []
    for i in range(int(round(t_end / dt))):
        t = i * dt
        u = c.update(
            z[0], z[1], 0.1 * math.sin(t), 0.1 * math.cos(t), -0.1 * math.sin(t), dt
        ).command
        h = dt / 2
        for _ in range(2):
            k1 = _pendulum(z, u)
            k2 = _pendulum(z + h / 2 * k1, u)
            k3 = _pendulum(z + h / 2 * k2, u)
            k4 = _pendulum(z + h * k3, u)
            z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if not np.all(np.isfinite(z)) or abs(z[0]) > 3.0:
            return np.array(err + [math.inf])
        err.append(z[0] - 0.1 * math.sin(t + dt))
    return np.array(err)


def test_afsmc_tracks_inverted_pendulum_and_printed_law_fails():
    err = _track_pendulum('corrected')
    late = np.abs(err[len(err) // 2 :])
    assert np.max(late) < 0.005  # rad, after 7.5 s (amplitude of x_d is 0.1 rad)
    bad = _track_pendulum('printed')
    assert not np.all(np.isfinite(bad)) or np.max(np.abs(bad[len(bad) // 2 :])) > 5 * np.max(late)


# --------------------------------------------------------------------------- bumpless transfer
@pytest.mark.parametrize('new', CONTROLLER_NAMES)
def test_bumpless_transfer_first_command(new):
    old = make_controller('pid', {'kp': 0.02, 'ki': 0.5}, NOMINAL)
    x, cmd = 50.0, None
    for _ in range(300):  # crude first-order plant, enough to reach a mid-range command
        cmd = old.update(x, 0.0, 60.0, 0.0, 0.0, DT).command
        x += (cmd - 5.0) * 2.0
    c_cold = make_controller(new, {}, NOMINAL)
    c_hot = make_controller(new, {}, NOMINAL)
    c_hot.transfer(cmd)
    first_cold = c_cold.update(x, 0.0, 60.0, 0.0, 0.0, DT).command
    first = c_hot.update(x, 0.0, 60.0, 0.0, 0.0, DT).command
    assert abs(first - cmd) < 1e-6
    if abs(first_cold - cmd) > 0.5:  # the bump that transfer removes
        assert abs(first - cmd) < 0.01 * abs(first_cold - cmd)
    # later commands move smoothly away from it (SMC/AFSMC blend out over transfer_time)
    nxt = c_hot.update(x, 0.0, 60.0, 0.0, 0.0, DT).command
    assert abs(nxt - first) < 0.5


def test_transfer_offset_blends_out():
    c = make_controller('smc_sat', {'transfer_time': 0.01}, NOMINAL)
    ref = make_controller('smc_sat', {'transfer_time': 0.01}, NOMINAL)
    c.transfer(7.0)
    cmds = [c.update(59.0, 0.0, 60.0, 0.0, 0.0, DT).command for _ in range(15)]
    plain = ref.update(59.0, 0.0, 60.0, 0.0, 0.0, DT).command
    assert cmds[0] == pytest.approx(7.0, abs=1e-9)
    assert cmds[-1] == pytest.approx(plain, abs=1e-12)
    gaps = np.abs(np.array(cmds) - plain)
    assert np.all(np.diff(gaps[:11]) < 0)  # monotone blend


# --------------------------------------------------------------------------- rate filters
@pytest.mark.parametrize(
    'cfg', [{'kind': 'second_order', 'cutoff_hz': 40.0}, {'kind': 'dirty', 'cutoff_hz': 40.0}]
)
def test_rate_filters_track_sine_derivative(cfg):
    f = make_rate_filter(cfg)
    t = np.arange(0.0, 2.0, DT)
    x = 70.0 + 60.0 * np.sin(math.pi * t)
    rate = np.array([f.update(v, DT) for v in x])
    true = 60.0 * math.pi * np.cos(math.pi * t)
    # phase lag at 0.5 Hz is small against the 40 Hz corner: < 3 % of the amplitude
    assert np.max(np.abs(rate[200:] - true[200:])) < 0.03 * 60.0 * math.pi


def test_second_order_filter_attenuates_noise_more_than_dirty():
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 0.1, 20000)
    r2 = SecondOrderDifferentiator(40.0, 0.8, n=1)
    r1 = DirtyDerivative(40.0, n=1)
    a = np.array([r2.update(v, DT)[0] for v in noise])
    b = np.array([r1.update(v, DT)[0] for v in noise])
    raw = np.diff(noise) / DT
    assert np.std(a[100:]) < np.std(b[100:]) < 0.5 * np.std(raw)


def test_rate_filter_batch_and_validation():
    f = SecondOrderDifferentiator(20.0, n=4)
    out = f.update(np.arange(4.0), DT)
    assert out.shape == (4,) and np.all(out == 0)
    with pytest.raises(ValueError):
        DirtyDerivative(-1.0)
    with pytest.raises(ValueError, match='dt'):
        make_controller('pid').update(1.0, 0.0, 1.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize('zeta', [0.3, 0.8, 1.0, 1.5])
@pytest.mark.parametrize('h', [1e-4, 1e-3, 3.7e-3])
def test_second_order_discretisation_matches_matrix_exponential(zeta, h):
    from scipy.linalg import expm

    f = SecondOrderDifferentiator(40.0, zeta)
    f._discretise(h)
    wn = f.wn
    m = np.zeros((3, 3))
    m[:2, :2] = [[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]]
    m[:2, 2] = [0.0, wn * wn]
    em = expm(m * h)
    a00, a01, a10, a11, b0, b1 = f._coef
    np.testing.assert_allclose([[a00, a01], [a10, a11]], em[:2, :2], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose([b0, b1], em[:2, 2], rtol=1e-10, atol=1e-12)


# --------------------------------------------------------------------------- one law, two modes
# Every law is written once (Controller._step on floats or on arrays, see controllers/ops.py);
# the AFSMC's fuzzy parts have a separate compiled scalar path (controllers/_afsmc_numba.py).
# Both are held to the batch (numpy) path here: random states, one plant per batch row.
_OUT_FIELDS = (
    'command',
    'command_raw',
    'error',
    'error_rate',
    'sliding_variable',
    'f_hat',
    'g_hat',
    'effort',
)
_ATOL = {
    'command': 1e-11,
    'command_raw': 1e-11,
    'effort': 1e-11,
}  # [V]: u = (R - f)/g may cancel to ~0
_LAWS = [
    ('pid', {}),
    ('pid', {'anti_windup': 'conditional', 'kd': 0.002, 'effort_max': 2.0}),
    ('pid', {'anti_windup': 'none', 'kd': 0.001}),
    ('smc_sgn', {}),
    ('smc_sat', {'transfer_time': 0.003}),
    ('afsmc', {}),
    (
        'afsmc',
        {
            'switching': 'sgn',
            'inputs': 'error',
            'separate_g': False,
            'sigma': 5.0,
            'theta_f_bound': 2.0e4,
        },
    ),
    (
        'afsmc',
        {
            'freeze_when_limited': False,
            'dead_zone': 0.0,
            'adapt_limit': math.inf,
            'law': 'printed',
            'g_min': 1.5e5,
            'transfer_time': 0.002,
        },
    ),
    ('afsmc', {'observer_bandwidth': 80.0, 'composite_gain': 1e-3, 'composite_effort_max': 1.0}),
    ('afsmc', {'observer_bandwidth': 50.0, 'command_filter': 1000.0}),
    ('afsmc', {'observer_bandwidth': 0.0, 'command_filter': 300.0}),
]


def _random_afsmc_state(rng, ctrl, n):
    """Random consequents about the initial ones (some theta_g below g_min: projection acts)."""
    m = ctrl.n_rules
    tf = ctrl.theta_f0 + rng.normal(0.0, 3.0e4, (n, m))
    ti = ctrl.theta_g0_intake * rng.uniform(0.3, 2.0, (n, m))
    te = ctrl.theta_g0_exhaust * rng.uniform(0.3, 2.0, (n, m))
    return tf, ti, te


@pytest.mark.parametrize('seed', range(6))
@pytest.mark.parametrize('name,cfg', _LAWS, ids=[f'{n}-{i}' for i, (n, _) in enumerate(_LAWS)])
def test_scalar_path_equals_batch_path_at_random_states(name, cfg, seed):
    """Check one batch controller against n scalar ones on n random plants.

    Several steps from random states and inputs (dead zone, reaching phase, clipped commands, inputs
    far outside the rule universe, a bumpless transfer in the middle): outputs and states agree to
    1e-12.
    """
    n = 40
    rng = np.random.default_rng(1000 * seed + len(name))
    batch = make_controller(name, cfg, NOMINAL, batch=n)
    scalar = [make_controller(name, cfg, NOMINAL) for _ in range(n)]
    if name == 'afsmc':
        tf, ti, te = _random_afsmc_state(rng, batch, n)
        batch.set_parameters(tf, ti, te)
        for i, c in enumerate(scalar):
            c.set_parameters(tf[i], ti[i], te[i])
    for step in range(8):
        if step == 3:  # bumpless take-over from a random previous command
            prev = rng.uniform(0.0, 10.0, n)
            batch.transfer(prev)
            for i, c in enumerate(scalar):
                c.transfer(prev[i])
        x = rng.choice([60.0, 140.0, -50.0, 400.0], n) + rng.normal(
            0.0, rng.choice([0.01, 0.5, 5.0, 50.0], n)
        )
        dx = rng.normal(0.0, rng.choice([1.0, 100.0, 3000.0, 2.0e4], n))
        xd = rng.uniform(0.0, 140.0, n)
        dxd = rng.normal(0.0, 100.0, n)
        near = rng.random(n) < 0.6  # near the surface: dead zone and adaptation band of |s|
        xd[near] = x[near] - rng.normal(0.0, rng.choice([0.02, 0.5, 2.0], n))[near]
        dxd[near] = dx[near] - rng.normal(0.0, rng.choice([2.0, 30.0, 150.0], n))[near]
        ddxd = rng.normal(0.0, 500.0, n)
        atol = dict(_ATOL)
        if (
            name == 'afsmc'
        ):  # f_hat = theta_f . xi may cancel: rounding is relative to sum |theta_f| xi
            z = (x, dx) if batch.config.inputs == 'state' else (x - xd, dx - dxd)
            xi = batch.fuzzy.basis(np.stack(z, -1))
            atol['f_hat'] = 1e-12 * np.max(np.sum(np.abs(batch.theta_f) * xi, axis=-1))
        ob = batch.update(x, dx, xd, dxd, ddxd, DT)
        os_ = [c.update(x[i], dx[i], xd[i], dxd[i], ddxd[i], DT) for i, c in enumerate(scalar)]
        for f in _OUT_FIELDS:
            got = np.array([getattr(o, f) for o in os_])
            assert all(type(getattr(o, f)) is float for o in os_), f
            np.testing.assert_allclose(
                got, getattr(ob, f), rtol=1e-12, atol=atol.get(f, 0.0), err_msg=f
            )
        np.testing.assert_array_equal([o.limited for o in os_], ob.limited)
        if name == 'afsmc':
            for attr in ('theta_f', 'theta_g_intake', 'theta_g_exhaust'):
                np.testing.assert_allclose(
                    np.vstack([getattr(c, attr) for c in scalar]),
                    getattr(batch, attr),
                    rtol=1e-12,
                    err_msg=attr,
                )
        elif name == 'pid':
            np.testing.assert_allclose(
                [c.integral for c in scalar], batch.integral, rtol=1e-12, atol=1e-12
            )


class _Twin:
    """Harness controller checking the AFSMC's compiled scalar path at every step.

    It runs the compiled scalar path and, on the same inputs, the numpy implementation (the batch
    mode's functions on one plant), checking every step.
    """

    def __init__(self, cfg, transfer_at):
        from flap_force_control.harness import nominal_model

        self.fast = make_controller('afsmc', cfg, nominal_model())
        self.ref = AFSMCController(cfg, nominal_model(), backend='numpy')
        assert self.fast.backend == 'numba' and self.ref.backend == 'numpy'
        self.name, self.batch, self.k, self.transfer_at, self.worst = (
            'afsmc',
            None,
            0,
            transfer_at,
            0.0,
        )

    def reset(self):
        self.fast.reset()
        self.ref.reset()

    def update(self, *args):
        if self.k == self.transfer_at:
            self.fast.transfer(5.5)
            self.ref.transfer(5.5)
        self.k += 1
        # f_hat = theta_f . xi may cancel: its rounding is relative to
        # sum |theta_f| xi <= max |theta_f|
        atol = dict(_ATOL, f_hat=1e-12 * np.max(np.abs(self.ref.theta_f)))
        a, b = self.fast.update(*args), self.ref.update(*args)
        for f in ('command', 'f_hat', 'g_hat', 'sliding_variable', 'effort'):
            np.testing.assert_allclose(
                getattr(a, f), getattr(b, f), rtol=1e-12, atol=atol.get(f, 0.0), err_msg=f
            )
        assert a.limited == b.limited
        for attr in ('theta_f', 'theta_g_intake', 'theta_g_exhaust'):  # an element may pass near 0
            ref = getattr(self.ref, attr)
            np.testing.assert_allclose(
                getattr(self.fast, attr),
                ref,
                rtol=1e-12,
                atol=1e-12 * np.max(np.abs(ref)),
                err_msg=attr,
            )
        return a


@pytest.mark.parametrize(
    'cfg',
    [
        {},
        {
            'switching': 'sgn',
            'inputs': 'error',
            'separate_g': False,
            'sigma': 2.0,
            'theta_f_bound': 3.0e4,
        },
    ],
)
@pytest.mark.parametrize('experiment', ['step', 'sine'])
def test_afsmc_compiled_scalar_path_equals_numpy_on_a_noisy_closed_loop(cfg, experiment):
    """Every step of a closed loop on the simulated plant with sensor noise (3000-4000 steps)."""
    pytest.importorskip('numba')
    from flap_force_control.harness import EXPERIMENTS, simulate
    from flap_force_sim.params import PlantParams
    from flap_force_sim.plant import PneumaticPlant

    twin = _Twin(cfg, transfer_at=1500)
    run = simulate(twin, PneumaticPlant(PlantParams(), seed=4), EXPERIMENTS[experiment])
    assert twin.k == len(run.t) >= 3000 and np.all(np.isfinite(run.command))


def test_afsmc_backends():
    c = make_controller('afsmc', {}, NOMINAL)
    assert c.backend in ('numba', 'numpy')
    assert make_controller('afsmc', {}, NOMINAL, batch=2).backend == 'numpy'
    assert AFSMCController({}, NOMINAL, backend='numpy').backend == 'numpy'
    with pytest.raises(ValueError, match='backend'):
        AFSMCController({}, NOMINAL, backend='fortran')
