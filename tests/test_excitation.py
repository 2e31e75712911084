"""Tests of the commissioning excitation profile and its setpoint_generator mode (ROS-free)."""

import numpy as np
import pytest

from flap_force_control.excitation import ExcitationProfile
from flap_force_control.setpoint_runner import SPECS, SetpointRunner, build

KINDS = ('prbs', 'chirp')


def _values(**over):
    v = {s.name: s.default for s in SPECS}
    v.update(over)
    return v


@pytest.mark.parametrize('kind', KINDS)
def test_within_band_of_forces_and_preload_outside(kind):
    p = ExcitationProfile(kind=kind, preload=50.0, amplitude=20.0, duration=20.0, start_time=2.0)
    t = np.arange(0.0, 25.0, 1e-3)
    F, dF, ddF = p.evaluate(t)
    assert F.min() >= 30.0 - 1e-9 and F.max() <= 70.0 + 1e-9
    outside = (t < 2.0) | (t > 22.0)
    np.testing.assert_allclose(F[outside], 50.0, atol=1e-9)
    np.testing.assert_allclose(dF[outside], 0.0, atol=1e-9)
    # it does excite: the force spans most of the band
    assert F.max() - F.min() > 0.8 * 40.0


@pytest.mark.parametrize('kind', KINDS)
def test_derivatives_match_finite_differences(kind):
    p = ExcitationProfile(kind=kind, duration=10.0, f_lo=0.5, f_hi=4.0)
    h = 1e-5
    t = np.linspace(0.0, 10.0, 4001)
    F, dF, ddF = p.evaluate(t)
    Fp, dFp, _ = p.evaluate(t + h)
    Fm, dFm, _ = p.evaluate(t - h)
    np.testing.assert_allclose(dF, (Fp - Fm) / (2 * h), atol=1e-3 * np.abs(dF).max())
    np.testing.assert_allclose(ddF, (dFp - dFm) / (2 * h), atol=1e-3 * np.abs(ddF).max())
    # continuous force: no sample-to-sample jump larger than the rate bound allows
    tt = np.arange(-1.0, 11.0, 1e-4)
    FF = p.evaluate(tt)[0]
    assert np.abs(np.diff(FF)).max() <= np.abs(dF).max() * 1e-4 * 1.01 + 1e-9


def test_prbs_is_deterministic_per_seed_and_multilevel():
    a = ExcitationProfile(seed=3)
    b = ExcitationProfile(seed=3)
    c = ExcitationProfile(seed=4)
    t = np.arange(0.0, 30.0, 0.01)
    np.testing.assert_array_equal(a.evaluate(t)[0], b.evaluate(t)[0])
    assert np.abs(a.evaluate(t)[0] - c.evaluate(t)[0]).max() > 5.0
    levels = a._levels[1:-1]
    assert len(np.unique(np.round(levels, 6))) == len(levels) >= 20
    assert np.abs(np.diff(a._levels)).min() >= 0.25 * a.amplitude - 1e-9
    holds = np.diff(a._switch)
    assert holds.min() >= 0.5 / a.f_hi - 1e-9
    assert holds.max() <= 0.5 / a.f_lo + 1e-9
    # short and long holds both present (band covered)
    assert holds.min() < 0.25 and holds.max() > 1.0


def test_chirp_sweeps_the_band():
    p = ExcitationProfile(kind='chirp', f_lo=0.5, f_hi=8.0, duration=20.0, amplitude=10.0)
    t = np.arange(0.0, 20.0, 1e-3)
    F = p.evaluate(t)[0] - p.preload
    crossings = t[1:][np.diff(np.sign(F)) != 0]
    gaps = np.diff(crossings)
    # half periods from about 1/(2 f_lo) near the start to 1/(2 f_hi) near the end
    assert gaps[:3].max() > 0.6 and gaps[-5:].min() < 0.08


@pytest.mark.parametrize('field, value, match', [
    ('kind', 'noise', 'kind must be one of'),
    ('amplitude', 70.0, 'stay in contact'),
    ('amplitude', -1.0, 'amplitude must be >= 0'),
    ('f_lo', 0.0, 'band'),
    ('f_hi', 0.1, 'band'),
    ('f_hi', 80.0, 'band'),
    ('duration', 2.0, 'at least one period'),
    ('seed', -1, 'seed must be an integer'),
    ('seed', 1.5, 'seed must be an integer'),
    ('preload', float('nan'), 'NaN'),
])
def test_bad_values_refused_with_reason(field, value, match):
    with pytest.raises(ValueError, match=match):
        ExcitationProfile(**{field: value})


def test_generator_mode_runs_the_profile_after_the_start_delay():
    v = _values(mode='excitation', start_delay=1.0, **{'excitation.kind': 'chirp',
                                                       'excitation.duration': 10.0,
                                                       'excitation.preload': 40.0,
                                                       'excitation.amplitude': 15.0})
    b = build(v)
    prof = b.profiles['excitation']
    assert prof == ExcitationProfile(kind='chirp', preload=40.0, amplitude=15.0, duration=10.0,
                                     start_time=1.0)
    r = SetpointRunner(b.config, b.profiles, b.path_setpoint)
    r.restart(100.0)
    t = 100.0 + np.arange(0.0, 12.0, 0.005)
    out = np.array([r.step(x)[0][:3] for x in t], dtype=float)
    ref = np.stack(prof.evaluate(t - 100.0), axis=1)
    np.testing.assert_allclose(out, ref, atol=1e-9)


def test_generator_refuses_a_bad_excitation():
    with pytest.raises(ValueError, match='stay in contact'):
        build(_values(mode='excitation', **{'excitation.amplitude': 80.0}))
