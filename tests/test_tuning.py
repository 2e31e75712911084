"""tune_gains' core (flap_force_control.tuning) and CLI, ROS-free.

The Monte Carlo set, the plant and report loaders and their refusals, the gains file's round trip
into the controller's configuration through the node's specs, and the tuning itself on a drawn
"hidden" plant: with a small budget the tuned gains do not cost more than the shipped defaults on
that plant's set, and they track the sample blade path at least as well as the defaults
(issue 14, item 5: checked offline along the path, :func:`~flap_force_control.tuning.
path_tracking`, not through the nodes).
"""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml

from flap_force_control import tuning as tn
from flap_force_control.controller_specs import groups
from flap_force_control.controllers import AFSMCConfig, PIDConfig, SMCConfig
from flap_force_sim.params import PlantParams


def _hidden(seed=3, spread=0.2) -> PlantParams:
    """Draw a cell whose parameters differ from the defaults (seeded)."""
    plants, f = tn.draw_plants(PlantParams(), tn.default_uncertainties(spread), 2, seed=seed)
    assert np.max(np.abs(f[1] - 1.0)) > 0.05  # really not the default plant
    return plants[1]


def _write_plant(path, plant: PlantParams):
    path.write_text(yaml.safe_dump(plant.to_dict()), encoding='utf-8')
    return path


# --------------------------------------------------------------------------- Monte Carlo set
def test_draws_are_seeded_start_at_the_plant_and_stay_within_the_truncation():
    base = _hidden()
    uncs = tn.default_uncertainties(0.1)
    a, fa = tn.draw_plants(base, uncs, 12, seed=7)
    b, fb = tn.draw_plants(base, uncs, 12, seed=7)
    c, fc = tn.draw_plants(base, uncs, 12, seed=8)
    assert a[0] is base
    np.testing.assert_allclose(fa[0], 1.0)
    np.testing.assert_array_equal(fa, fb)
    assert a == b
    assert not np.array_equal(fa, fc)
    assert fa.shape == (12, len(uncs))
    assert np.all(np.abs(fa - 1.0) <= tn.TRUNCATE_SD * 0.1 + 1e-12)
    names = [u.name for u in uncs]
    # each group moves its fields by its factor (friction: all three together)
    i = names.index('friction')
    for p, f in zip(a[1:], fa[1:, i], strict=True):
        for fld in ('friction_coulomb', 'friction_static', 'viscous'):
            np.testing.assert_allclose(getattr(p, fld), getattr(base, fld) * f, rtol=1e-12)
    j = names.index('supply pressure')
    np.testing.assert_allclose([p.p_supply - p.p_atm for p in a],
                               (base.p_supply - base.p_atm) * fa[:, j], rtol=1e-12)
    k = names.index('contact stiffness')
    np.testing.assert_allclose([p.contact.E_bundle for p in a], base.contact.E_bundle * fa[:, k],
                               rtol=1e-12)


@pytest.mark.parametrize('samples', [0, -1, 1.5, True])
def test_bad_sample_counts_are_refused(samples):
    with pytest.raises(ValueError, match='samples'):
        tn.draw_plants(PlantParams(), tn.default_uncertainties(), samples)


@pytest.mark.parametrize('changes, match', [
    ({'samples': 0}, 'samples'), ({'seed': -1}, 'seed'), ({'quantile': 1.5}, 'quantile'),
    ({'quantile': 0.0}, 'quantile'), ({'model': 'fitted'}, 'model'), ({'maxfev': 0}, 'maxfev'),
    ({'rate': 0.0}, 'rate must be a number in'), ({'rate': 1e5}, 'rate'),
    ({'rate': math.nan}, 'rate'), ({'delay': -1e-3}, 'delay must be a number in'),
    ({'delay': 1.0}, 'delay'), ({'delay': math.inf}, 'delay'),
])
def test_bad_tune_options_are_refused(changes, match):
    with pytest.raises(ValueError, match=match):
        tn.TuneConfig(**changes)


def test_unknown_law_is_refused():
    with pytest.raises(ValueError, match="unknown controller 'lqr'"):
        tn.tune('lqr', PlantParams())


