"""Offline closed loop (harness) and the reproduce_paper tool."""

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flap_force_control.controllers import make_controller
from flap_force_control.harness import (
    SINE,
    STEP,
    Experiment,
    nominal_model,
    reference,
    run_controller,
    simulate,
)
from flap_force_control.tools import reproduce_paper as rp
from flap_force_sim.params import PlantParams
from flap_force_sim.plant import PneumaticPlant

SHORT_STEP = replace(STEP, duration=0.6, settle_time=0.3)


def test_reference_profiles():
    t = np.array([0.0, 0.25, 0.5])
    r, dr, ddr = reference(SINE, t)
    np.testing.assert_allclose(r, 70.0 + 60.0 * np.sin(math.pi * t))
    np.testing.assert_allclose(dr, 60.0 * math.pi * np.cos(math.pi * t))
    np.testing.assert_allclose(ddr, -60.0 * math.pi ** 2 * np.sin(math.pi * t))
    r, dr, ddr = reference(STEP, t)
    np.testing.assert_allclose(r, 60.0)
    assert np.all(dr == 0) and np.all(ddr == 0)
    with pytest.raises(ValueError, match='kind'):
        Experiment(kind='ramp')


@pytest.mark.parametrize('row', rp.ROWS)
def test_every_controller_tracks_the_step(row):
    # the conservative paper PID and the ADRC held to SMC sat's chattering settle slowest: they
    # get a longer run before the window
    slow = row in ('pid', 'adrc_tv')
    exp = replace(STEP, duration=2.0, settle_time=1.5) if slow else SHORT_STEP
    res = run_controller(rp._law(row), rp.GAINS[row], None, exp, seed=3,
                         deadband=rp.DEADBAND, rate_filter=rp.RATE_FILTER)
    m = res.metrics()
    # reaches the 60 N step and holds it: settled error well below 1 N for every law
    bound = 1.0 if slow else 0.6
    assert m.mean_abs_error_settled < bound
    assert abs(np.mean(res.true_force[-100:, 0]) - 60.0) < bound
    assert np.all(np.isfinite(res.command)) and np.all((res.command >= 0) & (res.command <= 10))


def test_batch_run_matches_per_plant_behaviour():
    plants = [PlantParams(), PlantParams().replace(valve_tau=3.6e-3)]
    res = run_controller('afsmc', rp.GAINS['afsmc'], plants, SHORT_STEP, seed=0,
                         deadband=rp.DEADBAND, rate_filter=rp.RATE_FILTER)
    assert res.measured.shape == (600, 2)
    single = run_controller('afsmc', rp.GAINS['afsmc'], plants[1], SHORT_STEP, seed=0,
                            deadband=rp.DEADBAND, rate_filter=rp.RATE_FILTER)
    # different noise draws, same physics: settled errors agree within the noise level
    e_b = np.mean(np.abs(res.measured - res.reference)[300:, 1])
    e_s = np.mean(np.abs(single.measured - single.reference)[300:, 0])
    assert abs(e_b - e_s) < 0.1


def test_simulate_refuses_mismatched_batch():
    plant = PneumaticPlant([PlantParams()] * 2)
    ctrl = make_controller('pid', rp.GAINS['pid'], nominal_model())
    with pytest.raises(ValueError, match='batch'):
        simulate(ctrl, plant, SHORT_STEP)


def test_paper_ranking_on_a_fixed_seed():
    """Mean |e| ranking of the paper, PID > SMC sat > SMC sgn > AFSMC, with 10 % between neighbours.

    Holds on the sine. On the step the whole-run mean is dominated by the reaching transient,
    which SMC sgn and AFSMC share (same surface and reaching law): there they tie (within 5 %),
    as measured and reported in docs/controllers.md.
    """
    exps = {'step': replace(STEP, duration=1.0), 'sine': replace(SINE, duration=1.5)}
    for name, exp in exps.items():
        e = {}
        for row in ('pid', 'smc_sat', 'smc_sgn', 'afsmc'):
            res = run_controller(rp._law(row), rp.GAINS[row], None, exp, seed=0,
                                 deadband=rp.DEADBAND, rate_filter=rp.RATE_FILTER)
            e[row] = float(res.mean_abs_error()[0])
        assert e['pid'] > 1.1 * e['smc_sat'], (name, e)
        assert e['smc_sat'] > 1.1 * e['smc_sgn'], (name, e)
        if name == 'sine':
            assert e['smc_sgn'] > 1.1 * e['afsmc'], (name, e)
            assert e['afsmc'] <= 1.0, (name, e)
        else:  # a 1 s step: the 0.5 N transient share of a 3 s run weighs three times as much here
            assert e['afsmc'] < 1.05 * e['smc_sgn'], (name, e)
            assert e['afsmc'] <= 3.0 * 0.6, (name, e)


