"""The setpoint generator's ROS-free core (flap_force_control.setpoint_runner).

Parameter specs, build(), the runner's clock, path progress (the one online path follower), end
of path, profiles and clipping.

No rclpy here: this module runs outside the ROS environment too, e.g.
``PYTHONPATH=src/flap_force_common:src/flap_force_sim:src/flap_force_control python -m pytest
tests/test_setpoint_runner.py``.
"""
from __future__ import annotations

import dataclasses
import pathlib

import numpy as np
import pytest

from flap_force_control.path import PolishPath
from flap_force_control.setpoint import (
    ForceLimits,
    ForceStrategy,
    PathSetpoint,
    RampProfile,
    SineProfile,
    StepProfile,
)
from flap_force_control.setpoint_runner import (
    CONFIG_SPECS,
    SPECS,
    GeneratorConfig,
    SetpointRunner,
    build,
    sample_path_file,
)
from flap_force_sim.contact import ContactModel, ContactParams

ROOT = pathlib.Path(__file__).resolve().parents[1]
MM = 1e-3


def _defaults(**changes):
    values = {s.name: s.default for s in SPECS}
    values.update(changes)
    return values


def _runner(**changes):
    # the reference-filter path (shaping filter) unless a test asks otherwise; the preview
    # shaping is tested in test_shaping.py
    b = build(_defaults(**{'shaping': 'filter', **changes}))
    r = SetpointRunner(b.config, b.profiles, b.path_setpoint)
    r.restart(0.0)
    return r, b


def _run(runner, t):
    return np.array([list(runner.step(tk)[0]) for tk in t])


# ------------------------------------------------------------------------------ parameters
def test_yaml_matches_declarations():
    from flap_force_control.tools.param_yaml import load_flat
    got = load_flat(ROOT / 'src/flap_force_control/config/setpoint_generator.yaml',
                    'setpoint_generator')
    assert got == {s.name: s.default for s in SPECS}


def test_config_specs_take_their_defaults_from_the_dataclasses():
    """Each default is written once: a spec on a config field has that field's default."""
    for cls in (GeneratorConfig, StepProfile, SineProfile, RampProfile, ForceStrategy, ForceLimits,
                ContactParams):
        specs = CONFIG_SPECS[cls]
        assert specs, cls
        names = {f.name for f in dataclasses.fields(cls)}
        for s in specs:
            assert s.field_name in names, (cls, s.name)
    assert {s.name for s in CONFIG_SPECS[GeneratorConfig]} == \
        {f.name for f in dataclasses.fields(GeneratorConfig)}
    for s in CONFIG_SPECS[GeneratorConfig]:  # the one config whose every default is a spec's
        assert s.default == getattr(GeneratorConfig(), s.field_name)
    b = build(_defaults())
    assert b.config == GeneratorConfig()
    assert b.profiles['step'] == StepProfile() and b.profiles['sine'] == SineProfile()
    assert b.path_setpoint.strategy == ForceStrategy()
    assert b.path_setpoint.model.params == ContactParams()
    assert {s.name for s in CONFIG_SPECS[PathSetpoint]} == {
        'smooth_length', 'min_concave_ratio', 'shaping_margin', 'shaping_tolerance',
        'shaping_horizon'}


def test_build_maps_names_onto_fields():
    b = build(_defaults(strategy='constant_infeed', infeed=3e-4, wheel_radius=9e-3, f_min=5.0,
                        f_max=140.0, **{'sine.phase': 0.5, 'step.rise_time': 0.2},
                        start_delay=1.5, smooth_length=2e-3))
    assert b.path_setpoint.strategy == ForceStrategy(mode='constant_infeed', infeed=3e-4)
    assert b.path_setpoint.model.params.R_wheel == 9e-3
    assert b.path_setpoint.limits == ForceLimits(f_min=5.0, f_max=140.0)
    assert b.config.f_max == 140.0
    assert b.profiles['sine'].phase == 0.5 and b.profiles['sine'].start_time == 1.5
    assert b.profiles['step'].rise_time == 0.2
    assert b.profiles['ramp'] == RampProfile(initial=0.0, final=60.0, start_time=1.5, duration=2.0)
    assert b.path_setpoint.smooth_length == 2e-3
    # pressure/infeed 0 (or of the other strategy) mean "from force_ref"
    assert build(_defaults(pressure=5e5)).path_setpoint.strategy.pressure == 5e5
    assert build(_defaults(infeed=3e-4)).path_setpoint.strategy.infeed is None
    with pytest.raises(ValueError, match='joint_origin'):
        build(_defaults(joint_origin=[0.0, 0.0]))
    with pytest.raises(ValueError, match='f_max'):
        build(_defaults(f_min=200.0))


def test_sample_path_file_exists():
    assert pathlib.Path(sample_path_file()).is_file()


# ------------------------------------------------------------------------------ runner
def test_time_progress_matches_core():
    """Online progress ds/dt = v(s) equals the core's t(s) table; the force follows the core's."""
    r, b = _runner(mode='path', lead_time=0.0)
    t = np.arange(0.0, 26.0, 2e-3)
    out = _run(r, t)
    ps = b.path_setpoint
    core = PathSetpoint(b.path, ps.model, ps.strategy, ps.limits, feed=b.config.default_feed,
                        dt=2e-3).at_time(t)
    np.testing.assert_allclose(out[:, 3], core.arc_length_mm, atol=2e-3)  # mm
    assert np.median(np.abs(out[:, 0] - core.force)) < 0.02  # N
    assert r.path_complete and r.passes == 1
    assert abs(out[-1, 0]) < 1e-6  # lifted off to end_force = 0 N
    r.restart(100.0)  # progress counts from the restart, not from the first step after it
    assert r.step(100.1)[0].arc_length_mm == pytest.approx(0.25)  # 2.5 mm/s for 0.1 s


