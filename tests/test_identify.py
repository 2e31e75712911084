"""Plant identification on synthetic cells (ROS-free): recovery, prediction, refusals, CLI.

A simulated cell with hidden parameters drawn by the test (valve area and lag, dead band, dead
volume, leakage, friction, contact stiffness, supply pressure, sensor bias all off the defaults)
runs a closed loop (the suite's PID on the model's nominal plant) under the commissioning
excitation; the recording (force, valve command, chamber pressure, slide position, 1 kHz) is
fitted, and the fitted model must predict a second run (another excitation seed) within 0.5 N
RMS and within a third of the default model's error.

Measured (2026-12-15, this machine): hidden set of seed 3, a 16 s run: the fit took 28-45 s
(load-dependent), force RMS 0.40 N on the training run against 16.7 N for the default model
(0.5 s replay windows). The dead volume cannot be told apart from valve area and leakage in
contact (the chamber volume barely changes), so it is not fitted and the test checks the ratio
the data determine. (A free run of the same fit recovered every parameter of another draw to
< 1 %, at the 0.1 N noise floor, but is fragile on live bags, whose loop jitters.)
"""

import dataclasses
import json
import math

import numpy as np
import pytest

from flap_force_control import identify as ident
from flap_force_control.excitation import ExcitationProfile
from flap_force_control.tools import identify_plant
from flap_force_sim.params import PlantParams
from flap_force_sim.plant_sim_core import params_from_file

DURATION = 16.0


def hidden_params(seed: int) -> PlantParams:
    """Draw a cell whose parameters all differ from the defaults."""
    rng = np.random.default_rng(seed)
    p = PlantParams()

    def f(lo, hi):
        return math.exp(rng.uniform(math.log(lo), math.log(hi)))

    fc = p.friction_coulomb * f(1.2, 1.6)
    return dataclasses.replace(
        p, valve_area_max=p.valve_area_max * f(1.2, 1.5), valve_tau=p.valve_tau * f(0.5, 0.8),
        u_deadband_low=4.8 - rng.uniform(0.05, 0.15), u_deadband_high=5.2 + rng.uniform(0.05, 0.15),
        dead_volume=p.dead_volume * f(1.3, 1.8), leak_coefficient=p.leak_coefficient * f(1.5, 3.0),
        friction_coulomb=fc, friction_static=1.5 * fc, p_supply=rng.uniform(5.5e5, 6.5e5),
        sensor_bias=rng.uniform(0.5, 1.5),
        contact=dataclasses.replace(p.contact, E_bundle=p.contact.E_bundle * f(0.6, 0.8)))


@pytest.fixture(scope='module')
def cell():
    """Hidden parameters, a training and a validation recording of them."""
    hp = hidden_params(3)
    ex = ExcitationProfile(start_time=1.0, duration=DURATION - 1.0, seed=1)
    train = ident.record_closed_loop(hp, ex, DURATION, seed=1)
    ex2 = dataclasses.replace(ex, seed=2, preload=50.0, amplitude=25.0)
    val = ident.record_closed_loop(hp, ex2, DURATION, seed=2)
    return hp, train, val


@pytest.fixture(scope='module')
def fitted(cell):
    hp, train, _ = cell
    return ident.identify(ident.prepare(train))


def test_hidden_parameters_differ_from_the_defaults(cell):
    hp, _, _ = cell
    d = PlantParams()
    for name in ('valve_area_max', 'valve_tau', 'dead_volume', 'leak_coefficient',
                 'friction_coulomb', 'p_supply'):
        assert abs(math.log(getattr(hp, name) / getattr(d, name))) > 0.1, name
    assert abs(hp.u_deadband_high - d.u_deadband_high) > 0.04
    assert abs(hp.contact.E_bundle / d.contact.E_bundle - 1.0) > 0.15


