"""Preview shaping of the path setpoint, feed override needed, process error (ROS-free)."""

import math

import numpy as np
import pytest

from flap_force_control.harness import simulate_path
from flap_force_control.metrics import process_error, process_error_from_arc_length
from flap_force_control.setpoint import (
    ActuatorLimits,
    actuator_limits_from_plant,
    feed_override_needed,
    shape_preview,
)
from flap_force_control.setpoint_runner import SPECS, SetpointRunner, build
from flap_force_control.supervisor import LoopConfig

DT = 1e-3
#: rise 500 N/s, fall 300 N/s, 2e4 N/s^2: averaging window T = 800/2e4 = 40 ms
LIMITS = ActuatorLimits(force=(0.0, 200.0), rate_up=(500.0, 500.0), rate_down=(300.0, 300.0),
                        accel=2e4)


def test_a_feasible_target_passes_unchanged():
    t = np.arange(0.0, 4.0, DT)
    target = 70.0 + 30.0 * np.sin(math.pi * t)         # 94 N/s, 296 N/s^2: far inside
    F, dF, ddF = shape_preview(target, DT, LIMITS)
    # only the 41 ms average touches it: 30 (pi f T)^2 / 6 = 0.021 N on the sine (the held
    # ends, half a window past each end, are left out)
    inner = slice(50, -50)
    np.testing.assert_allclose(F[inner], target[inner], atol=0.03)
    np.testing.assert_allclose(dF[inner], 30.0 * math.pi * np.cos(math.pi * t[inner]), atol=0.5)


@pytest.mark.parametrize('height', [100.0, -60.0])
def test_an_infeasible_step_is_shaped_within_the_limits_and_arrives_on_time(height):
    t = np.arange(0.0, 3.0, DT)
    t_step = 1.5
    target = np.where(t >= t_step, 80.0 + height, 80.0)
    F, dF, ddF = shape_preview(target, DT, LIMITS)
    rate = np.diff(F) / DT
    assert rate.max() <= 500.0 * (1 + 1e-6) and -rate.min() <= 300.0 * (1 + 1e-6)
    accel = np.diff(rate) / DT
    assert np.abs(accel).max() <= 2e4 * (1 + 1e-6)
    # on time: at the step the shaped force is where the target goes (up to the average's
    # rounding of the corner, rate * T / 8 = 2.5 N), not chasing it afterwards
    k = int(round(t_step / DT))
    need = abs(height) / (500.0 if height > 0 else 300.0)   # time the actuator needs [s]
    assert abs(F[k] - target[k]) <= 0.5 * abs(height) * 0.04 / need + 2.6
    # and no earlier than needed: before t_step - need - T/2 it still holds the old force
    k0 = int(round((t_step - need - 0.02) / DT)) - 2
    np.testing.assert_allclose(F[:k0], 80.0, atol=1e-9)
    np.testing.assert_allclose(F[k + 40:], 80.0 + height, atol=1e-9)


def test_the_forward_pass_repairs_the_start():
    target = np.full(1000, 100.0)
    F, _, _ = shape_preview(target, DT, LIMITS, x0=50.0)
    assert F[0] < 53.0        # near x0: the average of 21 held and 20 rising samples, 52.56 N
    assert np.diff(F).max() <= 500.0 * DT * (1 + 1e-6)
    assert F[-1] == pytest.approx(100.0)


def _ramp_of_tau(tau):
    """10 N, then 10 -> 110 N over 0.1 s at tau = 1 s (1000 N/s at the file's feed)."""
    return 10.0 + 100.0 * np.clip((np.asarray(tau) - 1.0) / 0.1, 0.0, 1.0)


def test_feed_override_needed_on_a_synthetic_ramp():
    # rise 250 N/s, a fast fall and a large acceleration (a 1-sample average): the ramp is
    # feasible exactly when 1000 N/s * override <= 250 N/s
    lim = ActuatorLimits((0.0, 200.0), (250.0, 250.0), (1e4, 1e4), 1e9)
    r = feed_override_needed(_ramp_of_tau, 3.0, 1.0, lim, tolerance=0.5)
    assert r['feasible'] is False
    assert r['max_deviation'] > 50.0
    assert 0.9 < r['at_path_time'] < 1.1
    assert r['feed_override_needed'] == pytest.approx(0.25, rel=0.03)
    ok = feed_override_needed(_ramp_of_tau, 3.0, 0.2, lim, tolerance=0.5)
    assert ok['feasible'] is True and ok['feed_override_needed'] == 0.2
    assert ok['max_deviation'] < 0.5


