"""AFSMC on long holds: the sigma-modification keeps the adaptive parameters from drifting.

Without a leak the sensor noise drives ``theta_g`` down (``|s|`` in steady state, 15-25 N/s from
0.1 N RMS noise, is above the dead zone), the law's effective gain ``1/g_hat`` grows, and after
about a minute at 1 kHz (20 s at the 2.6 ms period a Modbus module carries) the loop oscillates
with several N of error. Measured (offline harness, nominal plant, 40 N hold, seed 0): sigma 0,
g_hat 256e3 -> 80e3 N/(s^2 V) in 60 s, 240 s hold mean |e| 0.13 / 11.6 / 15.5 / 18.3 N by quarter;
sigma 0.3 1/s, g_hat 254e3 at 240 s, 0.09-0.11 N throughout; the default is 1 1/s (0.3 did not hold
the whole suite on 2 cores live). docs/controllers.md.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from flap_force_control.controllers import AFSMCConfig
from flap_force_control.harness import Experiment, run_controller

HOLD = Experiment(name='hold', kind='step', amplitude=40.0, duration=60.0)


def _hold(config, dt, delay, duration):
    from flap_force_sim.params import PlantParams

    exp = HOLD.replace(duration=duration)
    r = run_controller('afsmc', config, PlantParams(sensor_rate=1.0 / dt), exp, seed=0, dt=dt,
                       delay=delay)
    g = r.g_hat[:, 0]
    e = np.abs(r.measured - r.reference)[:, 0]
    k = int(round(1.0 / dt))          # samples per second
    return g[k], g[-1], float(e[-10 * k:].mean())


@pytest.mark.parametrize('dt, delay, duration', [(1e-3, 7e-4, 60.0), (2.6e-3, 2.6e-3, 40.0)])
def test_default_law_holds_its_parameters_and_its_error_on_a_long_hold(dt, delay, duration):
    g1, g_end, e_last = _hold(AFSMCConfig(), dt, delay, duration)
    assert g_end > 0.9 * g1, f'g_hat drifted from {g1:.0f} to {g_end:.0f}'
    assert e_last < 0.2, f'mean |e| over the last 10 s {e_last:.3f} N'


def test_without_the_leak_the_same_hold_drifts():
    """The evidence that sigma holds it: with sigma 0 the 400 Hz hold drifts and oscillates.

    With the gains as configured (the loop-delay schedule off): the harness's ``D`` is 5.2 ms
    here, so the schedule would scale r1 and r2 by 0.59 and slow the drift (measured: g_hat
    259e3 -> 157e3 N/(s^2 V) in 40 s, 0.61x, instead of below 0.6x).
    """
    g1, g_end, e_last = _hold(AFSMCConfig(sigma=0.0, delay_reference=math.inf), 2.6e-3, 2.6e-3,
                              40.0)
    assert g_end < 0.6 * g1
    assert e_last > 1.0
