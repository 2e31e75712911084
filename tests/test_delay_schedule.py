"""AFSMC's loop-delay schedule (``delay_reference``, ``set_loop_delay``) and the harness's use.

With the loop's sample-to-actuation delay ``D`` above ``D_ref``, ``lambda = D_ref / D`` scales the
observer bandwidth by ``lambda`` and ``r1``, ``r2`` by ``lambda^2``; the scheduled controller
must then act exactly as one configured with the scaled gains, keep its state, and hold a force
where the unscheduled default rings (offline, a constant 8 ms delay at 500 Hz).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flap_force_control.controllers import make_controller
from flap_force_control.controllers.afsmc import AFSMCConfig, AFSMCController
from flap_force_control.harness import Experiment, nominal_model, run_controller
from flap_force_control.tools.reproduce_paper import DEADBAND, GAINS, RATE_FILTER

HOLD = Experiment(name='hold40', kind='step', amplitude=40.0, duration=3.0)


def _drive(ctrl, steps=400, h=2e-3, seed=0, n=None):
    """Feed a noisy sine-like force and reference; return the commands."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(steps):
        t = k * h
        x = 60.0 + 20.0 * math.sin(3.0 * t) + rng.normal(0.0, 0.3, size=n)
        dx = 60.0 * math.cos(3.0 * t) + rng.normal(0.0, 20.0, size=n)
        xd, dxd, ddxd = 60.0 + 21.0 * math.sin(3.0 * t), 63.0 * math.cos(3.0 * t), \
            -189.0 * math.sin(3.0 * t)
        if n is None:
            x, dx = float(x), float(dx)
        out.append(np.array(ctrl.update(x, dx, xd, dxd, ddxd, h).command, dtype=float))
    return np.array(out)


@pytest.mark.parametrize('delay, scale', [(1e-3, 1.0), (4e-3, 1.0), (8e-3, 0.5), (20e-3, 0.2)])
def test_scale_is_the_reference_over_the_delay_capped_at_one(delay, scale):
    ctrl = make_controller('afsmc', AFSMCConfig(), nominal_model(), deadband=DEADBAND)
    assert ctrl.delay_scale == 1.0 and ctrl.loop_delay is None
    assert ctrl.set_loop_delay(delay) == pytest.approx(scale)
    assert ctrl.delay_scale == pytest.approx(scale) and ctrl.loop_delay == delay


@pytest.mark.parametrize('backend', ['numba', 'numpy'])
@pytest.mark.parametrize('delay', [6e-3, 12e-3])
def test_scheduled_controller_acts_as_one_configured_with_the_scaled_gains(delay, backend):
    base = AFSMCConfig()
    lam = base.delay_reference / delay
    scaled = dataclasses.replace(base, observer_bandwidth=base.observer_bandwidth * lam,
                                 r1=base.r1 * lam ** 2, r2=base.r2 * lam ** 2,
                                 delay_reference=math.inf)
    a = AFSMCController(base, nominal_model(), deadband=DEADBAND, backend=backend)
    a.set_loop_delay(delay)
    b = AFSMCController(scaled, nominal_model(), deadband=DEADBAND, backend=backend)
    plain = AFSMCController(base, nominal_model(), deadband=DEADBAND, backend=backend)
    ua, ub, up = _drive(a), _drive(b), _drive(plain)
    np.testing.assert_allclose(ua, ub, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.theta_f, b.theta_f, rtol=1e-12)
    assert np.max(np.abs(ua - up)) > 1e-3   # and the schedule did change something


def test_batch_mode_is_scheduled_alike():
    base = AFSMCConfig()
    a = make_controller('afsmc', base, nominal_model(), deadband=DEADBAND, batch=3)
    s = AFSMCController(base, nominal_model(), deadband=DEADBAND, backend='numpy')
    a.set_loop_delay(10e-3)
    s.set_loop_delay(10e-3)
    ua = _drive(a, n=3)
    rng = np.random.default_rng(0)
    # the scalar controller on plant 0's inputs (same draws as the batch's first column)
    ref = []
    for k in range(400):
        t = k * 2e-3
        x = 60.0 + 20.0 * math.sin(3.0 * t) + rng.normal(0.0, 0.3, size=3)
        dx = 60.0 * math.cos(3.0 * t) + rng.normal(0.0, 20.0, size=3)
        ref.append(s.update(float(x[0]), float(dx[0]), 60.0 + 21.0 * math.sin(3.0 * t),
                            63.0 * math.cos(3.0 * t), -189.0 * math.sin(3.0 * t), 2e-3).command)
    np.testing.assert_allclose(ua[:, 0], ref, rtol=1e-9, atol=1e-9)