# --------------------------------------------------------------------------- plant file, report
def test_plant_file_round_trips(tmp_path):
    plant = _hidden()
    got = tn.load_plant(_write_plant(tmp_path / 'plant.yaml', plant))
    assert got == plant


@pytest.mark.parametrize('text, line, what', [
    ('mass: 3.0\nbogus: 1.0\n', 2, 'bogus'),
    ('mass: 3.0\nvalve_tau: -0.003\n', 2, 'valve_tau'),
    ('mass: 3.0\ncontact:\n  E_bundle: -1.0\n', 3, 'E_bundle'),
    ('mass: [3.0\n', 1, 'not valid YAML'),
])
def test_malformed_plant_file_names_file_and_line(tmp_path, text, line, what):
    path = tmp_path / 'plant.yaml'
    path.write_text(text, encoding='utf-8')
    with pytest.raises(ValueError) as exc:
        tn.load_plant(path)
    msg = str(exc.value)
    assert str(path) in msg and what in msg, msg
    assert f':{line}:' in msg or f'line {line}' in msg, msg
    assert '\n' not in msg


def test_missing_plant_file_is_named(tmp_path):
    with pytest.raises(ValueError, match='nope.yaml: cannot read the plant file'):
        tn.load_plant(tmp_path / 'nope.yaml')


def test_report_uncertainties_become_relative_spreads(tmp_path):
    plant = PlantParams()
    report = {'train': {'rms_error': 0.2}, 'parameters': {
        'valve_area_max': {'value': 2e-6, 'uncertainty': 2e-7, 'unit': 'm^2'},
        'E_bundle': {'value': 2.862e7, 'uncertainty': 2.862e6, 'unit': 'Pa'},
        'supply_pressure': {'value': 7e5, 'uncertainty': 5.98675e4, 'unit': 'Pa'},
        'leak_coefficient': {'value': 1e-10, 'uncertainty': None, 'unit': 'kg/(s Pa)'},
        'sensor_bias': {'value': 0.0, 'uncertainty': 0.05, 'unit': 'N'},
        'friction_coulomb': {'value': 2.0, 'uncertainty': 0.6, 'unit': 'N'},
        'viscous': {'value': 30.0, 'uncertainty': 0.0, 'unit': 'N s/m'},
    }}
    path = tmp_path / 'report.json'
    path.write_text(json.dumps(report), encoding='utf-8')
    uncs = {u.name: u for u in tn.load_uncertainties(path, plant)}
    # sensor_bias does not change tracking, viscous is certain: left out
    assert set(uncs) == {'valve_area_max', 'E_bundle', 'supply_pressure', 'leak_coefficient',
                         'friction_coulomb'}
    assert uncs['friction_coulomb'].fields == ('friction_coulomb', 'friction_static')
    np.testing.assert_allclose(uncs['friction_coulomb'].relative_sd, 0.3)
    np.testing.assert_allclose(uncs['valve_area_max'].relative_sd, 0.1)
    assert uncs['E_bundle'].fields == ('contact.E_bundle',)
    assert uncs['supply_pressure'].fields == ('p_supply',)
    np.testing.assert_allclose(uncs['supply_pressure'].relative_sd, 0.1, rtol=1e-4)  # gauge part
    assert uncs['leak_coefficient'].relative_sd == tn.MAX_RELATIVE_SD  # not identified: capped
    plants, _ = tn.draw_plants(plant, list(uncs.values()), 5, seed=1)
    assert len({p.valve_area_max for p in plants}) == 5
    floored = {u.name: u for u in tn.load_uncertainties(path, plant, min_relative_sd=0.15)}
    np.testing.assert_allclose(floored['valve_area_max'].relative_sd, 0.15)
    np.testing.assert_allclose(floored['friction_coulomb'].relative_sd, 0.3)  # above the floor


@pytest.mark.parametrize('content, match', [
    ('{not json', 'not a JSON report'),
    ('{"train": {}}', "no 'parameters'"),
    ('{"parameters": {"spindle_speed": {"value": 1, "uncertainty": 0.1}}}',
     'parameters.spindle_speed: not a parameter of the plant model'),
    ('{"parameters": {"valve_tau": {"value": 0.003, "uncertainty": -1}}}',
     'valve_tau.uncertainty must be a number >= 0'),
])
def test_bad_reports_are_refused_by_name(tmp_path, content, match):
    path = tmp_path / 'report.json'
    path.write_text(content, encoding='utf-8')
    with pytest.raises(ValueError, match=match) as exc:
        tn.load_uncertainties(path, PlantParams())
    assert str(path) in str(exc.value)