def test_fit_recovers_what_the_data_tell(cell, fitted):
    """The parameters this excitation pins are recovered; the rest is reported as unsure.

    Before the fit's second start (3x leakage) the default start ran into a local minimum on
    this draw: leakage at its bound, the dead band's upper edge 0.1 V up (the leakage's
    verdict then said "not identifiable"); the bounds below are wide enough to hold for that
    case too, the prediction test checks the model.
    """
    hp, _, _ = cell
    v, p = fitted.values, fitted.params
    V_fit = p.dead_volume + p.piston_area * p.surface_position
    V_true = hp.dead_volume + hp.piston_area * hp.surface_position
    # valve area per chamber volume (the volume itself is not identifiable in contact)
    np.testing.assert_allclose(v['valve_area_max'] / V_fit, hp.valve_area_max / V_true,
                               rtol=0.1)
    np.testing.assert_allclose(v['friction_coulomb'], hp.friction_coulomb, rtol=0.15)
    np.testing.assert_allclose(v['p_supply'], hp.p_supply, rtol=0.05)
    np.testing.assert_allclose(v['sensor_bias'], hp.sensor_bias, atol=0.5)
    np.testing.assert_allclose(v['contact.E_bundle'], hp.contact.E_bundle, rtol=0.1)
    np.testing.assert_allclose(v['surface_position'], hp.surface_position, atol=5e-5)
    np.testing.assert_allclose(v['u_deadband_low'], hp.u_deadband_low, atol=0.15)
    assert 'dead_volume' in fitted.fixed
    for name in ('p_supply', 'contact.E_bundle', 'surface_position'):
        assert fitted.verdicts[name]['verdict'] == 'pinned', (name, fitted.verdicts[name])
    # a parameter far off its true value is not claimed pinned by a relative measure
    leak_ratio = v['leak_coefficient'] / hp.leak_coefficient
    if abs(math.log(leak_ratio)) > 0.5:
        assert fitted.verdicts['leak_coefficient']['verdict'] != 'pinned'
    assert all(u >= 0 and math.isfinite(u) for u in fitted.uncertainty.values())


def test_fitted_model_predicts_a_second_run(cell, fitted):
    _, _, val = cell
    d = ident.prepare(val, lead=fitted.train.lead)
    rms = ident.rms_error(fitted.params, d, fitted.window)
    nominal = ident.rms_error(PlantParams(), d, fitted.window)
    assert rms < 0.5, (rms, nominal)
    assert rms < nominal / 3.0, (rms, nominal)
    assert fitted.rms_error < 0.5 and fitted.nominal_rms_error > 3.0 * fitted.rms_error


def test_replay_of_the_true_plant_matches_to_the_noise(cell):
    hp, train, _ = cell
    d = ident.prepare(train)
    for window in (0.0, 0.5):
        rms = ident.rms_error(hp, d, window)
        assert rms < 0.3, (window, rms)   # sensor noise 0.1 N; re-starts cost a little


def test_valve_applied_gives_the_valve_sides_timing_through_jittered_commands(tmp_path, cell):
    # The controller's stamps jitter against the tick that took each command (transport and
    # scheduling, +-1 ms here); the valve side's own record (valve_applied) does not. The fit's
    # input comes from valve_applied where the bag has it, and the true plant then replays the
    # bag as well as a bag with exact command stamps.
    hp, train, _ = cell
    topics = ('force', 'valve_command', 'chamber_pressure', 'cylinder_state')
    ident.write_bag(tmp_path / 'cmd', train, topics=topics, jitter=2e-3, seed=7)
    ident.write_bag(tmp_path / 'app', train, topics=topics + ('valve_applied',), jitter=2e-3,
                    seed=7)
    rec_c, rec_a = ident.load_bag(tmp_path / 'cmd'), ident.load_bag(tmp_path / 'app')
    assert rec_c.command_source == 'valve_command' and rec_a.command_source == 'valve_applied'
    np.testing.assert_allclose(rec_a.command_t - rec_a.command_t[0],
                               train.command_t - train.command_t[0], atol=1e-6)
    rms_c = min(ident.rms_error(hp, ident.prepare(rec_c, lead=lead), 0.5)
                for lead in ident.LEADS)
    rms_a = ident.rms_error(hp, ident.prepare(rec_a), 0.5)
    exact = ident.rms_error(hp, ident.prepare(train), 0.5)
    assert rms_a < exact + 0.02, (rms_a, exact)
    assert rms_a < 0.8 * rms_c, (rms_a, rms_c)


@pytest.fixture(scope='module')
def jittered(tmp_path_factory):
    """Record a cell whose valve side ticks irregularly (plant_sim on a busy machine)."""
    hp = hidden_params(3)
    ex = ExcitationProfile(start_time=1.0, duration=11.0, seed=1)
    rec = ident.record_closed_loop(hp, ex, 12.0, seed=4, tick_jitter=3e-4)
    path = tmp_path_factory.mktemp('jittered') / 'bag'
    ident.write_bag(path, rec, topics=('force', 'valve_command', 'chamber_pressure',
                                       'cylinder_state', 'valve_applied'))
    return hp, rec, path