def test_feed_override_change_keeps_progress_and_force_continuous():
    r, b = _runner(mode='path')
    t1 = np.arange(0.0, 5.0, 1e-3)
    out1 = _run(r, t1)
    nb = build(_defaults(mode='path', feed_override=3.0, shaping='filter'), b)
    assert nb.path is b.path  # same file: not read again
    r.reconfigure(nb.config, nb.profiles, nb.path_setpoint)
    t2 = 5.0 + np.arange(1, 3000) * 1e-3
    out2 = _run(r, t2)
    ds = np.diff(np.concatenate((out1[:, 3], out2[:, 3])))
    assert np.all(ds >= 0)
    # 150 mm/min -> 2.5 mm/s; x3 = 7.5 mm/s, i.e. 7.5e-3 mm per 1 ms step
    np.testing.assert_allclose(ds[-100:], 7.5e-3, rtol=1e-6)
    assert abs(out2[0, 0] - out1[-1, 0]) < 0.5  # N: at most one filter step (200 N/s * 1 ms)
    assert np.all(np.abs(out2[:, 1]) <= 200.0 + 1e-9)


@pytest.mark.parametrize('at_end', ['end_force', 'hold', 'loop'])
def test_end_of_path(at_end):
    r, b = _runner(mode='path', feed_override=20.0, at_end=at_end, end_force=5.0)
    L = b.path.length / MM
    t = np.arange(0.0, 3.0, 1e-3)  # 24.2 s / 20 = 1.2 s for a pass
    out = _run(r, t)
    assert r.passes >= 1 and r.path_complete
    assert np.all(np.abs(out[:, 1]) <= 200.0 + 1e-9) and np.all(np.abs(out[:, 2]) <= 2000.0 + 1e-9)
    if at_end == 'loop':
        assert r.passes == 2
        assert np.min(np.diff(out[:, 3])) < -0.9 * L  # wrapped to the start
    else:
        assert out[-1, 3] == pytest.approx(L)
        final = 5.0 if at_end == 'end_force' else float(b.path_setpoint.target_force(b.path.length))
        assert out[-1, 0] == pytest.approx(final, abs=1e-3)


def test_profiles_and_clipping():
    r, _ = _runner(mode='sine', **{'sine.preload': 100.0, 'sine.amplitude': 80.0})
    out = _run(r, np.arange(0.0, 2.0, 1e-3))
    assert out[:, 0].max() == pytest.approx(150.0)  # f_max
    assert np.all(out[out[:, 0] >= 150.0, 1] == 0.0)  # derivatives 0 while clipped
    assert r.activity.force
    r, _ = _runner(mode='ramp', start_delay=0.5, **{'ramp.initial': 10.0, 'ramp.final': 40.0,
                                                    'ramp.rate': 30.0})
    out = _run(r, np.array([0.0, 0.4, 1.0, 1.5, 2.0]))
    np.testing.assert_allclose(out[:, 0], [10.0, 10.0, 25.0, 40.0, 40.0])
    np.testing.assert_allclose(out[:, 1], [0.0, 0.0, 30.0, 0.0, 0.0])


def test_generator_config_refuses_by_name():
    with pytest.raises(ValueError, match='unknown key.*feedrate'):
        GeneratorConfig.from_dict({'feedrate': 1.0})
    with pytest.raises(ValueError, match='end_force'):
        GeneratorConfig(end_force=200.0, f_max=150.0)
    assert GeneratorConfig().validate() is None


def test_progress_from_positions_online():
    """The runner's position follower (formerly PathSetpoint.at_position) tracks the path online.

    A 200 Hz position stream along the sample path gives monotone progress, forces within the
    limits, and follows the core's offline trajectory; a position at the same time steps nothing.
    """
    p = PolishPath.from_csv(ROOT / 'src/flap_force_control/paths/blade_section.csv')
    lim = ForceLimits(f_min=10.0, f_max=120.0, rate_max=200.0, accel_max=2000.0)
    sp = PathSetpoint(p, ContactModel(), ForceStrategy(mode='constant_infeed'), lim)
    r = SetpointRunner(GeneratorConfig(mode='path', progress_source='joint_states', lead_time=0.0,
                                       at_end='hold', shaping='filter'), {}, sp)
    r.restart(0.0)
    t = np.arange(0, sp.duration, 5e-3)  # a 200 Hz position stream
    s = np.asarray(sp.arc_length_at_time(t))

    def at_position(q, tk):
        r.set_position(q)
        return r.step(tk)[0]
    outs = [at_position(q, tk) for q, tk in zip(p.position_at(s), t, strict=True)]
    F = np.array([o.force for o in outs])
    dF = np.array([o.force_rate for o in outs])
    arc = np.array([o.arc_length_mm for o in outs])
    assert np.all(np.diff(arc) >= 0)
    assert F.min() >= lim.f_min - 1e-6 and F.max() <= lim.f_max + 1e-6
    assert np.abs(dF).max() <= lim.rate_max * (1 + 1e-9)
    # the online run follows the offline trajectory
    F_off = sp.evaluate(t)[0]
    assert np.mean(np.abs(F - F_off)) < 0.5
    same = at_position(p.position_at(s[-1]), t[-1])  # same time: no step
    assert same.force == outs[-1].force
    assert r.positions_used == len(t) + 1
