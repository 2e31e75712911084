"""The compiled (numba) backend of PneumaticPlant against the Python reference paths.

Same equations, same operation order: the numba kernels must follow the scalar Python kernel
(one plant) and the numpy batch (several plants) to rounding, through contact, lift-off and
every run-time setter. The kernels are compiled with cache=True, so only the first run on a
machine pays the compile (about 10 s).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from flap_force_sim import plant as plant_mod
from flap_force_sim.params import PlantParams
from flap_force_sim.plant import PneumaticPlant

RTOL = 1e-10
#: a return spring pulls the slide back, so full exhaust lifts the wheel off the surface
SPRING = dict(return_spring_preload=25.0, return_spring_rate=300.0)
#: working scale of each state component (valve area, pressure, position, velocity, bristle,
#: sensor filter): states are compared in these units, with an absolute floor of 1e-10 of
#: the scale for values crossing zero
SCALE = np.array([1e-7, 1e5, 1e-2, 1e-2, 1e-6, 1e2])


def command(k: int) -> float:
    """Valve voltage [V] of period k: press, exhaust hard enough to lift off, press again."""
    t = k * 1e-3
    if 0.12 <= t < 0.18:
        return 0.5                       # full exhaust: the wheel leaves the surface
    return 5.0 + 1.5 * math.sin(2 * math.pi * 6 * t) + 0.3 * math.sin(2 * math.pi * 41 * t)


def run(plant: PneumaticPlant, steps: int, events: dict):
    """Step ``plant`` with :func:`command`, applying ``events[k](plant)`` before period k.

    Returns (true force, sensor force, state) histories.
    """
    F, Y, S = [], [], []
    for k in range(steps):
        if k in events:
            events[k](plant)
        plant.step(command(k), 1e-3)
        F.append(plant.true_force)
        Y.append(plant.measure().force)
        S.append(plant.state)
    return np.array(F), np.array(Y), np.array(S)


def setters(n: int) -> dict:
    """Run-time changes at fixed periods (array values for a batch of n > 1)."""
    def v(*vals):
        return vals[0] if n == 1 else np.array([vals[i % len(vals)] for i in range(n)])
    return {
        40: lambda p: p.set_curvature_radius(v(0.03, -0.08, math.inf)),
        70: lambda p: p.set_tilt_angle(v(1.4, 1.2)),
        90: lambda p: p.set_supply_pressure(v(5.5e5, 6.5e5)),
        110: lambda p: p.set_waviness(amplitude=v(2e-5, 5e-5), wavelength=v(0.01, 0.02),
                                      feed_speed=v(0.05, 0.1)),
        150: lambda p: p.set_wear(rate=v(1e-5, 3e-5)),
        230: lambda p: p.set_curvature_radius(v(0.05, 0.04)),
        260: lambda p: p.set_wear(wear=v(1e-5, 0.0)),
    }


def assert_states_close(a, b):
    np.testing.assert_allclose(a / SCALE, b / SCALE, rtol=RTOL, atol=1e-10)


def test_one_plant_numba_follows_the_scalar_python_kernel():
    p = PlantParams(sensor_noise_rms=0.05, p_supply_ripple=5e3, p_supply_ripple_freq=30.0,
                    **SPRING)
    ref = PneumaticPlant(p, seed=4, backend='python')
    nb = PneumaticPlant(p, seed=4, backend='numba')
    assert (ref.backend, nb.backend) == ('python', 'numba')
    for pl in (ref, nb):
        pl.reset(force=40.0, seed=4)
    Fr, Yr, Sr = run(ref, 320, setters(1))
    Fn, Yn, Sn = run(nb, 320, setters(1))
    # the run must exercise contact and lift-off, else the comparison proves little
    assert Fr.max() > 20.0 and np.any(Fr[110:200] == 0.0) and Fr[-1] > 1.0
    np.testing.assert_allclose(Fn, Fr, rtol=RTOL, atol=1e-9)
    np.testing.assert_allclose(Yn, Yr, rtol=RTOL, atol=1e-9)
    assert_states_close(Sn, Sr)
    np.testing.assert_allclose(nb.wear, ref.wear, rtol=RTOL)


def test_batch_numba_follows_the_numpy_batch_with_different_parameters():
    base = PlantParams(sensor_noise_rms=0.0, **SPRING)
    plist = [base,
             base.replace(mass=base.mass * 1.2, curvature_radius=0.04),
             base.replace(p_supply=5.8e5, p_supply_ripple=8e3, p_supply_ripple_freq=25.0,
                          friction_coulomb=base.friction_coulomb * 1.3),
             base.replace(dead_volume=base.dead_volume * 0.8, valve_tau=base.valve_tau * 1.3,
                          contact={'E_bundle': base.contact.E_bundle * 0.7})]
    ref = PneumaticPlant(plist, seed=2, backend='python')
    nb = PneumaticPlant(plist, seed=2, backend='numba')
    for pl in (ref, nb):
        pl.reset(force=np.array([40.0, 30.0, 50.0, 20.0]))
    Fr, Yr, Sr = run(ref, 300, setters(4))
    Fn, Yn, Sn = run(nb, 300, setters(4))
    assert np.all(Fr.max(axis=0) > 20.0) and np.all(np.any(Fr[110:260] == 0.0, axis=0))
    np.testing.assert_allclose(Fn, Fr, rtol=RTOL, atol=1e-9)
    np.testing.assert_allclose(Yn, Yr, rtol=RTOL, atol=1e-9)
    assert_states_close(Sn, Sr)


def test_batch_of_one_parameter_set_equals_single_numba_plants():
    p = PlantParams(sensor_noise_rms=0.0)
    batch = PneumaticPlant([p, p.replace(curvature_radius=0.05)], backend='numba')
    one = PneumaticPlant(p.replace(curvature_radius=0.05), backend='numba')
    for pl in (batch, one):
        pl.reset(force=30.0)
    for k in range(150):
        batch.step(command(k), 1e-3)
        one.step(command(k), 1e-3)
    assert_states_close(batch.state[1], one.state[0])


def test_auto_backend_choice(monkeypatch):
    assert PneumaticPlant(PlantParams()).backend == 'python'
    assert PneumaticPlant([PlantParams()] * 2).backend == 'numba'
    monkeypatch.setattr(plant_mod, 'numba_available', lambda: False)
    assert PneumaticPlant([PlantParams()] * 2).backend == 'python'


def test_numba_backend_without_numba_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(plant_mod, 'numba_available', lambda: False)
    with pytest.raises(ImportError, match="backend='numba' needs the numba package"):
        PneumaticPlant(PlantParams(), backend='numba')


@pytest.mark.parametrize('bad', ['Numba', 'jit', '', None])
def test_unknown_backend_is_rejected_by_name(bad):
    with pytest.raises(ValueError, match="backend must be one of 'auto', 'python', 'numba'"):
        PneumaticPlant(PlantParams(), backend=bad)


@pytest.mark.parametrize('n', [1, 3])
def test_numba_reports_a_non_finite_state(n):
    plant = PneumaticPlant([PlantParams()] * n, backend='numba')
    x = plant.state
    x[-1, 1] = np.nan  # chamber pressure of the last plant
    plant.state = x
    with pytest.raises(FloatingPointError, match='non-finite'):
        plant.step(5.5, 1e-3)


def test_numba_true_force_uses_current_settings():
    p = PlantParams(sensor_noise_rms=0.0)
    ref = PneumaticPlant(p, backend='python')
    nb = PneumaticPlant(p, backend='numba')
    for pl in (ref, nb):
        pl.reset(force=50.0)
        pl.step(5.3, 1e-3)
        pl.set_curvature_radius(0.03)   # changes the contact law without a step
        pl.set_wear(wear=2e-6)
    np.testing.assert_allclose(nb.true_force, ref.true_force, rtol=RTOL)
    assert nb.true_force[0] > 1.0


def test_kernel_columns_follow_the_field_list_the_equations_unpack():
    from flap_force_sim import _plant_numba as nb
    from flap_force_sim import equations
    assert nb.FIELDS is equations.FIELDS and len(equations.COEFFS) == len(nb.FIELDS)
    plant = PneumaticPlant([PlantParams(), PlantParams(mass=4.0)], backend='numba')
    C = nb.pack(plant._c, plant.n)
    for j, name in enumerate(nb.FIELDS):
        np.testing.assert_array_equal(C[:, j], getattr(plant._c, name))


@pytest.mark.parametrize('backend', ['numba', 'python'])
@pytest.mark.parametrize('rate, dt',
                         [(1000.0, 1e-3), (2500.0, 1e-3), (1000.0, 4e-4), (300.0, 1e-3)])
def test_run_profile_equals_the_step_loop_to_the_bit(backend, rate, dt):
    """Check that run_profile plays the profile as repeated step().

    The same sample instants (also when the sensor rate and the period do not divide), the same
    noise draws (force and pressure), the same final state; through contact loss (the
    full-exhaust part of the command).
    """
    p = PlantParams().replace(sensor_rate=rate, pressure_noise_rms=200.0, **SPRING)
    steps = int(round(0.25 / dt))
    u = np.array([command(int(k * dt / 1e-3)) for k in range(steps)])
    loop = PneumaticPlant(p, seed=3, backend=backend)
    k0 = loop._k
    # every sample instant; (index of the sample held after a period, force, pressure)
    ts, held = [], []
    for j in range(steps):
        k_prev = loop._k
        loop.step(u[j], dt)
        ts.extend(kk / rate for kk in range(k_prev, loop._k))
        if loop._k != k_prev:
            m = loop.measure()
            held.append((loop._k - 1 - k0, m.force[0], m.pressure[0]))
    prof = PneumaticPlant(p, seed=3, backend=backend)
    out = prof.run_profile(u, dt)
    assert out.force.shape == (len(ts), 1) and out.pressure.shape == (len(ts), 1)
    assert len(ts) > 60
    np.testing.assert_array_equal(out.time, ts)
    idx = [h[0] for h in held]
    np.testing.assert_array_equal(out.force[idx, 0], [h[1] for h in held])
    np.testing.assert_array_equal(out.pressure[idx, 0], [h[2] for h in held])
    np.testing.assert_array_equal(prof.state, loop.state)
    assert prof.time == loop.time
    np.testing.assert_array_equal(prof.measure().force, loop.measure().force)
    # the generators are in the same place: the next draws agree
    prof.step(5.0, dt)
    loop.step(5.0, dt)
    np.testing.assert_array_equal(prof.measure().force, loop.measure().force)


def test_run_profile_batch_and_bad_input():
    plants = [PlantParams(), PlantParams().replace(p_supply=5.0e5)]
    a = PneumaticPlant(plants, seed=1, backend='numba')
    b = PneumaticPlant(plants, seed=1, backend='numba')
    u = np.column_stack([np.full(50, 6.0), np.full(50, 7.0)])
    out = a.run_profile(u, 1e-3)
    for j in range(50):
        b.step(u[j], 1e-3)
    assert out.force.shape == (50, 2)
    np.testing.assert_array_equal(out.force[-1], b.measure().force)
    with pytest.raises(ValueError, match=r'shape \(K,\) or \(K, 2\)'):
        a.run_profile(np.ones(5), 1e-3)
    one = PneumaticPlant(PlantParams(), backend='numba')
    bad = np.ones(10)
    bad[7] = np.nan
    with pytest.raises(ValueError, match='period 7'):
        one.run_profile(bad, 1e-3)
    with pytest.raises(ValueError, match='dt'):
        one.run_profile(np.ones(3), 0.0)


def test_run_intervals_of_one_period_equal_run_profile():
    """Intervals of one sensor period each, sampled at their ends, are run_profile's samples."""
    p = PlantParams().replace(sensor_noise_rms=0.0, **SPRING)
    u = np.array([command(k) for k in range(250)])
    a = PneumaticPlant(p, seed=3, backend='numba')
    b = PneumaticPlant(p, seed=3, backend='numba')
    ref = a.run_profile(u, 1e-3)
    out = b.run_intervals(u, np.full(u.size, 1e-3))
    np.testing.assert_allclose(out.time, ref.time, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.force, ref.force, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(out.pressure, ref.pressure, rtol=1e-12, atol=1e-6)
    assert b.time == pytest.approx(a.time, abs=1e-12)


@pytest.mark.parametrize('spring, atol', [({}, 1e-3), (SPRING, 2e-2)])
def test_run_intervals_follow_irregular_ticks_as_step_and_sample(spring, atol):
    """Irregular intervals: the compiled replay is plant_sim's tick loop (step, then sample).

    To the integration's accuracy, not to the bit: step also cuts an interval at the sensor
    instants. Each sample is the state at its interval's end. With the return spring the wheel
    lifts off and touches down again, where the contact force has a kink (measured 5e-3 N
    apart at dt_sim 5e-6 s, 9e-3 N at 1e-4 s; without lift-off 4e-5 N at 1e-4 s).
    """
    p = PlantParams().replace(sensor_noise_rms=0.0, **spring)
    rng = np.random.default_rng(5)
    h = np.clip(1e-3 + 4e-4 * rng.standard_normal(250), 1e-4, None)
    h[[40, 150]] = 6e-3                                   # two late ticks
    u = np.array([command(k) for k in range(h.size)])
    loop = PneumaticPlant(p, seed=3, backend='numba', dt_sim=1e-4)
    F = []
    for uj, hj in zip(u, h, strict=True):
        loop.step(uj, hj)
        F.append(loop.sample().force[0])
    for backend in ('numba', 'python'):
        rep = PneumaticPlant(p, seed=3, backend=backend, dt_sim=1e-4)
        out = rep.run_intervals(u, h)
        np.testing.assert_allclose(out.time, np.cumsum(h), atol=1e-12)
        np.testing.assert_allclose(out.force[:, 0], F, rtol=0, atol=atol, err_msg=backend)
        assert rep.time == pytest.approx(loop.time, abs=1e-12)
    assert np.ptp(F) > 20.0                               # the profile moved the force


def test_sample_reads_the_present_state_with_fresh_noise():
    p = PlantParams().replace(sensor_noise_rms=0.0)
    plant = PneumaticPlant(p, seed=1, backend='numba')
    plant.reset(force=40.0)
    plant.step(8.0, 1.7e-3)            # ends between sensor instants
    held = plant.measure().force[0]
    now = plant.sample().force[0]
    assert now == pytest.approx(plant._X[5, 0] + p.sensor_bias, abs=1e-12)
    assert now != held                 # the held sample is from the last sensor instant
    assert plant.measure().force[0] == now
    noisy = PneumaticPlant(PlantParams(), seed=1, backend='numba')
    assert noisy.sample().force[0] != noisy.sample().force[0]


@pytest.mark.parametrize('u, h, match', [
    (np.ones(3), np.array([1e-3, 0.0, 1e-3]), 'interval 1'),
    (np.ones(3), np.array([1e-3, np.nan, 1e-3]), 'interval 1'),
    (np.array([1.0, np.inf]), np.full(2, 1e-3), 'u_volts must be finite: interval 1'),
    (np.ones(3), np.full(2, 1e-3), 'same length'),
])
def test_run_intervals_refuses_bad_input(u, h, match):
    with pytest.raises(ValueError, match=match):
        PneumaticPlant(PlantParams(), backend='numba').run_intervals(u, h)
    with pytest.raises(ValueError, match='one plant'):
        PneumaticPlant([PlantParams(), PlantParams()], backend='numba').run_intervals(
            np.ones(2), np.full(2, 1e-3))