# --------------------------------------------------------------------------- gains file
@pytest.mark.parametrize('law, gains', [
    ('afsmc', AFSMCConfig(r1=1.23e4, r2=5.6e4, k=789.0, dead_zone=3.5)),
    ('pid', PIDConfig(kp=0.2, ki=7.5, kd=1e-4)),
    ('smc_sat', SMCConfig(switching='sat', c1=60.0, k=2e4, tau=150.0, phi=0.05)),
    ('smc_sgn', SMCConfig(switching='sgn', c1=90.0, k=5e3, tau=250.0)),
    ('adrc', tn.default_gains('adrc').replace(wc=300.0, wo=900.0, b0_scale=3.0)),
])
def test_gains_file_round_trips_through_the_node_specs(tmp_path, law, gains):
    nominal, deadband = tn.plant_model(_hidden())
    path = tmp_path / 'gains.yaml'
    tn.write_gains(path, law, gains, nominal, deadband, header='test')
    data = yaml.safe_load(path.read_text())
    assert list(data) == ['/**'] and list(data['/**']) == ['ros__parameters']
    back = tn.read_gains(path)
    assert back['controller_type'] == law
    for k in tn.TUNED[law]:
        np.testing.assert_allclose(getattr(back['law'], k), getattr(gains, k), rtol=1e-12)
    assert back['law'] == gains  # the fields not written are the defaults, as in `gains`
    for k in ('a1', 'a2', 'd', 'g_intake', 'g_exhaust'):
        np.testing.assert_allclose(getattr(back['nominal'], k), getattr(nominal, k), rtol=1e-12)
    np.testing.assert_allclose(back['valve'].band, deadband.band, rtol=1e-12)
    # every name in the file is a parameter the node declares
    declared = {s.name for ss in groups().values() for s in ss}
    assert set(back['values']) <= declared


def test_gains_file_without_the_model_leaves_the_node_defaults(tmp_path):
    path = tmp_path / 'gains.yaml'
    tn.write_gains(path, 'pid', PIDConfig(kp=0.3))
    values = tn.read_gains(path)['values']
    assert set(values) == {'controller_type', 'pid.kp', 'pid.ki', 'pid.kd'}


def test_read_gains_refuses_a_value_out_of_the_node_range(tmp_path):
    path = tmp_path / 'gains.yaml'
    path.write_text('/**:\n  ros__parameters:\n    pid:\n      kp: 50.0\n', encoding='utf-8')
    with pytest.raises(ValueError, match='pid.kp: 50.0 is above the maximum 10.0'):
        tn.read_gains(path)


# --------------------------------------------------------------------------- tuning
@pytest.fixture(scope='module')
def hidden_afsmc():
    """AFSMC tuned on a hidden plant: 3 plants, 10 evaluations of the full-length experiments.

    The plant of draw seed 5 at 35 % spread (dead volume, valve and friction well off the
    defaults), where the defaults are clearly not the best: measured cost 1.333 -> 0.927 N, along
    the path 0.229 -> 0.150 N (noise seed 1), 33 s. (On a 20 % plant, draw seed 2, with AFSMC's
    sigma-modification off, before it became the default, the best step + sine trial rang along the
    path, 2.92 against the defaults' 0.14 N, and the path check took the third candidate.)
    """
    plant = _hidden(seed=5, spread=0.35)
    res = tn.tune('afsmc', plant, config=tn.TuneConfig(samples=3, maxfev=10, seed=0))
    return plant, res


def test_tuned_gains_cost_no_more_than_the_defaults_on_the_hidden_plant(hidden_afsmc):
    plant, res = hidden_afsmc
    assert res.evaluations == 10 and len(res.history) == 10
    assert res.cost_after <= res.cost_before
    # the cost is what it says: re-evaluating the result on the same set gives the same figure
    plants, _ = tn.draw_plants(plant, tn.default_uncertainties(), 3, seed=0)
    again = tn.evaluate('afsmc', res.after, plants, seed=0, nominal=res.nominal,
                        deadband=res.deadband)
    np.testing.assert_allclose(np.mean(again['total']), res.cost_after, rtol=1e-9)
    # trial gains stay inside the node's ranges
    specs = {s.field_name: s for s in groups()['afsmc']}
    for trial in res.history:
        for k, v in trial['gains'].items():
            assert specs[k].min <= v <= specs[k].max