def test_exact_replay_follows_the_valve_sides_own_ticks(jittered):
    """With valve_applied the periods are the valve side's intervals, not a grid.

    A grid rounds the jittered ticks to the median period (each hold timing tried); the exact
    replay integrates each interval as the valve side did. Measured: 0.109 N (sensor noise
    0.1 N) against the grid's best 0.153 N (tick jitter 0.3 ms RMS).
    """
    hp, rec, path = jittered
    r = ident.load_bag(path)
    d = ident.prepare(r)
    assert r.command_source == 'valve_applied' and d.exact
    np.testing.assert_allclose(d.h, np.diff(rec.force_t)[:d.h.size], atol=2e-9)
    np.testing.assert_allclose(d.u[:d.h.size], rec.command[:d.h.size])
    exact = ident.rms_error(hp, d, 0.5)
    grid = min(ident.rms_error(hp, ident.prepare(r, lead=lead, exact=False), 0.5)
               for lead in ident.APPLIED_LEADS)
    assert exact < 0.13, exact
    assert exact < 0.85 * grid, (exact, grid)


def test_exact_replay_through_dropped_messages(jittered):
    """A best-effort recorder drops samples: each is a period boundary the other stream gives.

    Periods ending without a force sample are left out of the residuals; a period whose
    valve_applied was dropped holds the voltage before it.
    """
    hp, rec, _ = jittered
    rng = np.random.default_rng(2)
    keep_f = rng.random(rec.force.size) > 0.02
    keep_c = rng.random(rec.command.size) > 0.02
    keep_f[0] = keep_c[0] = True
    lossy = dataclasses.replace(
        rec, force_t=rec.force_t[keep_f], force=rec.force[keep_f],
        pressure_t=rec.pressure_t[keep_f], pressure=rec.pressure[keep_f],
        position_t=rec.position_t[keep_f], position=rec.position[keep_f],
        velocity=rec.velocity[keep_f], command_t=rec.command_t[keep_c],
        command=rec.command[keep_c], safe=rec.safe[keep_c], command_source='valve_applied')
    d = ident.prepare(lossy)
    full = ident.prepare(dataclasses.replace(rec, command_source='valve_applied'))
    # the union of the stamps: every tick is a boundary but where both messages were lost
    both = int(np.sum(~keep_f[1:full.ts.size + 1] & ~keep_c[1:full.ts.size + 1]))
    assert np.all(np.isin(np.round(d.ts * 1e7), np.round(full.ts * 1e7)))
    assert full.ts.size - both - 3 <= d.ts.size <= full.ts.size
    assert 0.96 < np.mean(d.valid) < 0.99                 # the ~2 % without a force sample
    assert ident.rms_error(hp, d, 0.5) < ident.rms_error(hp, full, 0.5) + 0.05


def test_a_coarse_position_does_not_start_windows_in_contact(jittered, monkeypatch):
    """A DAQ quantises the slide position (12.2 um steps through the bridge's 16-bit input).

    In contact one such step is about 2 N of contact force, so a window started from it (and
    from its finite-difference speed) starts off; the contact law's position at the measured
    force starts it instead. Measured: 0.116 N against 0.362 N when the quantised position is
    used (0.111 N with plant_sim's exact position); a bag through the bridge and virtual_io:
    0.563 -> 0.479 N.
    """
    hp, rec, _ = jittered
    q = 12.2e-6
    x = np.round(rec.position / q) * q
    coarse = dataclasses.replace(rec, position=x, velocity=np.gradient(x, rec.position_t),
                                 command_source='valve_applied')
    d = ident.prepare(coarse)
    np.testing.assert_allclose(d.position_step, q, rtol=1e-6)
    assert ident.prepare(dataclasses.replace(rec, command_source='valve_applied')
                         ).position_step < 1e-7    # continuous: nm steps
    detected = ident.rms_error(hp, d, 0.5)
    monkeypatch.setattr(ident, 'POSITION_FORCE_STEP', math.inf)   # use it all the same
    used = ident.rms_error(hp, ident.prepare(coarse), 0.5)
    assert detected < 0.15 and detected < 0.5 * used, (detected, used)


def test_windows_start_where_the_force_is_quiet(cell):
    """Each replay window restarts where the recorded state is best known (the slide at rest)."""
    _, train, _ = cell
    d = ident.prepare(train)
    starts = ident.window_starts(d, 0.5)
    assert starts[0] == 0 and len(starts) >= 25
    nominal = np.round(np.arange(0.5, d.duration, 0.5) / d.dt).astype(int)
    for k in starts[1:]:
        assert np.min(np.abs(nominal - k)) <= ident.START_SEARCH * 0.5 / d.dt + 1

    def quiet(k):
        j = min(max(k - 1, 5), d.force.size - 6)
        return abs(d.force[j + 5] - d.force[j - 5])

    assert np.median([quiet(k) for k in starts[1:]]) <= np.median([quiet(k) for k in nominal])
    assert ident.window_starts(d, 0.5) is starts          # cached per window
    assert ident.window_starts(d, 0.0) == [0]


