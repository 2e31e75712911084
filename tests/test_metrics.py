"""Tests of flap_force_control.metrics (ROS-free)."""

import dataclasses
import math

import numpy as np
import pytest

from flap_force_control.metrics import (
    RATE_ESTIMATE_INTERVALS,
    SETPOINT_HOLD_MAX,
    MetricsAccumulator,
    TrackingMetricsResult,
    WindowedMetrics,
    align_by_time,
    chattering_hf_rms,
    chattering_tv,
    highpass_sos,
    hold_setpoint,
    tracking_metrics,
)
from flap_force_control.supervisor import LoopConfig, held_setpoint

FS = 1000.0


def _t(duration=2.0, fs=FS):
    return np.arange(int(round(duration * fs))) / fs


# ---------------------------------------------------------------- known signals
@pytest.mark.parametrize('offset', [-3.0, 0.5, 2.0])
def test_constant_error_exact(offset):
    t = _t(1.0)
    r = np.full_like(t, 60.0)
    m = tracking_metrics(t, r, r + offset)
    np.testing.assert_allclose(
        [m.mean_abs_error, m.mean_abs_error_settled, m.rms_error, m.max_abs_error],
        abs(offset), rtol=1e-12)
    assert m.samples == t.size
    np.testing.assert_allclose(m.duration_s, t[-1] - t[0])
    assert math.isnan(m.chattering_tv) and math.isnan(m.chattering_hf_rms)
    assert math.isnan(m.saturation_fraction)


@pytest.mark.parametrize('amp', [0.5, 3.0])
def test_sine_error_rms_and_mean(amp):
    t = _t(2.0)  # two whole periods of 1 Hz
    r = 70.0 + 60.0 * np.sin(np.pi * t)
    y = r + amp * np.sin(2 * np.pi * t)
    m = tracking_metrics(t, r, y)
    np.testing.assert_allclose(m.rms_error, amp / math.sqrt(2), rtol=1e-9)
    np.testing.assert_allclose(m.mean_abs_error, 2 * amp / math.pi, rtol=1e-5)
    np.testing.assert_allclose(m.max_abs_error, amp, rtol=1e-9)


def test_settled_mean_excludes_transient():
    t = _t(2.0)
    e = np.where(t < 0.5, 10.0, 1.0)
    m = tracking_metrics(t, np.zeros_like(t), e, settle_time=0.5)
    np.testing.assert_allclose(m.mean_abs_error_settled, 1.0)
    np.testing.assert_allclose(m.mean_abs_error, (500 * 10 + 1500 * 1) / 2000)


def test_settle_beyond_run_gives_nan():
    t = _t(0.1)
    m = tracking_metrics(t, t * 0, t * 0 + 1, settle_time=5.0)
    assert math.isnan(m.mean_abs_error_settled)
    np.testing.assert_allclose(m.mean_abs_error, 1.0)


def test_tv_of_triangle_wave():
    # triangle 0..2 V, 5 Hz, for 1 s: each period climbs 2 V and falls 2 V -> 4 V/period
    t = np.arange(1001) / FS
    phase = (t * 5.0) % 1.0
    u = 2.0 * (1.0 - np.abs(2.0 * phase - 1.0)) * 2.0 / 2.0
    np.testing.assert_allclose(chattering_tv(t, u), 5 * 4.0, rtol=1e-9)
    m = tracking_metrics(t, t * 0, t * 0, command=u)
    np.testing.assert_allclose(m.chattering_tv, 20.0, rtol=1e-9)


def test_tv_constant_is_zero_and_short_is_nan():
    t = _t(1.0)
    assert chattering_tv(t, np.full_like(t, 5.0)) == 0.0
    assert math.isnan(chattering_tv([0.0], [1.0]))
    assert math.isnan(chattering_tv([1.0, 1.0], [1.0, 2.0]))


@pytest.mark.parametrize('amp', [0.1, 1.0])
def test_hf_rms_of_50hz_tone(amp):
    t = _t(2.0)
    u = 5.0 + amp * np.sin(2 * np.pi * 50.0 * t)   # offset must not matter
    gain = 1.0 / math.sqrt(1.0 + (10.0 / 50.0) ** 4)  # 2nd-order Butterworth magnitude
    np.testing.assert_allclose(chattering_hf_rms(t, u, 10.0), amp / math.sqrt(2) * gain,
                               rtol=0.01)
    np.testing.assert_allclose(chattering_hf_rms(t, u, 10.0), amp / math.sqrt(2), rtol=0.01)


