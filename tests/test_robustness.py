"""Robustness study core (flap_force_control.robustness) and its reproduce_paper CLI (ROS-free)."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from flap_force_control import robustness as rb
from flap_force_control.harness import SINE, STEP
from flap_force_control.tools import reproduce_paper as rp
from flap_force_sim.contact import ContactModel
from flap_force_sim.params import PlantParams

BASE = PlantParams()


# set construction ---------------------------------------------------------------------------
@pytest.mark.parametrize('name', rb.SET_NAMES)
def test_sets_are_seeded_and_reproducible(name):
    a = rb.plant_set(name, 20, seed=3)
    b = rb.plant_set(name, 20, seed=3)
    c = rb.plant_set(name, 20, seed=4)
    assert a.n == 20 and a.params == b.params
    assert a.params != c.params
    for k in a.factors:
        np.testing.assert_array_equal(a.factors[k], b.factors[k])
    assert all(p.validate() is None for p in a.params)


def test_pneumatic_set_is_todays_perturbed_plants():
    s = rb.plant_set('pneumatic', 30, seed=1)
    plants, f = rp.perturbed_plants(30, seed=1)
    assert list(s.params) == plants
    np.testing.assert_array_equal(s.factors['dead_volume'], f[:, 1])
    assert s.supply_end is None


def test_blade_radii_are_the_sample_sections():
    from flap_force_control.tools.make_blade_section import blade_section

    r = blade_section()['radius'] * 1e-3  # mm -> m
    convex, concave = r[r > 0], r[r < 0]
    np.testing.assert_allclose(convex.min(), rb.BLADE_RADII['leading_edge'], rtol=1e-6)
    np.testing.assert_allclose(convex.max(), rb.BLADE_RADII['convex_max'], rtol=0.02)
    np.testing.assert_allclose(concave.max(), rb.BLADE_RADII['concave_min'], rtol=0.02)
    np.testing.assert_allclose(concave.min(), rb.BLADE_RADII['concave_max'], rtol=0.02)


def test_curvature_set_spans_the_blade():
    s = rb.plant_set('curvature', 400, seed=0)
    R = np.array([p.curvature_radius for p in s.params])
    np.testing.assert_array_equal(R, s.factors['radius_m'])
    convex, concave, flat = R[np.isfinite(R) & (R > 0)], R[R < 0], np.isinf(R)
    # shares 40/20/40 %: binomial sd about 2.5 % at n = 400
    assert abs(convex.size / 400 - 0.4) < 0.08 and abs(flat.mean() - 0.2) < 0.08
    assert abs(concave.size / 400 - 0.4) < 0.08
    assert convex.min() >= rb.BLADE_RADII['leading_edge'] and convex.max() <= 70.5e-3
    assert concave.max() <= -24.5e-3 and concave.min() >= -69.5e-3
    assert convex.min() < 1.0e-3  # log-uniform: about 16 of 160 convex plants below 1 mm
    # nothing else changes
    assert all(p.replace(curvature_radius=math.inf) == BASE for p in s.params)
    # the stiffness really varies: C_z from about 0.25 (nose) to about 1.2 (tight basin)
    k = s.factors['contact_stiffness_ratio']
    m = ContactModel(BASE.contact)
    np.testing.assert_allclose(k, m.force_coefficient(R) / m.force_coefficient(math.inf))
    assert k.min() < 0.35 and k.max() > 1.15 and np.any(k == 1.0)


def test_wear_set_shrinks_the_wheel_and_wears_during_the_run():
    s = rb.plant_set('wear', 200, seed=0)
    w0 = s.factors['wheel_radius_loss_m']
    rate = s.factors['wear_rate_m_s']
    assert np.all((w0 >= 0) & (w0 <= 2e-3)) and w0.max() > 1.8e-3
    assert np.all((rate >= 0) & (rate <= 20e-6)) and rate.max() > 18e-6
    R_b = np.array([p.contact.R_wheel for p in s.params])
    np.testing.assert_allclose(R_b, BASE.contact.R_wheel - w0)
    np.testing.assert_allclose([p.surface_position for p in s.params],
                               BASE.surface_position + w0)
    np.testing.assert_array_equal([p.wear_rate for p in s.params], rate)
    # smaller wheel, softer contact (C_z ~ sqrt(R_b) on a flat)
    np.testing.assert_allclose(s.factors['contact_stiffness_ratio'],
                               np.sqrt(R_b / BASE.contact.R_wheel), rtol=1e-9)
    # the wear grows during a run: 2 plants, 0.2 s in the drifting plant's base class
    plant = rb.DriftingPlant(s.params[:2], [BASE.p_supply] * 2, 1.0, seed=0)
    plant.reset(force=50.0)
    for _ in range(200):
        plant.step(BASE.u_neutral, 1e-3)
    np.testing.assert_allclose(plant.wear, 0.2 * rate[:2], rtol=1e-9)


def test_supply_set_drifts_down_during_the_run():
    s = rb.plant_set('supply', 200, seed=0)
    end = s.supply_end
    assert np.all((end >= 5.0e5) & (end <= 6.0e5)) and np.ptp(end) > 0.8e5
    assert all(p.p_supply == BASE.p_supply for p in s.params)
    ripple = np.array([p.p_supply_ripple for p in s.params])
    assert np.all((ripple >= 0) & (ripple <= 0.3e5))
    # the plant follows the ramp: supply_pressure = ramp(t) + ripple sin(2 pi f t)
    params = [p.replace(p_supply_ripple=0.0) for p in s.params[:3]]
    plant = rb.DriftingPlant(params, end[:3], 0.4, seed=0)
    plant.reset(force=50.0)
    np.testing.assert_allclose(plant.supply_pressure, BASE.p_supply)
    for k in range(400):
        plant.step(BASE.u_neutral, 1e-3)
        if k == 199:  # the last step set P_s(0.199 s)
            np.testing.assert_allclose(plant.supply_pressure,
                                       BASE.p_supply + (end[:3] - BASE.p_supply) * 0.199 / 0.4)
    np.testing.assert_allclose(plant.supply_pressure,
                               BASE.p_supply + (end[:3] - BASE.p_supply) * 0.399 / 0.4)
    plant.reset(force=50.0)  # back at the start
    np.testing.assert_allclose(plant.supply_pressure, BASE.p_supply)


def test_combined_set_is_the_others_together():
    n, seed = 50, 2
    c = rb.plant_set('combined', n, seed)
    pn, cu, we, su = (rb.plant_set(k, n, seed) for k in ('pneumatic', 'curvature', 'wear',
                                                          'supply'))
    for k in ('dead_band', 'valve_gain', 'supply_pressure'):
        np.testing.assert_array_equal(c.factors[k], pn.factors[k])
    np.testing.assert_array_equal(c.factors['radius_m'], cu.factors['radius_m'])
    np.testing.assert_array_equal(c.factors['wear_rate_m_s'], we.factors['wear_rate_m_s'])
    np.testing.assert_array_equal(c.factors['supply_end_ratio'], su.factors['supply_end_ratio'])
    gauge = np.array([p.p_supply for p in pn.params]) - BASE.p_atm
    np.testing.assert_allclose([p.p_supply for p in c.params], gauge + BASE.p_atm)
    np.testing.assert_allclose(c.supply_end, BASE.p_atm + gauge * su.factors['supply_end_ratio'])
    for p, q, r in zip(c.params, pn.params, cu.params, strict=True):
        assert p.valve_tau == q.valve_tau and p.curvature_radius == r.curvature_radius


def test_bad_set_requests_are_refused():
    with pytest.raises(ValueError, match='unknown plant set'):
        rb.plant_set('bogus', 3)
    with pytest.raises(ValueError, match='n >= 1'):
        rb.plant_set('wear', 0)
    with pytest.raises(ValueError, match='duration'):
        rb.DriftingPlant([BASE], [6e5], 0.0)
    with pytest.raises(ValueError, match='unknown robustness set'):
        rp.parse_sets('pneumatic,nope')
    assert rp.parse_sets('all') == rb.SET_NAMES
    assert rp.parse_sets(' wear, supply,wear') == ('wear', 'supply')


def test_force_ceiling_flags_a_supply_too_low_for_the_sine():
    low = BASE.replace(p_supply=4.5e5)  # S_q (P_s - P_atm) - F_s = 105 N < 130 N peak
    s = rb.PlantSet('x', (BASE, low))
    np.testing.assert_array_equal(rb.force_ceiling_ok(s, SINE), [True, False])
    np.testing.assert_array_equal(rb.force_ceiling_ok(s, STEP), [True, True])
    drift = rb.PlantSet('y', (BASE, BASE), supply_end=np.array([6e5, 4.0e5]))
    np.testing.assert_array_equal(rb.force_ceiling_ok(drift, SINE), [True, False])


# bootstrap -------------------------------------------------------------------------------------
def _mean(a):
    return a.mean(axis=1)


def test_bootstrap_contains_the_estimate_and_is_seeded():
    x = np.random.default_rng(5).normal(2.0, 1.0, 300)
    p, lo, hi = rb.bootstrap_ci(x, _mean, seed=1)
    assert p == pytest.approx(x.mean()) and lo < p < hi
    assert rb.bootstrap_ci(x, _mean, seed=1) == (p, lo, hi)
    assert rb.bootstrap_ci(x, _mean, seed=2) != (p, lo, hi)


def test_bootstrap_width_shrinks_with_n():
    rng = np.random.default_rng(0)
    widths = []
    for n in (100, 400, 1600):
        _, lo, hi = rb.bootstrap_ci(rng.normal(0.0, 1.0, n), _mean, seed=0)
        widths.append(hi - lo)
    # ~ 1/sqrt(n): halves per 4x n
    np.testing.assert_allclose(widths[1] / widths[0], 0.5, rtol=0.2)
    np.testing.assert_allclose(widths[2] / widths[1], 0.5, rtol=0.2)


@pytest.mark.parametrize('p', [0.5, 0.9])
def test_bootstrap_of_a_fraction_matches_the_binomial_interval(p):
    n = 2000
    win = (np.random.default_rng(11).random(n) < p).astype(float)
    est, lo, hi = rb.bootstrap_ci(win, _mean, resamples=4000, seed=3)
    half = 1.959964 * math.sqrt(est * (1 - est) / n)  # normal approximation, n p (1-p) >= 180
    np.testing.assert_allclose([lo, hi], [est - half, est + half], atol=0.2 * half)
    assert lo < p < hi  # the true value (seeded draw; |est - p| < 1 sd here)


def test_bootstrap_refuses_bad_arguments():
    with pytest.raises(ValueError, match='confidence'):
        rb.bootstrap_ci(np.ones(5), _mean, confidence=1.0)
    with pytest.raises(ValueError, match='resamples'):
        rb.bootstrap_ci(np.ones(5), _mean, resamples=10)
    with pytest.raises(ValueError, match='index'):
        rb.bootstrap_ci(np.ones(5), _mean, index=np.zeros((100, 4), dtype=int))


def test_paired_comparison_known_case():
    n = 1000
    base = np.random.default_rng(1).uniform(0.2, 0.4, n)
    rival = base + np.where(np.arange(n) < 900, 0.1, -0.1)  # AFSMC better on exactly 90 %
    worse = np.full(n, np.inf)
    out = rb.paired_comparison({'afsmc': base, 'rival': rival, 'broken': worse}, seed=0)
    r = out['rival']
    assert r['beats'] == pytest.approx(0.9) and r['mean_diff'] == pytest.approx(0.08)
    assert r['beats_ci'][0] < 0.9 < r['beats_ci'][1]
    assert r['beats_ci'][1] - r['beats_ci'][0] < 0.05  # ~ 2 x 1.96 x 0.0095
    assert r['mean_diff_ci'][0] < 0.08 < r['mean_diff_ci'][1]
    assert out['broken']['beats'] == 1.0 and out['broken']['mean_diff'] == math.inf
    assert set(out) == {'rival', 'broken'}


# running ----------------------------------------------------------------------------------------
def test_study_runs_paired_rows_on_every_set():
    exp = replace(SINE, duration=0.3)
    ctrl = {row: (rp._law(row), rp.GAINS[row]) for row in ('afsmc', 'pid_tuned')}
    res = rb.study(('supply', 'combined'), 3, ctrl, exp, seed=0, resamples=200,
                   deadband=rp.DEADBAND, rate_filter=rp.RATE_FILTER)
    assert list(res) == ['supply', 'combined']
    for name, r in res.items():
        t = r['table']
        assert t['set'] == name and t['plants'] == 3 and t['experiment'] == 'sine'
        for row in ctrl:
            e = r['mae'][row]
            assert e.shape == (3,) and np.all(np.isfinite(e)) and np.all(e < 5.0), (name, row, e)
            m = t['rows'][row]
            assert m['p95_ci'][0] <= m['p95'] + 1e-12 and m['diverged'] == 0
        p = t['paired']['pid_tuned']
        assert p['beats'] == pytest.approx(np.mean(r['mae']['afsmc'] < r['mae']['pid_tuned']))
        assert p['mean_diff'] == pytest.approx(np.mean(r['mae']['pid_tuned'] - r['mae']['afsmc']))
    # the pneumatic set through the same runner reproduces run_controller's batch
    from flap_force_control.harness import run_controller

    pset = rb.plant_set('pneumatic', 2, 0)
    e = rb.run_set(pset, {'afsmc': ctrl['afsmc']}, exp, deadband=rp.DEADBAND,
                   rate_filter=rp.RATE_FILTER)['afsmc']
    ref = run_controller('afsmc', rp.GAINS['afsmc'], list(pset.params), exp, seed=0,
                         deadband=rp.DEADBAND, rate_filter=rp.RATE_FILTER).mean_abs_error()
    np.testing.assert_array_equal(e, ref)


def test_robustness_function_keeps_todays_keys():
    rob = rp.robustness(3, quick=True)
    assert rob['set'] == 'pneumatic' and rob['plants'] == 3 and list(rob['sets']) == ['pneumatic']
    assert np.asarray(rob['factors']).shape == (3, len(rp.PERTURBED))
    for row in rp.ROWS:
        assert rob[row]['median'] <= rob[row]['p95'] and len(rob['mae'][row]) == 3
    assert set(rob['afsmc_beats']) == set(rp.ROWS) - {'afsmc'}
    assert set(rob['adrc_beats']) == set(rp.ROWS) - {'adrc'}


def test_cli_json_has_the_per_set_tables(tmp_path, capsys):
    out = tmp_path / 'r.json'
    data = tmp_path / 'r.npz'
    assert rp.main(['--quick', '--seeds', '1', '--json', str(out), '--robustness', '4',
                    '--robustness-sets', 'wear,combined', '--bootstrap', '200',
                    '--robustness-data', str(data)]) == 0
    rob = json.loads(out.read_text())['robustness']
    with np.load(data) as d:
        assert {f'{s}/mae/{r}' for s in ('wear', 'combined') for r in rp.ROWS} <= set(d.files)
        assert d['combined/floor'].shape == (4,)
        e = d['combined/mae/afsmc']
        assert e.shape == (4,) and np.all(np.isfinite(e))
        np.testing.assert_array_equal(d['wear/factor/wear_rate_m_s'],
                                      rb.plant_set('wear', 4, 0).factors['wear_rate_m_s'])
    assert rob['set'] == 'combined' and rob['plants'] == 4
    for row in ('pid_tuned', 'adrc'):
        assert 0.0 <= rob['afsmc_beats'][row] <= 1.0
        lo, hi = rob['afsmc_beats_ci'][row]
        assert lo <= rob['afsmc_beats'][row] <= hi
    assert rob['bootstrap']['resamples'] == 200
    assert list(rob['sets']) == ['wear', 'combined']
    for t in rob['sets'].values():
        assert set(t['rows']) == set(rp.ROWS)
        assert set(t['paired']) == set(rp.ROWS) - {'afsmc'}
        for p in t['paired'].values():
            assert p['beats_ci'][0] <= p['beats'] <= p['beats_ci'][1]
            assert len(p['mean_diff_ci']) == 2
        assert {'ranges', 'infeasible', 'seed', 'experiment'} <= set(t)
    np.testing.assert_allclose(rob['afsmc_beats']['adrc'],
                               rob['sets']['combined']['paired']['adrc']['beats'])
    assert 'mae' not in rob and 'mae_by_set' not in rob and 'floor_by_set' not in rob
    assert rob['floor']['median'] <= rob['floor']['p95']
    for t in rob['sets'].values():
        assert t['floor']['median'] >= NOISE_FLOOR - 1e-9
    text = capsys.readouterr().out
    assert "Robustness set 'wear'" in text and 'full-supply envelope' in text
    assert "Robustness set 'wear'" in text and "Robustness set 'combined'" in text


def test_cli_refuses_unknown_sets(capsys):
    with pytest.raises(SystemExit) as e:
        rp.main(['--quick', '--robustness', '4', '--robustness-sets', 'wear,bogus'])
    assert e.value.code == 2
    assert 'unknown robustness set bogus' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        rp.main(['--quick', '--robustness', '4', '--bootstrap', '5'])


def test_summary_adds_the_feasible_plants_apart():
    low = BASE.replace(p_supply=4.5e5)  # ceiling about 105 N: cannot follow the 130 N peak
    s = rb.PlantSet('x', (BASE, low, BASE, low, BASE))
    mae = {'afsmc': np.array([0.1, 5.0, 0.2, 4.0, 0.3]),
           'adrc': np.array([0.2, 3.0, 0.1, 3.0, 0.4])}
    t = rb.summarise_set(s, mae, SINE, resamples=200)
    assert t['infeasible'] == 2 and t['paired']['adrc']['beats'] == pytest.approx(0.4)
    f = t['feasible']
    assert f['plants'] == 3
    assert f['paired']['adrc']['beats'] == pytest.approx(2 / 3)
    assert f['rows']['afsmc']['median'] == pytest.approx(0.2)
    assert 'feasible' not in rb.summarise_set(rb.PlantSet('y', (BASE,) * 3),
                                              {k: v[:3] for k, v in mae.items()}, SINE,
                                              resamples=200)


# error floor -----------------------------------------------------------------------------------
NOISE_FLOOR = 0.1 * math.sqrt(2.0 / math.pi)


def test_error_floor_of_the_step_is_its_physical_limit():
    """From rest the envelope is the open valve's rise: the floor is step_limit's figure."""
    fl = rb.error_floor(rb.PlantSet('x', (BASE,)), STEP)
    lim = rp.step_limit(STEP, seeds=5)
    assert fl.shape == (1,)
    assert fl[0] == pytest.approx(lim['mean_abs_error'], rel=0.01)  # noise: expectation vs draws


def test_error_floor_counts_only_the_noise_where_the_envelope_clears_the_reference():
    low = BASE.replace(p_supply=4.5e5)  # the open valve's force stays below the 130 N peak
    s = rb.PlantSet('x', (BASE, low))
    fl = rb.error_floor(s, SINE)
    assert fl[0] == pytest.approx(NOISE_FLOOR, abs=1e-3)  # the start at 70 N: a hair of gap
    assert fl[1] > NOISE_FLOOR + 0.5
    # every law stays above its plant's floor (the floor is an expectation: 1 % of noise margin)
    ctrl = {row: (rp._law(row), rp.GAINS[row]) for row in ('afsmc', 'pid_tuned', 'adrc')}
    mae = rb.run_set(s, ctrl, SINE, deadband=rp.DEADBAND, rate_filter=rp.RATE_FILTER)
    for row, e in mae.items():
        assert np.all(e > 0.99 * fl), (row, e, fl)
    t = rb.summarise_set(s, mae, SINE, resamples=200, floor=fl)
    assert t['floor']['above_noise'] == 1
    assert t['floor']['median'] == pytest.approx(np.median(fl))
    with pytest.raises(ValueError, match='floor must hold one value per plant'):
        rb.summarise_set(s, mae, SINE, resamples=200, floor=fl[:1])