def test_low_chattering_afsmc_gains_trade_accuracy_for_valve_activity():
    """Check the documented low-chattering trade-off (docs/controllers.md).

    ``k = 0, r2 = 1e4`` brings AFSMC's total variation on the sine to or below SMC sat's and half of
    SMC sgn's, while AFSMC keeps its 10 % lead over SMC sgn; the default gains are more accurate and
    chatter more.
    """
    exp = replace(SINE, duration=2.0)

    def run(row, cfg):
        m = run_controller(rp._law(row), cfg, None, exp, seed=0, deadband=rp.DEADBAND,
                           rate_filter=rp.RATE_FILTER).metrics(0)
        return m.mean_abs_error, m.chattering_tv

    smooth = rp.GAINS['afsmc'].replace(k=0.0, r2=1.0e4)
    e_def, tv_def = run('afsmc', rp.GAINS['afsmc'])
    e_sm, tv_sm = run('afsmc', smooth)
    e_sat, tv_sat = run('smc_sat', rp.GAINS['smc_sat'])
    e_sgn, tv_sgn = run('smc_sgn', rp.GAINS['smc_sgn'])
    figures = dict(
        default=(e_def, tv_def), smooth=(e_sm, tv_sm), sat=(e_sat, tv_sat), sgn=(e_sgn, tv_sgn)
    )
    assert tv_sm <= tv_sat and tv_sm <= 0.5 * tv_sgn, figures
    assert e_sgn > 1.1 * e_sm, figures
    assert e_def < e_sm and tv_def > tv_sm, figures


def test_perturbed_plants_stay_within_spread():
    plants, f = rp.perturbed_plants(50, seed=1)
    assert len(plants) == 50 and f.shape == (50, len(rp.PERTURBED))
    assert np.all((f >= 0.7) & (f <= 1.3))
    base = PlantParams()
    vol = np.array([p.dead_volume for p in plants]) / base.dead_volume
    np.testing.assert_allclose(vol, f[:, 1])


def test_gains_file_matches_the_code():
    import yaml

    path = (
        Path(__file__).resolve().parents[1] / 'src/flap_force_control/config/controller_gains.yaml'
    )
    data = yaml.safe_load(path.read_text())
    for row in rp.ROWS:
        cfg = type(rp.GAINS[row]).from_dict(data[row])
        assert cfg == rp.GAINS[row], row
    assert rp.DEADBAND.to_dict() == data['deadband']
    assert rp.RATE_FILTER.to_dict() == data['rate_filter']


def test_quick_cli_writes_json(tmp_path, capsys):
    out = tmp_path / 'r.json'
    plots = tmp_path / 'plots'
    assert (
        rp.main(
            [
                '--quick',
                '--seeds',
                '1',
                '--json',
                str(out),
                '--plots',
                str(plots),
                '--robustness',
                '4',
            ]
        )
        == 0
    )
    doc = json.loads(out.read_text())
    for exp in ('step', 'sine'):
        for row in rp.ROWS:
            m = doc['experiments'][exp][row]
            for key in rp.METRIC_KEYS:
                assert isinstance(m[key], float) and math.isfinite(m[key]), (exp, row, key)
    step = doc['experiments']['step']
    btv = step['bound_tv']  # the bound held to AFSMC's variation on its reach
    assert btv['tv'] <= btv['tv_budget'] + 0.06
    assert btv['mean_abs_error'] <= btv['start_cost']['afsmc']
    assert 0.99 < step['limit']['ratio']['afsmc'] and btv['ratio'] > 0.99
    rob = doc['robustness']
    assert rob['plants'] == 4
    for row in rp.ROWS:
        assert rob[row]['median'] <= rob[row]['p95']
    assert set(rob['afsmc_beats']) == {'pid', 'pid_tuned', 'smc_sgn', 'smc_sat', 'adrc', 'adrc_tv'}
    assert all(0.0 <= v <= 1.0 for v in rob['afsmc_beats'].values())
    assert len(list(plots.glob('*.png'))) == 11
    text = capsys.readouterr().out
    assert 'Table 2' in text and 'afsmc' in text