def test_hf_rms_of_1hz_tone_is_small():
    t = _t(4.0)
    u = 5.0 + 1.0 * np.sin(2 * np.pi * 1.0 * t)
    hf = chattering_hf_rms(t, u, 10.0)
    # |H(1 Hz)| = (1/10)^2 = 0.01 -> about 0.007 V, against 0.707 V of the tone
    assert hf < 0.02 * (1 / math.sqrt(2))
    np.testing.assert_allclose(hf, 0.01 / math.sqrt(2), rtol=0.3)


def test_hf_rms_constant_offset_no_transient():
    t = _t(1.0)
    assert chattering_hf_rms(t, np.full_like(t, 5.0)) == pytest.approx(0.0, abs=1e-12)


def test_hf_undefined_when_rate_too_low():
    t = np.arange(100) / 15.0   # 15 Hz sampling: Nyquist 7.5 Hz below 10 Hz cutoff
    assert math.isnan(chattering_hf_rms(t, np.sin(t)))
    assert highpass_sos(10.0, 15.0) is None
    assert highpass_sos(10.0, 1000.0).shape == (1, 6)


def test_saturation_fraction():
    t = _t(1.0)
    lim = np.zeros(t.size, bool)
    lim[:250] = True
    m = tracking_metrics(t, t * 0, t * 0, command=t * 0, limited=lim)
    np.testing.assert_allclose(m.saturation_fraction, 0.25)


def test_empty_input_gives_empty_result():
    m = tracking_metrics([], [], [])
    assert m.samples == 0 and math.isnan(m.mean_abs_error)
    d = m.to_dict()
    assert d.pop('samples') == 0
    assert all(math.isnan(v) for v in d.values())
    assert TrackingMetricsResult.empty().samples == 0


