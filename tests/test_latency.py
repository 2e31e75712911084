"""Timing statistics of the force loop: latency window, command counters, loop-delay estimate."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flap_force_control.latency import LatencyWindow, LoopDelayEstimate, LoopStats


def test_percentiles_match_numpy_and_the_window_slides():
    rng = np.random.default_rng(1)
    w = LatencyWindow(100)
    assert len(w) == 0 and math.isnan(w.percentile(50.0)) and math.isnan(w.max())
    data = rng.exponential(1e-3, 250)
    for k, x in enumerate(data):
        w.add(float(x))
        if k in (0, 1, 57, 99):   # filling
            ref = data[:k + 1]
            assert w.percentiles((0.0, 50.0, 99.0, 100.0)) == pytest.approx(
                np.percentile(ref, [0.0, 50.0, 99.0, 100.0]), rel=1e-12)
    assert len(w) == 100 and w.total == 250
    last = data[-100:]
    assert w.values() == pytest.approx(list(last))         # oldest first, after wrapping
    assert w.percentile(50.0) == pytest.approx(np.percentile(last, 50.0), rel=1e-12)
    assert w.percentile(99.0) == pytest.approx(np.percentile(last, 99.0), rel=1e-12)
    assert w.max() == pytest.approx(last.max())
    w.clear()
    assert len(w) == 0 and w.values() == [] and math.isnan(w.percentile(99.0))


def test_window_refuses_bad_sizes_and_percentiles():
    for bad in (0, -1, 2.0, True):
        with pytest.raises(ValueError, match='size'):
            LatencyWindow(bad)
    w = LatencyWindow(3)
    w.add(1.0)
    with pytest.raises(ValueError, match='percentile'):
        w.percentile(101.0)


def test_loop_stats_count_late_commands_and_overruns_and_report():
    period = 1e-3
    s = LoopStats(period, window=10)
    t = 0.0
    for gap in (0.0, 1.0, 1.4, 1.6, 1.0, 2.5, 1.0):   # in periods
        t += gap * period
        s.command(t, 0.2e-3)
    s.command(t + period, None)                         # a watchdog command: no latency
    s.samples_in = 7
    r = s.report()
    assert (r['samples_in'], r['commands_out'], r['late_commands'], r['overruns']) == (7, 8, 2, 1)
    assert r['max_period_s'] == pytest.approx(2.5e-3)
    assert r['latency_window'] == 7
    assert r['latency_p50_ms'] == pytest.approx(0.2) and r['latency_max_ms'] == pytest.approx(0.2)
    assert set(r) >= {'latency_p50_ms', 'latency_p99_ms', 'latency_max_ms', 'late_commands',
                      'samples_in', 'commands_out'}
    assert s.report()['max_period_s'] == 0.0            # the largest gap since the last report
    empty = LoopStats(period).report()
    assert empty['commands_out'] == 0 and math.isnan(empty['latency_p99_ms'])
    with pytest.raises(ValueError, match='period'):
        LoopStats(0.0)


@pytest.mark.parametrize('latency, interval', [(1.2e-3, 2e-3), (3e-3, 4e-3), (0.3e-3, 1e-3)])
def test_delay_estimate_of_a_regular_loop_is_latency_plus_interval(latency, interval):
    est = LoopDelayEstimate(period=interval)
    assert est.delay is None
    est.add(latency, interval)
    assert est.delay == pytest.approx(latency + interval, rel=1e-12)   # the first step sets it
    for _ in range(100):
        est.add(latency, interval)
    assert est.delay == pytest.approx(latency + interval, rel=1e-12)


def test_delay_estimate_weighs_irregular_intervals_by_their_length():
    """Alternating 1 and 5 ms: mean 3 ms, but an instant falls in a 5 ms gap 5/6 of the time."""
    est = LoopDelayEstimate(period=2e-3, tau=0.5)
    for k in range(20000):
        est.add(1e-3, 1e-3 if k % 2 else 5e-3)
    assert est.delay == pytest.approx(1e-3 + (1e-6 + 25e-6) / 6e-3, rel=2e-3)   # 1 + 4.33 ms


def test_delay_estimate_follows_a_change_within_its_averaging_time_and_caps_gaps():
    est = LoopDelayEstimate(period=2e-3, tau=0.5, cap=0.05)
    for _ in range(1000):
        est.add(1e-3, 2e-3)
    for _ in range(250):   # 0.5 s of a slower module: 1 - 1/e of the way
        est.add(4e-3, 2e-3)
    assert est.delay == pytest.approx(3e-3 + 3e-3 * (1 - math.exp(-1.0)), rel=1e-3)
    before = est.delay
    est.add(10.0, 10.0)   # one stall: counted as 50 ms, not 10 s
    assert before < est.delay < 0.02   # uncapped, the 10 s interval alone would give about 9.5 s
    for bad in ((math.nan, 2e-3), (1e-3, math.nan), (-1e-3, 2e-3), (1e-3, 0.0)):
        d = est.delay
        est.add(*bad)
        assert est.delay == d   # ignored
    for kw in ({'period': 0.0}, {'period': 1e-3, 'tau': -1.0}, {'period': 1e-3, 'cap': math.inf}):
        with pytest.raises(ValueError, match='must be a finite number > 0'):
            LoopDelayEstimate(**kw)


def test_recording_is_cheap():
    """The hot-path calls stay in the microsecond range (no allocation, no numpy)."""
    import time
    s = LoopStats(1e-3, 2000)
    n = 20000
    t0 = time.perf_counter()
    for k in range(n):
        s.command(k * 1e-3, 1e-4)
    per_call = (time.perf_counter() - t0) / n
    assert per_call < 20e-6, per_call   # about 0.3 us here; generous for a loaded machine
    t0 = time.perf_counter()
    s.report()
    assert time.perf_counter() - t0 < 0.05
