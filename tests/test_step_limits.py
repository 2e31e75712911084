"""The step's physical limit and its sampled-command bound (step_limit, step_bound)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from flap_force_control.harness import SINE, STEP, nominal_model, run_controller
from flap_force_control.metrics import expected_abs
from flap_force_control.tools import reproduce_paper as rp
from flap_force_sim.params import PlantParams

QUICK_STEP = replace(STEP, duration=0.5, settle_time=0.25)


@pytest.mark.parametrize('sigma', [0.05, 0.1, 0.4])
@pytest.mark.parametrize('e', [-3.0, -0.2, 0.0, 0.07, 1.5])
def test_expected_abs_is_the_folded_normal_mean(e, sigma):
    n = np.random.default_rng(0).standard_normal(400_000) * sigma
    np.testing.assert_allclose(expected_abs(e, sigma), np.mean(np.abs(e + n)),
                               rtol=4e-3, atol=4e-4)
    assert expected_abs(e, sigma) >= max(abs(e), sigma * math.sqrt(2.0 / math.pi)) - 1e-12


def test_expected_abs_without_noise_is_abs():
    np.testing.assert_allclose(expected_abs(np.array([-2.0, 0.0, 3.0]), 0.0), [2.0, 0.0, 3.0])


@pytest.fixture(scope='module')
def quick_runs():
    p = PlantParams()
    nom = nominal_model(p)
    runs = {row: run_controller(rp._law(row), rp.GAINS[row], p, QUICK_STEP, seed=0, nominal=nom,
                                deadband=rp.DEADBAND, rate_filter=rp.RATE_FILTER)
            for row in ('afsmc', 'pid_tuned')}
    return runs


def test_no_row_beats_the_limit(quick_runs):
    lim = rp.step_limit(QUICK_STEP, seeds=1)
    assert 0.0 < lim['noise_floor'] < lim['mean_abs_error']
    assert 0.010 < lim['rise_time'] < 0.04  # the open valve fills the chamber in about 20 ms
    np.testing.assert_allclose(lim['noise_floor'], 0.1 * math.sqrt(2.0 / math.pi), rtol=0.1)
    for row, res in quick_runs.items():
        assert res.mean_abs_error()[0] > lim['mean_abs_error'], row


def test_bound_lies_between_the_limit_and_its_starts(quick_runs):
    starts = {row: res.command[:, 0] for row, res in quick_runs.items()}
    b = rp.step_bound(starts, QUICK_STEP, maxiter=25)
    lim = rp.step_limit(QUICK_STEP, seeds=3)
    # the bound must stop the force with the valve, the limit does not: never below it (the
    # limit's noise floor is the draws' mean |n|, the bound's its expectation: 1 % apart at most)
    assert b['mean_abs_error'] > 0.99 * lim['mean_abs_error']
    assert set(b['start_cost']) == set(starts) and b['start'] in starts
    assert b['mean_abs_error'] < min(b['start_cost'].values())
    # the open-loop replay of a row's own commands scores near its closed loop (noise aside)
    for row, res in quick_runs.items():
        assert b['start_cost'][row] == pytest.approx(res.mean_abs_error()[0], rel=0.1), row
    u = np.asarray(b['commands'])
    assert u.shape == (60,) and np.all((u >= 0.0) & (u <= 10.0))
    assert len(b['force']) == 61 and b['horizon'] == pytest.approx(0.06)


def test_bound_rescores_its_own_commands():
    bang = np.r_[np.full(19, 10.0), np.full(100, 5.8)]
    b = rp.step_bound({'bang': bang}, QUICK_STEP, maxiter=0)  # no search: the start itself
    again = rp.step_bound({'found': b['commands']}, QUICK_STEP, maxiter=0)
    assert b['mean_abs_error'] == pytest.approx(b['start_cost']['bang'], rel=1e-12)
    assert again['mean_abs_error'] == pytest.approx(b['mean_abs_error'], rel=1e-12)
    # holding full supply past the setpoint overshoots: the search must improve on it
    full = rp.step_bound({'full': np.full(100, 10.0)}, QUICK_STEP, maxiter=15)
    assert full['mean_abs_error'] < 0.8 * full['start_cost']['full']


def _variation(u, hold):
    return float(np.sum(np.abs(np.diff(np.append(u, hold)))))


def test_budgeted_bound_keeps_to_its_variation_and_costs_against_the_free_one(quick_runs):
    afsmc = quick_runs['afsmc'].command[:, 0]
    reach = rp.afsmc_reach_budget(afsmc, QUICK_STEP)
    assert reach['hold_command'] == pytest.approx(np.median(afsmc[250:]))
    assert reach['tv_budget'] == pytest.approx(_variation(afsmc[:60], reach['hold_command']))
    starts = {'afsmc': afsmc}
    free = rp.step_bound(starts, QUICK_STEP, maxiter=25, hold_command=reach['hold_command'])
    held = rp.step_bound(starts, QUICK_STEP, maxiter=25, **reach)
    # half the budget: AFSMC's commands lie outside it, a held command within it
    with pytest.raises(ValueError, match='no start ended within the variation budget'):
        rp.step_bound(starts, QUICK_STEP, maxiter=0, tv_budget=0.5 * reach['tv_budget'],
                      hold_command=reach['hold_command'])
    tight = rp.step_bound({**starts, 'hold': np.full(60, reach['hold_command'])}, QUICK_STEP,
                          maxiter=25, tv_budget=0.5 * reach['tv_budget'],
                          hold_command=reach['hold_command'])
    assert free['tv_budget'] is None and held['tv_budget'] == pytest.approx(reach['tv_budget'])
    for b in (free, held, tight):  # the reported variation is the sequence's own, into the hold
        assert b['tv'] == pytest.approx(_variation(b['commands'], reach['hold_command']))
    # within its budget (the smoothing allows 1 mV per step) and better than AFSMC's own replay
    assert held['tv'] <= reach['tv_budget'] + 0.06
    assert tight['tv'] <= 0.5 * reach['tv_budget'] + 0.06
    assert held['mean_abs_error'] < held['start_cost']['afsmc']
    # the free search spends far more variation; a tighter budget can only cost mean |e|
    assert free['tv'] > 2.0 * reach['tv_budget']
    assert free['mean_abs_error'] <= held['mean_abs_error'] <= tight['mean_abs_error']


@pytest.mark.parametrize('budget', [0.0, 1.0])
def test_budgeted_bound_from_a_held_command_spends_at_most_its_budget(budget):
    hold = 5.8
    b = rp.step_bound({'hold': np.full(60, hold)}, QUICK_STEP, maxiter=25, tv_budget=budget,
                      hold_command=hold)
    u = np.asarray(b['commands'])
    assert b['tv'] <= budget + 0.06  # 1 mV of smoothing per step at most
    assert np.ptp(u) <= budget / 2.0 + 0.06  # a way out of the hold and back, at most
    if budget > 0.0:  # a volt of variation buys a faster rise than holding still
        assert b['mean_abs_error'] < b['start_cost']['hold']


@pytest.mark.parametrize('kwargs, match', [
    ({'starts': {}}, 'at least one start'),
    ({'starts': {'short': np.full(10, 10.0)}}, "start 'short' must hold at least 60"),
    ({'starts': {'a': np.full(100, 10.0)}, 'experiment': SINE}, 'step experiment'),
    ({'starts': {'a': np.full(100, 10.0)}, 'horizon': 0.0}, 'horizon must span'),
    ({'starts': {'a': np.full(100, 10.0)}, 'tv_budget': 5.0}, 'needs the hold_command'),
    ({'starts': {'a': np.full(100, 10.0)}, 'tv_budget': -1.0}, 'tv_budget must be >= 0'),
    ({'starts': {'a': np.full(100, 10.0)}, 'tv_budget': math.nan}, 'tv_budget must be >= 0'),
    ({'starts': {'a': np.full(100, 10.0)}, 'hold_command': math.inf}, 'hold_command must be'),
])
def test_bound_refuses_bad_input(kwargs, match):
    kwargs.setdefault('experiment', QUICK_STEP)
    with pytest.raises(ValueError, match=match):
        rp.step_bound(**kwargs)


@pytest.mark.parametrize('commands, match', [
    (np.full(100, 5.0), 'longer than the horizon'),
    (np.r_[np.full(400, 5.0), np.nan, np.full(99, 5.0)], 'must be finite'),
])
def test_reach_budget_refuses_bad_commands(commands, match):
    with pytest.raises(ValueError, match=match):
        rp.afsmc_reach_budget(commands, QUICK_STEP)
