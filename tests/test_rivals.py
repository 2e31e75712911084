"""The ADRC row held to the chattering goal (``adrc_tv``): its penalty, its tuner and its gains."""

import math

import pytest

from flap_force_control.harness import SINE, STEP, nominal_model, run_controller
from flap_force_control.tools import reproduce_paper as rp
from flap_force_sim.params import PlantParams


@pytest.mark.parametrize(('tv', 'bound', 'expected'), [
    (0.0, 14.0, 0.0),
    (14.0, 14.0, 0.0),
    (15.4, 14.0, rp.TV_PENALTY * 0.1),
    (28.0, 14.0, rp.TV_PENALTY * 1.0),
    (math.inf, 14.0, 1e6),
    (math.nan, 14.0, 1e6),
])
def test_tv_penalty_is_zero_within_the_bound_and_linear_above(tv, bound, expected):
    assert rp.tv_penalty(tv, bound) == pytest.approx(expected, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize('bound', [0.0, -1.0, math.nan])
def test_tv_penalty_refuses_a_bound_that_is_not_positive(bound):
    with pytest.raises(ValueError, match='bound must be > 0'):
        rp.tv_penalty(1.0, bound)


def _run(row_or_law, cfg, exp, seed=0):
    return run_controller(rp._law(row_or_law), cfg, PlantParams(), exp, seed=seed,
                          nominal=nominal_model(), deadband=rp.DEADBAND,
                          rate_filter=rp.RATE_FILTER).metrics(0)


def test_the_bounded_tuner_adds_the_penalty_to_the_same_cost():
    """The bounded tuner's cost is the same mean |e| plus the penalty of the TV over SMC sat's.

    Its second trial (wc up half a decade from the start, the filter at 300 rad/s) chatters far
    above SMC sat on the quick step: the penalty has to act.
    """
    lines = []
    rp.tune_adrc(quick=True, maxiter=1, progress=lines.append, tv_bound=True, command_filter=True)
    exps = rp._experiments(True)
    second = rp.GAINS['adrc'].replace(wc=40.0 * 10 ** 0.5, wo=200.0, b0_scale=1.0,
                                      command_filter=300.0)
    total = unbounded = 0.0
    for exp in exps.values():
        m = _run('adrc', second, exp)
        bound = _run('smc_sat', rp.GAINS['smc_sat'], exp).chattering_tv
        total += m.mean_abs_error + rp.tv_penalty(m.chattering_tv, bound)
        unbounded += m.mean_abs_error
    reported = float(lines[1].rsplit('-> ', 1)[1].split()[0])
    assert reported == pytest.approx(total, abs=1e-4)
    assert reported > unbounded + 1.0


@pytest.mark.parametrize('exp', [STEP, SINE], ids=['step', 'sine'])
def test_cached_adrc_tv_gains_keep_within_smc_sats_chattering(exp):
    """The cached row meets the goal's TV bound; the unbounded ADRC does not, by far.

    At the tuner's seed, on the full experiments, to the rounding of the cached gains.
    """
    sat = _run('smc_sat', rp.GAINS['smc_sat'], exp).chattering_tv
    assert _run('adrc_tv', rp.GAINS['adrc_tv'], exp).chattering_tv <= 1.005 * sat
    assert _run('adrc', rp.GAINS['adrc'], exp).chattering_tv > 5.0 * sat
