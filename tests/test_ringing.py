"""The ringing detector (ROS-free): an oscillation at a steady setpoint is named, nothing else."""
from __future__ import annotations

import math

import numpy as np
import pytest

from flap_force_control.ringing import RingingDetector


def _feed(det, seconds, rate, reference, error, seed=0):
    rng = np.random.default_rng(seed)
    for k in range(int(seconds * rate)):
        t = k / rate
        r = reference(t)
        det.add(t, r, r + error(t) + rng.normal(0.0, 0.1))


@pytest.mark.parametrize('hz, amplitude', [(25.0, 3.0), (8.0, 2.0), (60.0, 1.6)])
def test_an_oscillation_at_a_hold_is_ringing_with_its_frequency(hz, amplitude):
    det = RingingDetector()
    _feed(det, 3.0, 500.0, lambda t: 40.0, lambda t: amplitude * math.sin(2 * math.pi * hz * t))
    assert det.ringing and det.windows == 1   # the first has no window before, the third is open
    np.testing.assert_allclose(det.rms, amplitude / math.sqrt(2), rtol=0.05)
    assert abs(det.frequency - hz) <= 0.05 * hz + 0.5   # crossings per window: +-1 of 2 hz


@pytest.mark.parametrize('label, reference, error', [
    ('noise and a good hold', lambda t: 40.0, lambda t: 0.15 * math.sin(2 * math.pi * 3 * t)),
    ('a steady offset (a force ceiling)', lambda t: 130.0, lambda t: -8.0),
    ('a slow drift of 0.8 N over the window', lambda t: 40.0, lambda t: 0.8 * (t % 1.0)),
])
def test_a_good_hold_or_an_offset_is_not_ringing(label, reference, error):
    det = RingingDetector()
    _feed(det, 4.0, 500.0, reference, error)
    assert det.windows == 2 and not det.ringing, (label, det.rms)
    assert det.rms < 0.5


def test_a_moving_setpoint_is_not_judged_and_clears_the_verdict():
    det = RingingDetector()
    _feed(det, 3.0, 500.0, lambda t: 40.0, lambda t: 3.0 * math.sin(2 * math.pi * 20 * t))
    assert det.ringing and det.windows == 1
    rms = det.rms
    # a sine setpoint with a large tracking error: not judged (the path's job is the metrics'),
    # and no claim either way: the verdict is cleared, the last judged figures kept
    det2 = RingingDetector()
    for k in range(int(3.0 * 500)):
        t = k / 500.0
        det2.add(t, 40.0, 40.0 + 3.0 * math.sin(2 * math.pi * 20 * t))
    for k in range(int(3.0 * 500), int(6.0 * 500)):
        t = k / 500.0
        r = 70.0 + 60.0 * math.sin(math.pi * t)
        det2.add(t, r, r + 2.0 * math.sin(2 * math.pi * 5 * t))
    assert det2.windows == 2 and not det2.ringing and det2.rms > 1.0
    # leaving tracking clears it too; a calm hold then judges afresh
    det.restart()
    assert not det.ringing and det.rms == rms
    _feed(det, 3.0, 500.0, lambda t: 40.0, lambda t: 0.0)
    assert not det.ringing and det.windows == 2


def test_the_settling_after_a_setpoint_step_is_not_ringing():
    """A 20 N step at the end of a window: the next window holds the whole transient."""
    det = RingingDetector()
    rate = 500.0
    for k in range(int(5.0 * rate)):
        t = k / rate
        r = 40.0 if t < 0.998 else 60.0
        e = 0.0 if t < 0.998 else -20.0 * math.exp(-(t - 0.998) / 0.02)   # settles in ~0.1 s
        det.add(t, r, r + e)
    # 1-2 s (the transient) is not judged, its window before held the step; 2-3 and 3-4 s: calm
    assert not det.ringing and det.windows == 2, det.rms


def test_non_finite_samples_are_ignored_and_short_windows_dropped():
    det = RingingDetector(min_samples=20)
    for k in range(1100):
        t = k / 500.0
        det.add(t, 40.0, math.nan if k % 2 else 40.0 + 3.0 * (-1) ** (k // 2))
    assert det.windows == 1 and det.ringing
    short = RingingDetector(window=1.0, min_samples=20)
    for k in range(30):   # 10 samples per second: windows too thin to judge
        short.add(k / 10.0, 40.0, 45.0 if k % 2 else 35.0)
    assert short.windows == 0 and not short.ringing and math.isnan(short.rms)


@pytest.mark.parametrize('kw, match', [
    ({'window': 0.0}, 'window'), ({'threshold': -1.0}, 'threshold'),
    ({'threshold': math.inf}, 'threshold'), ({'steady_band': -0.1}, 'steady_band'),
    ({'min_samples': 1}, 'min_samples'), ({'min_samples': 2.5}, 'min_samples'),
])
def test_bad_settings_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        RingingDetector(**kw)