def test_cli_refuses_small_robustness_without_quick():
    with pytest.raises(SystemExit):
        rp.main(['--robustness', '10'])


# sample-to-command delay ------------------------------------------------------------------------
class _Scripted:
    """Open-loop stand-in for a controller: command k is ``k`` V whatever it measures."""

    name, batch = 'scripted', None

    def __init__(self):
        self.k = 0

    def reset(self):
        self.k = 0

    def update(self, y, dy, r, dr, ddr, dt):
        from types import SimpleNamespace
        out = SimpleNamespace(command=float(self.k), limited=False, sliding_variable=0.0,
                              f_hat=0.0, g_hat=0.0)
        self.k += 1
        return out


class _RecordingPlant(PneumaticPlant):
    """The real plant, recording what each ``step`` is asked to hold and for how long."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.calls = []

    def step(self, u_volts, dt):
        self.calls.append((float(u_volts), float(dt)))
        super().step(u_volts, dt)


def _fields(res):
    return (res.measured, res.true_force, res.command, res.limited, res.sliding_variable,
            res.f_hat, res.g_hat)


@pytest.mark.parametrize('name', ['pid', 'afsmc'])
def test_delay_zero_is_bit_identical_to_no_option(name):
    cfg = rp.GAINS[name]
    a = run_controller(name, cfg, experiment=SHORT_STEP, seed=3)
    b = run_controller(name, cfg, experiment=SHORT_STEP, seed=3, delay=0.0)
    for x, y in zip(_fields(a), _fields(b), strict=True):
        assert np.array_equal(x, y, equal_nan=True)
    assert b.extra == a.extra == {}


def test_delay_of_one_period_shifts_the_command_by_one_sample():
    dt, exp = 1e-3, replace(SHORT_STEP, duration=0.05)
    now = _RecordingPlant(PlantParams(), seed=0)
    simulate(_Scripted(), now, exp, dt=dt)
    late = _RecordingPlant(PlantParams(), seed=0)
    res = simulate(_Scripted(), late, exp, dt=dt, delay=dt)
    assert [u for u, _ in now.calls] == [float(k) for k in range(50)]
    assert [u for u, _ in late.calls] == [0.0] + [float(k) for k in range(49)]
    assert all(h == dt for _, h in late.calls)
    assert list(res.command[:, 0]) == [float(k) for k in range(50)]   # as computed
    assert res.extra == {'delay': dt}
    # the plant under the delayed loop is the undelayed plant fed the shifted sequence
    shifted = _RecordingPlant(PlantParams(), seed=0)
    shifted.reset(gap=0.0)
    ref = []
    for u in [0.0] + [float(k) for k in range(49)]:
        ref.append(float(shifted.true_force[0]))
        shifted.step(u, dt)
    np.testing.assert_array_equal(res.true_force[:, 0], ref)


def test_fractional_delay_splits_each_period_between_two_commands():
    dt, exp = 1e-3, replace(SHORT_STEP, duration=0.01)
    plant = _RecordingPlant(PlantParams(), seed=0)
    simulate(_Scripted(), plant, exp, dt=dt, delay=2.25e-3)
    calls = plant.calls
    assert len(calls) == 20
    held = [u for u, _ in calls]
    # period k: U_{k-3} for 0.25 ms, then U_{k-2} (U_0 before the first arrives)
    assert held[0::2] == [0.0, 0.0, 0.0] + [float(k) for k in range(7)]
    assert held[1::2] == [0.0, 0.0] + [float(k) for k in range(8)]
    np.testing.assert_allclose([h for _, h in calls[0::2]], 0.25e-3, rtol=1e-9)
    np.testing.assert_allclose([h for _, h in calls[1::2]], 0.75e-3, rtol=1e-9)
    with pytest.raises(ValueError, match='delay'):
        simulate(_Scripted(), plant, exp, dt=dt, delay=-1e-3)