def test_result_is_frozen_and_dict():
    m = tracking_metrics([0.0, 1.0], [0.0, 0.0], [1.0, 1.0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.samples = 3
    d = m.to_dict()
    assert set(d) == {'duration_s', 'samples', 'mean_abs_error', 'mean_abs_error_settled',
                      'rms_error', 'max_abs_error', 'chattering_tv', 'chattering_hf_rms',
                      'saturation_fraction'}


# ---------------------------------------------------------------- streaming == batch
def _random_run(n=5000, seed=1, jitter=0.0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS + (rng.uniform(0, jitter, n) if jitter else 0.0)
    t = np.sort(t)
    r = 70 + 60 * np.sin(np.pi * t)
    y = r + rng.normal(0, 1.0, n)
    u = 5 + rng.normal(0, 0.5, n) + np.sin(2 * np.pi * 3 * t)
    lim = rng.uniform(size=n) < 0.1
    return t, r, y, u, lim


@pytest.mark.parametrize('chunks', [[5000], [1, 4999], [7, 993, 1, 2000, 1999],
                                    [300] * 16 + [200], [1200, 3800]])
@pytest.mark.parametrize('jitter', [0.0, 4e-4])
def test_accumulator_equals_batch(chunks, jitter):
    t, r, y, u, lim = _random_run(jitter=jitter)
    batch = tracking_metrics(t, r, y, u, lim, settle_time=0.3, hf_cutoff_hz=10.0)
    acc = MetricsAccumulator(settle_time=0.3, hf_cutoff_hz=10.0)
    k = 0
    for c in chunks:
        acc.add(t[k:k + c], r[k:k + c], y[k:k + c], u[k:k + c], lim[k:k + c])
        k += c
    assert k == t.size
    s = acc.result()
    assert s.samples == batch.samples
    np.testing.assert_allclose(
        np.array(list(s.to_dict().values()), float),
        np.array(list(batch.to_dict().values()), float), rtol=1e-10)


def test_accumulator_partial_result_before_rate_known():
    t, r, y, u, lim = _random_run(n=RATE_ESTIMATE_INTERVALS // 2)
    acc = MetricsAccumulator().add(t, r, y, u, lim)
    np.testing.assert_allclose(acc.result().chattering_hf_rms,
                               tracking_metrics(t, r, y, u, lim).chattering_hf_rms, rtol=1e-10)
    # keeps working after a partial result
    t2 = t + t[-1] + 1e-3
    acc.add(t2, r, y, u, lim)
    full = tracking_metrics(np.r_[t, t2], np.r_[r, r], np.r_[y, y], np.r_[u, u], np.r_[lim, lim])
    np.testing.assert_allclose(acc.result().chattering_hf_rms, full.chattering_hf_rms, rtol=1e-10)


def test_accumulator_with_given_rate_equals_batch():
    t, r, y, u, lim = _random_run(jitter=8e-4)
    batch = tracking_metrics(t, r, y, u, sample_rate_hz=1000.0)
    acc = MetricsAccumulator(sample_rate_hz=1000.0)
    for k in range(0, t.size, 333):
        acc.add(t[k:k + 333], r[k:k + 333], y[k:k + 333], u[k:k + 333])
    np.testing.assert_allclose(acc.result().chattering_hf_rms, batch.chattering_hf_rms, rtol=1e-10)
    np.testing.assert_allclose(acc.result().chattering_tv, batch.chattering_tv, rtol=1e-10)


def test_accumulator_chunks_must_not_go_back():
    acc = MetricsAccumulator().add([0.0, 1.0], [0, 0], [0, 0])
    with pytest.raises(ValueError, match='across chunks'):
        acc.add([0.5], [0], [0])


def test_accumulator_command_in_every_chunk():
    acc = MetricsAccumulator().add([0.0, 1.0], [0, 0], [0, 0], [1, 2])
    with pytest.raises(ValueError, match='command must be given in every chunk'):
        acc.add([2.0], [0], [0])


# ---------------------------------------------------------------- window
def test_window_drops_old_samples():
    w = WindowedMetrics(1.0, capacity=16)
    t = _t(3.0)
    e = np.where(t < 2.0, 100.0, 1.0)   # large error only before t = 2 s
    for k in range(t.size):             # one by one, through several buffer growths
        w.add(t[k], 0.0, e[k], 5.0, False)
    m = w.compute()
    # window [t_last - 1, t_last] = [1.999, 2.999]: one sample of 100, 1000 of 1
    assert m.samples == 1001
    np.testing.assert_allclose(m.max_abs_error, 100.0)
    w.add(3.0, 0.0, 1.0, 5.0, False)
    m = w.compute()
    assert m.samples == 1001
    np.testing.assert_allclose(m.mean_abs_error, 1.0)
    np.testing.assert_allclose(m.saturation_fraction, 0.0)
    np.testing.assert_allclose(m.chattering_tv, 0.0)
    assert len(w) == 1001
    assert w.capacity >= 1001


def test_window_matches_batch_on_tail_and_chunks():
    t, r, y, u, lim = _random_run(n=3000)
    w = WindowedMetrics(0.5)
    for k in range(0, t.size, 250):
        w.add(t[k:k + 250], r[k:k + 250], y[k:k + 250], u[k:k + 250], lim[k:k + 250])
    sel = t >= t[-1] - 0.5
    ref = tracking_metrics(t[sel], r[sel], y[sel], u[sel], lim[sel])
    got = w.compute()
    np.testing.assert_allclose(np.array(list(got.to_dict().values()), float),
                               np.array(list(ref.to_dict().values()), float), rtol=1e-12)


def test_window_without_command():
    w = WindowedMetrics(1.0)
    w.add([0.0, 0.1], [1.0, 1.0], [2.0, 2.0])
    m = w.compute()
    np.testing.assert_allclose(m.mean_abs_error, 1.0)
    assert math.isnan(m.chattering_tv) and math.isnan(m.saturation_fraction)
    w.clear()
    assert w.compute().samples == 0


def test_window_rejects_going_back():
    w = WindowedMetrics(1.0)
    w.add(1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match='non-decreasing'):
        w.add(0.5, 0.0, 0.0)


@pytest.mark.parametrize('bad', [0.0, -1.0, float('nan')])
def test_window_bad_length(bad):
    with pytest.raises(ValueError, match='window_s'):
        WindowedMetrics(bad)


# ---------------------------------------------------------------- alignment
def test_align_zero_order_hold():
    t_sp = np.array([0.0, 1.0, 2.0])
    sp = np.array([10.0, 20.0, 30.0])
    t_f = np.array([-0.1, 0.0, 0.5, 0.999, 1.0, 2.5])
    f = np.arange(6.0)
    t, r, y = align_by_time(t_sp, sp, t_f, f)
    np.testing.assert_allclose(t, t_f[1:])
    np.testing.assert_allclose(r, [10, 10, 10, 20, 30])
    np.testing.assert_allclose(y, f[1:])


def test_align_multi_column_and_empty():
    t, r, y = align_by_time([0.0, 1.0], np.array([[1, 2], [3, 4]]), [0.5, 1.5], [7, 8])
    np.testing.assert_allclose(r, [[1, 2], [3, 4]])
    t, r, y = align_by_time([], [], [0.5], [1.0])
    assert t.size == 0 and r.size == 0 and y.size == 0


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize('args, match', [
    (([0.0, 1.0, 2.0], [0, 0], [0, 0, 0]), 'reference has 2 samples but t has 3'),
    (([0.0, 1.0], [0, 0], [0, 0, 0]), 'measured has 3 samples'),
    (([0.0, 2.0, 1.0], [0, 0, 0], [0, 0, 0]), r'non-decreasing \(monotone\)'),
    (([0.0, float('nan')], [0, 0], [0, 0]), 't contains 1 non-finite'),
    (([0.0, 1.0], [0, 0], [0, float('inf')]), 'measured contains 1 non-finite'),
    (([0.0, 1.0], [0, 0], [0, 0], [1.0]), 'command has 1 samples'),
    (([0.0, 1.0], [0, 0], [0, 0], None, [True]), 'limited has 1 samples'),
    (([[0.0, 1.0]], [0, 0], [0, 0]), 'one-dimensional'),
])
def test_bad_inputs_raise_naming_problem(args, match):
    with pytest.raises(ValueError, match=match):
        tracking_metrics(*args)


@pytest.mark.parametrize('kw, match', [({'settle_time': -1.0}, 'settle_time'),
                                        ({'hf_cutoff_hz': 0.0}, 'hf_cutoff_hz')])
def test_bad_options(kw, match):
    with pytest.raises(ValueError, match=match):
        tracking_metrics([0.0, 1.0], [0, 0], [0, 0], **kw)


def test_building_blocks_check_inputs():
    with pytest.raises(ValueError, match='u has 1 samples'):
        chattering_tv([0.0, 1.0], [1.0])
    with pytest.raises(ValueError, match='non-decreasing'):
        chattering_hf_rms([1.0, 0.0], [1.0, 1.0])
    with pytest.raises(ValueError, match='t_b must be non-decreasing'):
        align_by_time([0.0], [1.0], [1.0, 0.0], [1.0, 2.0])
    with pytest.raises(ValueError, match='a has 2 samples but t_a has 1'):
        align_by_time([0.0], [1.0, 2.0], [1.0], [1.0])


def test_window_scalar_fast_path_equals_array_path():
    t, r, y, u, lim = _random_run(n=2500)
    a, b = WindowedMetrics(0.7, capacity=8), WindowedMetrics(0.7)
    for k in range(t.size):
        a.add(float(t[k]), float(r[k]), float(y[k]), float(u[k]), bool(lim[k]))
    b.add(t, r, y, u, lim)
    for x, z in zip(a.arrays(), b.arrays(), strict=True):
        np.testing.assert_array_equal(x, z)
    np.testing.assert_allclose(np.array(list(a.compute().to_dict().values()), float),
                               np.array(list(b.compute().to_dict().values()), float), rtol=1e-12)


@pytest.mark.parametrize('bad, match', [((float('nan'), 0.0, 0.0), 't contains'),
                                        ((0.0, 0.0, float('inf')), 'y contains')])
def test_window_scalar_rejects_non_finite(bad, match):
    with pytest.raises(ValueError, match=match):
        WindowedMetrics(1.0).add(*bad)


# ---------------------------------------------------------------- setpoint hold with derivatives
def _random_setpoints(seed, m=300, n=1500):
    """Setpoints at about 200 Hz with jitter, gaps and repeated stamps; samples at about 1 kHz.

    The samples start before the first setpoint and run past the last one.
    """
    rng = np.random.default_rng(seed)
    dt = rng.choice([0.005, 0.005, 0.005, 0.0, 0.05], m) + rng.uniform(-1e-3, 1e-3, m)
    t_sp = np.sort(np.cumsum(np.abs(dt)))
    t_sp[10] = t_sp[9]        # two setpoints with one stamp: the later one wins
    f = rng.uniform(10.0, 150.0, m)
    rate = rng.normal(0.0, 500.0, m)
    accel = rng.normal(0.0, 1e4, m)
    t_b = np.sort(rng.uniform(t_sp[0] - 0.01, t_sp[-1] + 0.1, n))
    t_b[5] = t_sp[20]         # a sample exactly on a setpoint's stamp: age 0
    t_b.sort()
    return t_sp, f, rate, accel, t_b, rng.normal(60.0, 5.0, n)


@pytest.mark.parametrize('seed', [0, 1, 2])
@pytest.mark.parametrize('hold_max', [0.0, 0.002, SETPOINT_HOLD_MAX, 1.0])
def test_hold_setpoint_is_held_setpoint_sample_by_sample(seed, hold_max):
    t_sp, f, rate, accel, t_b, y = _random_setpoints(seed)
    t, r, yk = hold_setpoint(t_sp, f, rate, accel, t_b, y, hold_max=hold_max)
    expected_t, expected_r, expected_y = [], [], []
    for tb, yb in zip(t_b, y, strict=True):
        j = np.flatnonzero(t_sp <= tb)
        if j.size == 0:
            continue              # before the first setpoint: no reference
        j = j[-1]
        ref, _, _ = held_setpoint((f[j], rate[j], accel[j]), tb - t_sp[j], hold_max)
        expected_t.append(tb)
        expected_r.append(ref)
        expected_y.append(yb)
    assert t.size == len(expected_t) < t_b.size
    np.testing.assert_allclose(t, expected_t, rtol=0, atol=0)
    # the same operations in the same order as the controller's: equal to the bit
    np.testing.assert_allclose(r, expected_r, rtol=0, atol=0)
    np.testing.assert_allclose(yk, expected_y, rtol=0, atol=0)


@pytest.mark.parametrize('hold_max, expected', [
    (0.02, [10.0, 11.05, 12.2, 12.2, 12.2]),
    (0.01, [10.0, 11.05, 11.05, 11.05, 11.05]),
    (0.0, [10.0, 10.0, 10.0, 10.0, 10.0]),
    (1.0, [10.0, 11.05, 12.2, 16.25, 610.0]),
])
def test_hold_setpoint_clips_the_age_at_hold_max(hold_max, expected):
    # F = 10 N, 100 N/s, 1000 N/s^2 at t = 0; samples before it are dropped
    t, r, y = hold_setpoint([0.0], [10.0], [100.0], [1000.0], [-0.01, 0.0, 0.01, 0.02, 0.05, 1.0],
                            np.arange(6.0), hold_max=hold_max)
    np.testing.assert_allclose(t, [0.0, 0.01, 0.02, 0.05, 1.0])
    np.testing.assert_allclose(y, [1.0, 2.0, 3.0, 4.0, 5.0])
    np.testing.assert_allclose(r, expected, rtol=1e-12)


def test_hold_setpoint_default_is_the_controllers():
    assert SETPOINT_HOLD_MAX == LoopConfig().setpoint_hold_max == 0.02
    t, r, _ = hold_setpoint([0.0], [10.0], [100.0], [0.0], [0.01, 0.5], [0.0, 0.0])
    np.testing.assert_allclose(r, [11.0, 12.0])


@pytest.mark.parametrize('seed', [0, 3])
@pytest.mark.parametrize('columns', [1, 2])
def test_hold_max_zero_is_align_by_time(seed, columns):
    t_sp, f, rate, accel, t_b, y = _random_setpoints(seed)
    if columns == 2:
        y = np.column_stack((y, -y))
    got = hold_setpoint(t_sp, f, rate, accel, t_b, y, hold_max=0.0)
    old = align_by_time(t_sp, f, t_b, y)
    for a, b in zip(got, old, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=0)
    # refused derivatives do not matter at hold_max 0: exactly the zero-order figures
    rate[::7] = np.nan
    accel[::5] = np.inf
    got = hold_setpoint(t_sp, f, rate, accel, t_b, y, hold_max=0.0, non_finite='refuse')
    for a, b in zip(got, old, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=0)


@pytest.mark.parametrize('hold_max', [0.0, 0.02])
def test_hold_setpoint_on_a_ramp(hold_max):
    """A 500 N/s ramp published at 200 Hz, held onto 1 kHz stamps.

    With the default hold it is the ramp itself; zero-order it lags by rate x age (0..4 ms).
    """
    t_sp = np.arange(200) * 0.005
    t_b = np.arange(1000) * 0.001
    ramp = 40.0 + 500.0 * t_b
    t, r, y = hold_setpoint(t_sp, 40.0 + 500.0 * t_sp, np.full(200, 500.0), np.zeros(200), t_b,
                            ramp, hold_max=hold_max)
    if hold_max:
        np.testing.assert_allclose(r, ramp, atol=1e-9)
    else:
        lag = 500.0 * (t_b - t_sp[np.arange(1000) // 5])
        np.testing.assert_allclose(y - r, lag, atol=1e-9)
        np.testing.assert_allclose(np.max(y - r), 2.0, rtol=1e-9)


@pytest.mark.parametrize('hold_max', [0.0, 0.02])
def test_hold_setpoint_refuses_non_finite_derivatives_like_the_controller(hold_max):
    # three setpoints; the middle one has a NaN rate, which the controller refuses (fault
    # non_finite_setpoint, safe state): the samples held from it get no reference
    t_b = np.arange(15) * 0.001
    args = ([0.0, 0.005, 0.01], [10.0, 12.0, 14.0], [400.0, np.nan, 400.0], [0.0, 0.0, 0.0], t_b,
            t_b)
    with pytest.raises(ValueError, match='rate contains 1 non-finite'):
        hold_setpoint(*args, hold_max=hold_max)
    t, r, _ = hold_setpoint(*args, hold_max=hold_max, non_finite='refuse')
    held = (t >= 0.005) & (t < 0.01 - 1e-12)
    assert held.sum() == 5
    if hold_max:
        assert np.all(np.isnan(r[held]))
        np.testing.assert_allclose(r[~held], 10.0 + 400.0 * t[~held], rtol=1e-12)  # the ramp
    else:   # the derivatives are not used at hold_max 0: zero-order, the NaN does not matter
        np.testing.assert_allclose(r, np.where(t < 0.005, 10.0, np.where(held, 12.0, 14.0)))


def test_hold_setpoint_passes_a_non_finite_force_through():
    t, r, _ = hold_setpoint([0.0, 1.0], [np.nan, 5.0], [0.0, 1.0], [0.0, 0.0], [0.5, 1.01],
                            [0.0, 0.0])
    assert math.isnan(r[0])
    np.testing.assert_allclose(r[1], 5.01)


@pytest.mark.parametrize('kw, match', [
    ({'force': [1.0]}, 'force has 1 samples but t_setpoint has 2'),
    ({'rate': [1.0, 2.0, 3.0]}, 'rate has 3 samples but t_setpoint has 2'),
    ({'accel': [0.0]}, 'accel has 1 samples but t_setpoint has 2'),
    ({'b': [1.0]}, 'b has 1 samples but t_b has 3'),
    ({'rate': [0.0, float('nan')]}, r'rate contains 1 non-finite value\(s\)'),
    ({'accel': [float('inf'), float('-inf')]}, r'accel contains 2 non-finite value\(s\)'),
    ({'rate': [[0.0, 1.0]]}, 'rate must be one-dimensional'),
    ({'hold_max': -0.001}, r'hold_max must be finite and >= 0 \[s\], got -0.001'),
    ({'hold_max': float('nan')}, 'hold_max must be finite and >= 0'),
    ({'hold_max': 'long'}, 'hold_max must be a number'),
    ({'non_finite': 'ignore'}, "non_finite must be 'raise' or 'refuse', got 'ignore'"),
    ({'t_setpoint': [1.0, 0.0]}, 't_setpoint must be non-decreasing'),
    ({'t_setpoint': [0.0, float('nan')]}, 't_setpoint contains 1 non-finite'),
    ({'t_b': [0.0, 2.0, 1.0]}, 't_b must be non-decreasing'),
])
def test_hold_setpoint_bad_input_names_the_problem(kw, match):
    args = {'t_setpoint': [0.0, 1.0], 'force': [1.0, 2.0], 'rate': [0.0, 1.0],
            'accel': [0.0, 0.0], 't_b': [0.0, 0.5, 1.5], 'b': [1.0, 2.0, 3.0]}
    extra = {k: kw.pop(k) for k in ('hold_max', 'non_finite') if k in kw}
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        hold_setpoint(*args.values(), **extra)