def test_a_delay_within_the_reference_changes_nothing_and_the_state_is_kept():
    base = AFSMCConfig()
    a = make_controller('afsmc', base, nominal_model(), deadband=DEADBAND)
    off = make_controller('afsmc', dataclasses.replace(base, delay_reference=math.inf),
                          nominal_model(), deadband=DEADBAND)
    a.set_loop_delay(3e-3)
    off.set_loop_delay(3e-3)
    assert off.delay_scale == 1.0
    np.testing.assert_array_equal(_drive(a), _drive(off))
    learned = a.theta_f.copy()
    z = (a.z1, a.z2, a.z3)
    a.set_loop_delay(40e-3)   # a slow loop from here on: the gains change, the state does not
    np.testing.assert_array_equal(a.theta_f, learned)
    assert (a.z1, a.z2, a.z3) == z
    a.set_loop_delay(2e-3)    # and back
    assert a.delay_scale == 1.0


@pytest.mark.parametrize('bad', [0.0, -1e-3, math.nan, math.inf])
def test_set_loop_delay_refuses_a_delay_that_is_not_finite_and_positive(bad):
    ctrl = make_controller('afsmc', AFSMCConfig(), nominal_model(), deadband=DEADBAND)
    with pytest.raises(ValueError, match='loop delay must be a finite number > 0'):
        ctrl.set_loop_delay(bad)
    assert ctrl.delay_scale == 1.0


@pytest.mark.parametrize('bad', [0.0, -1e-3, math.nan, True])
def test_validate_refuses_a_delay_reference_that_is_not_positive(bad):
    with pytest.raises(ValueError, match='delay_reference must be > 0'):
        AFSMCConfig(delay_reference=bad)
    assert AFSMCConfig(delay_reference=math.inf).validate() is None


def test_harness_gives_the_delay_and_the_schedule_holds_where_the_default_rang():
    """500 Hz, a constant 8 ms sample-to-command delay, 40 N held (mean |e| after 1 s).

    Measured when written: 0.113 N scheduled (D = 10 ms, scale 0.4), 1.945 N without.
    """
    kw = dict(nominal=nominal_model(), deadband=DEADBAND, rate_filter=RATE_FILTER, dt=2e-3,
              delay=8e-3)

    def held(cfg):
        r = run_controller('afsmc', cfg, experiment=HOLD, **kw)
        e = np.abs(r.measured[:, 0] - r.reference[:, 0])
        return float(e[r.t >= 1.0].mean())

    scheduled = held(GAINS['afsmc'])
    unscheduled = held(dataclasses.replace(GAINS['afsmc'], delay_reference=math.inf))
    assert scheduled < 0.3, scheduled
    assert unscheduled > 1.0, unscheduled


def test_no_delay_leaves_the_offline_figures_unchanged():
    """At the paper's 1 kHz without delay the harness gives D = 1 ms: the gains as configured."""
    cfg = GAINS['afsmc']
    a = run_controller('afsmc', cfg, experiment=HOLD, nominal=nominal_model(), deadband=DEADBAND,
                       rate_filter=RATE_FILTER)
    b = run_controller('afsmc', dataclasses.replace(cfg, delay_reference=math.inf),
                       experiment=HOLD, nominal=nominal_model(), deadband=DEADBAND,
                       rate_filter=RATE_FILTER)
    np.testing.assert_array_equal(a.command, b.command)


def test_node_parameter_spec():
    from flap_force_control.controller_specs import groups
    (spec,) = [s for s in groups()['afsmc'] if s.name == 'afsmc.delay_reference']
    assert spec.default == AFSMCConfig().delay_reference == 4.0e-3
    assert spec.unit == 's' and spec.allow_inf and 'inf: off' in spec.description