# ------------------------------------------------------------------------------------ refusals
def _flat_recording(duration=20.0, u=5.25, force=60.0):
    t = np.arange(int(duration * 1000)) * 1e-3
    rng = np.random.default_rng(0)
    return ident.Recording('flat', t, force + 0.1 * rng.standard_normal(t.size), t,
                           np.full(t.size, u), np.zeros(t.size, bool))


def test_refuses_a_recording_without_excitation():
    d = ident.prepare(_flat_recording())
    with pytest.raises(ident.IdentificationError, match='no excitation.*excitation mode'):
        ident.check_recording(d)


def test_refuses_a_recording_with_constant_force():
    rec = _flat_recording()
    rec.command = 5.25 + 0.5 * np.sin(np.arange(rec.command.size) * 0.01)
    with pytest.raises(ident.IdentificationError, match='force spans only'):
        ident.check_recording(ident.prepare(rec))


def test_refuses_a_short_recording():
    with pytest.raises(ident.IdentificationError, match='too short.*record 30 s'):
        ident.prepare(_flat_recording(duration=5.0))


def test_refuses_a_bag_without_the_needed_topics(tmp_path, cell):
    _, train, _ = cell
    ident.write_bag(tmp_path / 'b', train, topics=('force', 'chamber_pressure'))
    with pytest.raises(ident.IdentificationError,
                       match=r'lacks the needed topic\(s\) valve_command.*has: /chamber_pressure'):
        ident.load_bag(tmp_path / 'b')


@pytest.mark.parametrize('log, sigma, theta_sigma, expected', [
    (True, 0.0, 0.05, 'pinned'),
    (True, 0.0, 0.3, 'poorly determined'),
    (True, 0.0, 2.0, 'not identifiable'),
    (False, 0.01, 0.1, 'pinned'),
    (False, 0.05, 0.5, 'poorly determined'),
    (False, 0.5, 5.0, 'not identifiable'),
])
def test_verdict_thresholds(log, sigma, theta_sigma, expected):
    fp = ident.FitParam('x', 'V', log, 0.0, 10.0, scale=0.1, pinned_at=0.1 if log else 0.02,
                        poor_at=0.5 if log else 0.1, helps='longer holds')
    v = ident.verdict(fp, 1.0, sigma, theta_sigma, [('y', 0.97)])
    assert v['verdict'] == expected
    assert (v['help'] == '') == (expected == 'pinned')
    if expected != 'pinned':
        assert 'longer holds' in v['help'] and 'y' in v['help']


# ------------------------------------------------------------------------------------ CLI
def test_cli_writes_a_params_file_and_report(tmp_path, cell, capsys):
    hp, train, val = cell
    ident.write_bag(tmp_path / 'train', train)
    ident.write_bag(tmp_path / 'val', val)
    out, rep, page = tmp_path / 'plant.yaml', tmp_path / 'report.json', tmp_path / 'r.html'
    rc = identify_plant.main([str(tmp_path / 'train'), '--validate', str(tmp_path / 'val'),
                              '--out', str(out), '--json', str(rep), '--html', str(page), '-q'])
    assert rc == 0, capsys.readouterr().err
    p = params_from_file(str(out))           # plant_sim's loader of params_file
    assert p == PlantParams.from_yaml(out)
    np.testing.assert_allclose(p.p_supply, hp.p_supply, rtol=0.02)
    r = json.loads(rep.read_text())
    assert r['train']['rms_error'] < 0.5
    assert r['validation']['rms_error'] < 0.5
    assert r['validation']['rms_error'] < r['validation']['nominal_rms_error'] / 3.0
    for name, entry in r['parameters'].items():
        assert set(entry) >= {'value', 'uncertainty', 'unit'}, name
        assert r['identifiability'][name]['verdict'] in ('pinned', 'poorly determined',
                                                         'not identifiable')
    assert r['parameters']['p_supply']['unit'] == 'Pa'
    text = page.read_text()
    assert 'Plant identification' in text and text.count('data:image/png;base64') == 2


def test_cli_refusal_is_one_line_and_status_2(tmp_path, cell, capsys):
    _, train, _ = cell
    ident.write_bag(tmp_path / 'b', train, topics=('force',))
    rc = identify_plant.main([str(tmp_path / 'b'), '--out', str(tmp_path / 'p.yaml'),
                              '--json', str(tmp_path / 'r.json')])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count('\n') == 1 and err.startswith('identify_plant: ')
    assert 'valve_command' in err and 'excitation' in err
    assert not (tmp_path / 'p.yaml').exists()
    rc = identify_plant.main([str(tmp_path / 'missing'), '--out', str(tmp_path / 'p.yaml'),
                              '--json', str(tmp_path / 'r.json')])
    assert rc == 2 and 'no such file' in capsys.readouterr().err