def test_path_check_keeps_only_a_candidate_that_tracks_the_path(hidden_afsmc):
    _, res = hidden_afsmc
    info = res.path
    assert info is not None and info['checked'], info
    for c in info['checked']:
        assert c['kept'] == (c['path_mean_abs_error'] <= info['defaults'])
    kept = [c for c in info['checked'] if c['kept']]
    assert len(kept) <= 1
    if kept:
        assert info['kept'] == kept[0]['path_mean_abs_error']
        np.testing.assert_allclose(kept[0]['cost'], res.cost_after)
    else:
        assert res.after == tn.default_gains('afsmc') and res.nominal is None


def test_tuned_gains_track_the_sample_path_at_least_as_well_on_the_hidden_plant(hidden_afsmc):
    """Issue 14, item 5, checked offline along the sample blade path (no approach phase).

    With another sensor-noise seed (1) than the tuning and its path check (0), so this is not
    the check itself. Measured: defaults 0.229 N, tuned 0.150 N. Bound: no worse than the
    defaults plus 2 % (the spread of one noise seed against another was below 1 %).
    """
    plant, res = hidden_afsmc
    default = tn.path_tracking('afsmc', tn.default_gains('afsmc'), plant, seed=1)
    tuned = tn.path_tracking('afsmc', res.after, plant, nominal=res.nominal,
                             deadband=res.deadband, seed=1)
    assert default['result'].t[-1] > 20.0  # the whole sample path ran
    assert math.isfinite(tuned['mean_abs_error']) and tuned['safe_state_events'] == 0
    assert tuned['mean_abs_error'] <= 1.02 * default['mean_abs_error'], (tuned, default)


def test_chattering_weight_adds_the_command_total_variation():
    plants, _ = tn.draw_plants(_hidden(), tn.default_uncertainties(), 2, seed=0)
    g = tn.default_gains('smc_sat')
    plain = tn.evaluate('smc_sat', g, plants, quick=True)
    weighted = tn.evaluate('smc_sat', g, plants, quick=True, chattering_weight=0.01)
    tv = sum(plain['chattering_tv'][k] for k in ('step', 'sine'))
    assert np.all(tv > 1.0)  # SMC sat moves its valve
    np.testing.assert_allclose(plain['total'], plain['step'] + plain['sine'], rtol=1e-12)
    np.testing.assert_allclose(weighted['total'] - plain['total'], 0.01 * tv, rtol=1e-9)
    with pytest.raises(ValueError, match='chattering_weight'):
        tn.TuneConfig(chattering_weight=-1.0)


def test_quantile_cost_is_the_quantile_of_the_per_plant_costs():
    plant = _hidden()
    res = tn.tune('pid', plant, config=tn.TuneConfig(samples=5, quick=True, maxfev=4,
                                                      quantile=0.8, model='default'))
    np.testing.assert_allclose(res.cost_before,
                               np.quantile(res.per_plant_before['total'], 0.8), rtol=1e-12)
    assert res.nominal is None and res.deadband is None
    assert res.cost_after <= res.cost_before


def test_the_cost_runs_at_the_cells_rate_and_delay():
    """The cost's runs at 500 Hz with an 8 ms delay.

    The tuned PI rings there (14.3 N on a 40 N hold offline when written; the quick cost 3.97 ->
    39.2 N), so its cost rises several-fold; AFSMC's loop-delay schedule is given the delay and
    costs less than without it (3.89 against 5.57 N).
    """
    plants = [PlantParams()]
    kw = dict(quick=True)
    pid0 = tn.evaluate('pid', PIDConfig(), plants, **kw)['total'][0]
    pid8 = tn.evaluate('pid', PIDConfig(), plants, dt=2e-3, delay=8e-3, **kw)['total'][0]
    afsmc8 = tn.evaluate('afsmc', AFSMCConfig(), plants, dt=2e-3, delay=8e-3, **kw)['total'][0]
    off8 = tn.evaluate('afsmc', AFSMCConfig(delay_reference=math.inf), plants, dt=2e-3,
                       delay=8e-3, **kw)['total'][0]
    assert pid8 > 3.0 * pid0, (pid0, pid8)
    assert afsmc8 < off8, (afsmc8, off8)