def test_actuator_limits_from_the_nominal_plant():
    a = actuator_limits_from_plant(None, 10.0, 150.0)
    up, dn = (np.asarray(x) for x in (a.rate_up, a.rate_down))
    # valve fully open fills 10 -> 150 N in about 35 ms; exhausting is slowest near 10 N
    # (the chamber pressure nears the atmosphere): measured 810-7400 N/s up, 520-4100 down
    assert up.min() > 300.0 and np.median(up) > 2000.0
    assert dn[0] < dn[len(dn) // 2] and dn.min() > 100.0
    assert 1e4 < a.accel < 1e7
    assert a.validate() is None


def test_actuator_limits_are_checked():
    with pytest.raises(ValueError, match='increasing'):
        ActuatorLimits((1.0, 1.0), (1.0, 1.0), (1.0, 1.0), 1.0)
    with pytest.raises(ValueError, match='> 0 N/s'):
        ActuatorLimits((0.0, 1.0), (1.0, -1.0), (1.0, 1.0), 1.0)


def _values(**kw):
    v = {s.name: s.default for s in SPECS}
    v.update(mode='path', **kw)
    return v


def test_runner_publishes_the_shaped_setpoint_and_path_says_it_is_infeasible():
    b = build(_values(shaping='preview'))
    ps = b.path_setpoint
    runner = SetpointRunner(b.config, b.profiles, ps)
    runner.restart(0.0)
    out = []
    for k in range(int(ps.duration / 5e-3)):
        sample, _ = runner.step(k * 5e-3)
        out.append((runner.s, float(sample.force), float(sample.force_rate)))
    s, F, dF = (np.array(x) for x in zip(*out, strict=True))
    Fs, dFs, _ = ps.shaped_at(s, 1.0)
    np.testing.assert_allclose(F, Fs, atol=1e-9)
    np.testing.assert_allclose(dF, dFs, atol=1e-9)
    feas = ps.feasibility(1.0)
    # the leading edge: the target jumps 10 -> 150 N within 15 ms at about 30.9 mm
    assert feas['path_feasible'] is False
    assert 29.0 < feas['shaping_deviation_at_mm'] < 32.0
    assert 0.001 < feas['feed_override_needed'] < 0.2


def test_process_error_core():
    r = process_error([10.0, 20.0, 30.0], [11.0, 18.0, 30.0])
    assert r.samples == 3
    assert r.max == pytest.approx(2.0)
    assert r.mean_abs == pytest.approx(1.0)
    assert r.rms == pytest.approx(math.sqrt(5.0 / 3.0))
    # the arc length of the latest setpoint gives the target at each force sample
    r2 = process_error_from_arc_length([0.0, 1.0], [0.0, 2.0], [0.5, 1.0, 1.5], [1.0, 2.0, 4.0],
                                       lambda s: s * 1e3)   # target = s in mm
    assert r2.samples == 3
    assert r2.max == pytest.approx(2.0) and r2.mean_abs == pytest.approx(1.0)
    with pytest.raises(ValueError, match='lengths must match'):
        process_error([1.0, 2.0], [1.0])


def test_harness_path_run_carries_a_setpoint_no_longer_than_the_controller_node():
    # 40 Hz messages (25 ms apart): the controller node carries each with its rate and
    # acceleration for LoopConfig.setpoint_hold_max (20 ms) and holds it from then on
    res = simulate_path('pid', feed_override=4.0, start_delay=0.2, setpoint_rate=40.0)
    hold = round(LoopConfig().setpoint_hold_max * 1e3)
    sp = res.setpoint[: (res.setpoint.size // 25) * 25].reshape(-1, 25)  # one row per message
    assert hold == 20
    np.testing.assert_allclose(sp[:, hold + 1:], np.repeat(sp[:, hold:hold + 1], 4, axis=1),
                               rtol=0, atol=1e-9)
    moving = sp[:, hold] != sp[:, hold - 1]
    assert moving.sum() > 10  # carried with its rate up to the hold's end


def test_harness_path_run_reports_tracking_and_process_error_apart():
    res = simulate_path('pid', feed_override=4.0, start_delay=0.2)
    m = res.on_path
    assert m.sum() > 5000
    b = build(_values(feed_override=4.0))
    np.testing.assert_allclose(res.process_target, b.path_setpoint.target_force(res.arc_length))
    pe = res.process_error()
    direct = process_error(res.process_target[m], res.measured[m])
    assert pe == direct
    summary = res.summary()
    assert set(summary['process_error']) == {'rms', 'max', 'mean_abs', 'samples'}
    assert {'rms_error', 'max_abs_error', 'safe_state_events', 'feed_override_needed',
            'path_feasible'} <= set(summary)
    # the published setpoint cannot follow the leading edge's 140 N jump in 4 ms: the process
    # error is far larger than the tracking error (measured at 4x, seeds 0 and 1: RMS 12.85 N
    # against 3.39 N with the default preview shaping, 19.6 against 3.0 N with the filter)
    assert pe.rms > 2.0 * summary['rms_error']
    assert pe.max > 100.0
    assert summary['path_feasible'] is False


def test_harness_path_run_goes_through_the_nodes_supervisor():
    """At 2x the wheel bounces off the leading edge: the supervisor counts it and re-approaches.

    With the point contact (the contact's stiffness jumps at the edge's inflection); over the
    Hertz patch (the default) the wheel does not bounce there.

    As the controller node does (live at 2x: 0-1 contact losses per run). Without a supervisor
    the law keeps pushing through the bounce and nothing is counted.
    """
    sup = simulate_path('afsmc', feed_override=2.0, contact_patch='point')
    raw = simulate_path('afsmc', feed_override=2.0, supervisor=False, contact_patch='point')
    assert sup.contact_losses >= 1 and sup.safe_state_events == 0
    assert raw.contact_losses is None and sup.summary()['contact_losses'] == sup.contact_losses
    # the re-approach holds the approach force, then joins the rising flank: measured RMS 1.12 N,
    # max 20.5 N. The ramp that moved to the setpoint at ramp_rate alone gave 13.7 / 100 N
    # here (live: 12.1-13.6 / 99-100 N).
    assert sup.summary()['max_abs_error'] < 40.0 and sup.summary()['rms_error'] < 3.0
    # a loop that never loses contact on the path sees the same figures either way
    a = simulate_path('afsmc', feed_override=1.0, contact_patch='point')
    b = simulate_path('afsmc', feed_override=1.0, supervisor=False, contact_patch='point')
    assert a.contact_losses == 0
    np.testing.assert_allclose(a.summary()['rms_error'], b.summary()['rms_error'], rtol=0.05)
    with pytest.raises(ValueError, match='ramp_rate'):
        simulate_path('afsmc', supervisor={'ramp_rate': -1.0})


def test_switching_shaping_on_mid_path_joins_without_a_jump():
    b = build(_values())
    runner = SetpointRunner(b.config, b.profiles, b.path_setpoint)
    runner.restart(0.0)
    h = 5e-3
    F = []
    for k in range(1200):                 # 6 s of the path with the reference filter
        F.append(float(runner.step(k * h)[0].force))
    b2 = build(_values(shaping='preview'))
    runner.reconfigure(b2.config, b2.profiles, b2.path_setpoint)
    for k in range(1200, 1500):
        F.append(float(runner.step(k * h)[0].force))
    F = np.array(F)
    # continuous: no step larger than the path's own change per 5 ms (about 0.5 N here)
    assert np.abs(np.diff(F[1190:1260])).max() < 1.0
    # joined after 12 / bandwidth = 0.6 s: the shaped trajectory exactly
    Fs, _, _ = b2.path_setpoint.shaped_at(runner.s, 1.0)
    assert F[-1] == pytest.approx(float(Fs), abs=1e-9)


def test_a_looping_shaped_path_joins_the_next_pass_without_a_jump():
    b = build(_values(at_end='loop', feed_override=8.0))
    runner = SetpointRunner(b.config, b.profiles, b.path_setpoint)
    runner.restart(0.0)
    h = 5e-3
    T = b.path_setpoint.duration / 8.0
    out = [float(runner.step(k * h)[0].force) for k in range(int(1.5 * T / h))]
    assert runner.passes == 1
    # the end (about 77 N) and the start (about 48 N) differ by 29 N: the join decays it
    k = int(T / h)
    assert np.abs(np.diff(out[k - 20:k + 40])).max() < 3.0


@pytest.mark.parametrize('horizon', [0.0, 0.1])
def test_the_horizon_bounds_the_anticipation(horizon):
    lim = ActuatorLimits((0.0, 200.0), (500.0, 500.0), (300.0, 300.0), 1e9)  # no average
    t = np.arange(0.0, 3.0, DT)
    target = np.where(t >= 1.5, 180.0, 80.0)          # needs 0.2 s at 500 N/s
    F, _, _ = shape_preview(target, DT, lim, horizon=horizon)
    start = t[np.argmax(F > 80.0 + 1e-9)]
    done = t[np.argmax(F >= 180.0 - 1e-9)]
    assert start == pytest.approx(1.5 - horizon, abs=1.5e-3)
    assert done == pytest.approx(1.5 - horizon + 0.2, abs=1.5e-3)   # late by 0.2 s - horizon
    with pytest.raises(ValueError, match='horizon'):
        shape_preview(target, DT, lim, horizon=-1.0)


@pytest.mark.parametrize('feed', [1.0, 2.0])
def test_over_the_contact_patch_afsmc_meets_the_path_goal_with_the_filter(feed):
    """Issue 13's path goal (RMS <= 0.3 N, max <= 5 N, no safe-state event, at 1x and 2x).

    Met over the Hertz contact patch with ``shaping filter`` (measured: 0.139 / 1.31 N at 1x,
    0.151 / 1.23 N at 2x, no contact loss); with the point contact the same run gives
    0.405 / 17.8 N and 1.18 / 32.1 N (docs/controllers.md, "Along the blade path").
    """
    res = simulate_path('afsmc', feed_override=feed, setpoint_values={'shaping': 'filter'})
    s = res.summary()
    print(f"{feed:g}x: RMS {s['rms_error']:.3f} N, max {s['max_abs_error']:.2f} N, "
          f"contact losses {s['contact_losses']}")
    assert s['rms_error'] <= 0.3 and s['max_abs_error'] <= 5.0
    assert s['safe_state_events'] == 0 and s['contact_losses'] == 0
    with pytest.raises(ValueError, match='contact_patch'):
        simulate_path('afsmc', contact_patch='area')


@pytest.mark.parametrize('feed', [1.0, 2.0])
def test_over_the_contact_patch_the_default_preview_meets_the_path_goal(feed):
    """Issue 13's path goal with the generator's defaults (preview, ``shaping_margin`` 0.1).

    Measured (seeds 0-2): 0.190-0.212 N / 3.23-3.56 N at 1x, 0.213-0.222 / 2.28-2.81 N at 2x;
    margin 0.2 (the default before) gave 0.302 / 5.75 and 0.407 / 4.59 N. The preview still
    brings the force the strategy asks for sooner than the filter: process RMS 8.9 against
    10.2 N at 1x, 12.4 against 14.2 N at 2x (docs/controllers.md, "Along the blade path").
    """
    s = simulate_path('afsmc', feed_override=feed).summary()
    f = simulate_path('afsmc', feed_override=feed,
                      setpoint_values={'shaping': 'filter'}).summary()
    print(f"{feed:g}x: RMS {s['rms_error']:.3f} N, max {s['max_abs_error']:.2f} N, process RMS "
          f"{s['process_error']['rms']:.2f} N (filter {f['process_error']['rms']:.2f} N)")
    assert s['shaping'] == 'preview'
    assert s['rms_error'] <= 0.3 and s['max_abs_error'] <= 5.0
    assert s['safe_state_events'] == 0 and s['contact_losses'] == 0
    assert s['process_error']['rms'] < 0.95 * f['process_error']['rms']