# --------------------------------------------------------------------------- CLI
def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, '-m', 'flap_force_control.tools.tune_gains', *args],
                          capture_output=True, text=True, timeout=300, cwd=cwd)


def test_cli_writes_a_gains_file_and_a_record(tmp_path):
    plant = _write_plant(tmp_path / 'plant.yaml', _hidden())
    out, rec = tmp_path / 'gains.yaml', tmp_path / 'tune.json'
    proc = _cli('--plant', str(plant), '--controller', 'smc_sat', '--out', str(out), '--json',
                str(rec), '--quick', '--samples', '3', '--maxfev', '5', '--seed', '2')
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert 'cost before' in proc.stdout and 'after' in proc.stdout
    assert 'tune smc_sat [5/5]' in proc.stderr  # progress, one line per evaluation
    back = tn.read_gains(out)
    assert back['controller_type'] == 'smc_sat' and back['law'].switching == 'sat'
    data = json.loads(rec.read_text())
    assert data['samples'] == 3 and data['seed'] == 2 and data['evaluations'] == 5
    assert data['cost_after'] <= data['cost_before']
    assert data['rate'] == 1000.0 and data['delay'] == 0.0
    for k, v in data['gains_after'].items():
        np.testing.assert_allclose(getattr(back['law'], k), v, rtol=1e-12)


def test_cli_tunes_at_the_cells_rate_and_delay(tmp_path):
    plant = _write_plant(tmp_path / 'plant.yaml', PlantParams())
    out, rec = tmp_path / 'gains.yaml', tmp_path / 'tune.json'
    common = ('--plant', str(plant), '--controller', 'pid', '--quick', '--samples', '1',
              '--maxfev', '2')
    proc = _cli(*common, '--out', str(out), '--json', str(rec), '--rate', '500', '--delay',
                '0.004')
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert 'at 500 Hz with 4 ms delay' in proc.stderr
    assert '500 Hz, 4 ms delay' in out.read_text()
    data = json.loads(rec.read_text())
    assert data['rate'] == 500.0 and data['delay'] == 0.004
    plain = tmp_path / 'plain.json'
    assert _cli(*common, '--out', str(tmp_path / 'p.yaml'), '--json', str(plain)).returncode == 0
    # the same gains cost more on the slower, later loop
    assert data['cost_before'] > json.loads(plain.read_text())['cost_before']


@pytest.mark.parametrize('args, match', [
    (['--controller', 'lqr'], "invalid choice: 'lqr'"),
    (['--plant', 'MISSING'], 'cannot read the plant file'),
    (['--plant', 'BAD'], 'plant.yaml:2: valve_tau must be > 0'),
    (['--report', 'MISSING'], 'cannot read the report'),
    (['--samples', '0'], '--samples must be >= 1'),
    (['--delay', '-0.001'], 'delay must be a number in'),
    (['--rate', '0'], 'rate must be a number in'),
])
def test_cli_user_errors_are_one_line_exit_2(tmp_path, args, match):
    good = _write_plant(tmp_path / 'good.yaml', PlantParams())
    bad = tmp_path / 'plant.yaml'
    bad.write_text('mass: 3.0\nvalve_tau: -1.0\n', encoding='utf-8')
    base = {'--plant': str(good), '--controller': 'pid', '--out': str(tmp_path / 'g.yaml')}
    subst = {'MISSING': str(tmp_path / 'missing.yaml'), 'BAD': str(bad)}
    extra = []
    for key, value in zip(args[::2], args[1::2], strict=True):
        value = subst.get(value, value)
        if key in base:
            base[key] = value
        else:
            extra += [key, value]
    argv = [x for kv in base.items() for x in kv] + extra + ['--quick']
    proc = _cli(*argv)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0], proc.stderr
    assert 'Traceback' not in proc.stderr
    assert not (tmp_path / 'g.yaml').exists()
