"""Safety supervisor: faults by name, resume hold, soft-touch approach and ramp."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from flap_force_control.supervisor import Supervisor, SupervisorConfig, loop_step

DT = 1e-3
SP = (60.0, 0.0, 0.0)


def run(sup, t0, n, force, age=0.0, position=0.01, setpoint=SP):
    outs = []
    for k in range(n):
        f = force(t0 + k * DT) if callable(force) else force
        outs.append(sup.step(t0 + k * DT, DT, f, age, position, setpoint))
    return outs


@pytest.mark.parametrize('kwargs, fault', [
    (dict(force=None, force_age=None), 'stale_force'),
    (dict(force=10.0, force_age=0.2), 'stale_force'),
    (dict(force=math.nan, force_age=0.0), 'non_finite_force'),
    (dict(force=math.inf, force_age=0.0), 'non_finite_force'),
    (dict(force=250.0, force_age=0.0), 'force_limit'),
    (dict(force=-250.0, force_age=0.0), 'implausible_force'),   # below force_min (-20 N)
    (dict(force=-25.0, force_age=0.0), 'implausible_force'),
    (dict(force=10.0, force_age=0.0, raw=-50.0), 'implausible_force'),   # the raw reading counts
    (dict(force=10.0, force_age=0.0, position=0.0495), 'stroke_limit'),
    (dict(force=10.0, force_age=0.0, position=math.nan), 'stroke_limit'),
    (dict(force=10.0, force_age=0.0, setpoint=(math.nan, 0.0, 0.0)), 'non_finite_setpoint'),
    (dict(force=10.0, force_age=0.0, setpoint=(60.0, math.inf, 0.0)), 'non_finite_setpoint'),
])
def test_each_fault_is_named_and_disengages(kwargs, fault):
    sup = Supervisor()
    kwargs.setdefault('setpoint', SP)
    out = sup.step(0.0, DT, **kwargs)
    assert (out.mode, out.fault, out.engaged) == ('safe', fault, False)
    assert math.isnan(out.reference)


def test_healthy_without_setpoint_waits_without_fault():
    sup = Supervisor()
    out = sup.step(0.0, DT, 0.0, 0.0, 0.01, None)
    assert (out.mode, out.fault, out.engaged) == ('wait', '', False)


def test_soft_touch_approach_then_ramp_then_track():
    cfg = SupervisorConfig(approach_force=5.0, contact_threshold=2.0, ramp_rate=200.0)
    sup = Supervisor(cfg)
    # not in contact: the reference rises to the approach force at ramp_rate, no further
    outs = run(sup, 0.0, 100, force=0.0)
    assert all(o.mode == 'approach' and o.engaged for o in outs)
    np.testing.assert_allclose(outs[-1].reference, 5.0)
    np.testing.assert_allclose(outs[0].reference_rate, 200.0)
    # contact: the reference ramps from there to 60 N at 200 N/s, i.e. 55 N in 0.275 s
    outs = run(sup, 0.1, 400, force=3.0)
    modes = [o.mode for o in outs]
    assert modes[0] == 'ramp' and modes[-1] == 'track'
    k = modes.index('track')
    np.testing.assert_allclose(k * DT, 55.0 / 200.0, atol=2 * DT)
    refs = np.array([o.reference for o in outs])
    assert np.all(np.diff(refs) <= 200.0 * DT + 1e-9)


def test_fault_resumes_only_after_hold_and_through_ramp():
    cfg = SupervisorConfig(resume_hold=0.1)
    sup = Supervisor(cfg)
    run(sup, 0.0, 600, force=30.0)
    assert sup.mode == 'track'
    out = sup.step(0.6, DT, math.nan, 0.0, 0.01, SP)
    assert out.fault == 'non_finite_force' and not out.engaged
    outs = run(sup, 0.601, 99, force=30.0)
    assert all(o.mode == 'safe' and not o.engaged for o in outs)
    assert outs[-1].fault == 'non_finite_force'  # still recovering, still named
    out = sup.step(0.701, DT, 30.0, 0.0, 0.01, SP)
    assert out.mode == 'ramp' and out.engaged
    np.testing.assert_allclose(out.reference, 30.0 + 200.0 * DT)  # from the measured force, no jump
    assert sup.fault_count == 1


def test_loss_of_contact_in_track_approaches_again_and_touches_down_softly():
    cfg = SupervisorConfig(approach_force=5.0, contact_threshold=2.0, ramp_rate=200.0,
                           contact_loss_time=0.004)
    sup = Supervisor(cfg)
    run(sup, 0.0, 600, force=30.0)
    assert sup.mode == 'track'
    # lift-off: below the threshold for 3 periods is noise or a dip, the 4th ms is a loss
    outs = run(sup, 0.6, 4, force=0.5)
    assert [o.mode for o in outs] == ['track'] * 4
    outs = run(sup, 0.604, 50, force=0.5)
    assert outs[0].mode == 'approach' and outs[0].engaged and sup.contact_losses == 1
    refs = np.array([o.reference for o in outs])
    assert refs[0] <= 0.5 + 200.0 * DT + 1e-9          # from the force now, no jump
    np.testing.assert_allclose(refs[-1], 5.0)          # up to the approach force, no further
    assert not sup.fault and sup.fault_count == 0      # a lift-off is no fault
    # touch-down: ramp from the measured force at ramp_rate, then track
    outs = run(sup, 0.7, 400, force=3.0)
    modes = [o.mode for o in outs]
    assert modes[0] == 'ramp' and modes[-1] == 'track'
    assert np.all(np.diff([o.reference for o in outs]) <= 200.0 * DT + 1e-9)


@pytest.mark.parametrize('sp_rate, closing', [
    (400.0, 200.0),     # moving away from the reference: followed, the gap shrinks at ramp_rate
    (0.0, 200.0),       # constant: the plain ramp
    (-100.0, 300.0),    # moving towards it: not followed, the two meet (100 + 200 N/s)
])
def test_ramp_closes_the_gap_and_follows_a_setpoint_moving_away(sp_rate, closing):
    """A re-contact on a path's flank: the reference moves with the setpoint and closes its gap.

    Before, the reference moved to the setpoint at ramp_rate alone: on a flank rising at
    400 N/s it never met it before the flank's top (at 4x feed along the sample path, 0.5 s late
    and up to 97 N below the setpoint after a leading-edge bounce).
    """
    cfg = SupervisorConfig(approach_force=5.0, contact_threshold=2.0, ramp_rate=200.0)
    sup = Supervisor(cfg)
    run(sup, 0.0, 10, force=0.0, setpoint=(20.0, 0.0, 0.0))         # approach
    t0, n = 0.01, 300
    outs = [sup.step(t0 + k * DT, DT, 3.0, 0.0, 0.01,
                     (20.0 + sp_rate * k * DT, sp_rate, 7.0)) for k in range(n)]
    sp = 20.0 + sp_rate * np.arange(n) * DT
    refs = np.array([o.reference for o in outs])
    modes = [o.mode for o in outs]
    assert modes[0] == 'ramp' and modes[-1] == 'track'
    gap = sp - refs
    # starts at the measured force (no jump), then the gap shrinks by `closing` per second
    np.testing.assert_allclose(refs[0], 3.0 + 200.0 * DT)
    k = modes.index('track')
    expect = 17.0 - 200.0 * DT - closing * DT * np.arange(k)
    np.testing.assert_allclose(gap[:k], expect, atol=1e-9)
    np.testing.assert_allclose(k * DT, 17.0 / closing, atol=2 * DT)
    np.testing.assert_allclose(gap[k:], 0.0, atol=1e-9)
    # the law sees the reference's own rate and, while it follows, the setpoint's accel
    rates = [o.reference_rate for o in outs[1:k]]
    np.testing.assert_allclose(rates, max(sp_rate, 0.0) + 200.0)
    np.testing.assert_allclose([o.reference_accel for o in outs[1:k]],
                               7.0 if sp_rate > 0 else 0.0)


def test_ramp_never_passes_the_setpoint_nor_goes_negative():
    """A setpoint falling fast past a low reference (the leading edge's fall after a bounce)."""
    sup = Supervisor(SupervisorConfig(approach_force=5.0, contact_threshold=2.0, ramp_rate=200.0))
    run(sup, 0.0, 10, force=0.0, setpoint=(40.0, 0.0, 0.0))
    outs = [sup.step(0.01 + k * DT, DT, 3.0, 0.0, 0.01,
                     (max(40.0 - 1000.0 * k * DT, 10.0), -1000.0, 0.0)) for k in range(100)]
    refs = np.array([o.reference for o in outs])
    sps = np.maximum(40.0 - 1000.0 * np.arange(100) * DT, 10.0)
    assert np.all(refs >= 3.0) and np.all(refs <= sps + 1e-9)
    assert outs[-1].mode == 'track' and refs[-1] == pytest.approx(10.0)


@pytest.mark.parametrize('setpoint, kwargs', [
    ((1.0, 0.0, 0.0), {}),                              # below approach_force: expected
    ((0.0, 0.0, 0.0), {}),                              # the path's end / a retract
    (SP, {'contact_loss_time': 0.0}),                   # switched off
    (SP, {'soft_touch': False}),
])
def test_low_force_is_no_loss_of_contact_where_it_is_expected(setpoint, kwargs):
    sup = Supervisor(SupervisorConfig(**kwargs))
    run(sup, 0.0, 600, force=30.0, setpoint=setpoint)
    outs = run(sup, 0.6, 50, force=0.5, setpoint=setpoint)
    assert all(o.mode in ('ramp', 'track') for o in outs), [o.mode for o in outs][:5]
    assert sup.contact_losses == 0


def test_stroke_check_disabled_without_position():
    sup = Supervisor(SupervisorConfig(soft_touch=False))
    out = sup.step(0.0, DT, 10.0, 0.0, None, SP)
    assert out.engaged and out.mode == 'ramp'


@pytest.mark.parametrize('kwargs, words', [
    (dict(contact_threshold=6.0, approach_force=5.0), 'contact_threshold'),
    (dict(watchdog_timeout=0.0), 'watchdog_timeout'),
    (dict(ramp_rate=math.nan), 'ramp_rate'),
    (dict(stroke_limit=-1.0), 'stroke_limit'),
    (dict(approach_force=300.0, force_limit=200.0, contact_threshold=1.0), 'approach_force'),
    (dict(contact_loss_time=-0.001), 'contact_loss_time'),
    (dict(contact_loss_time=math.inf), 'contact_loss_time'),
])
def test_bad_configuration_is_refused_with_reason(kwargs, words):
    with pytest.raises(ValueError, match=words):
        SupervisorConfig(**kwargs)


def test_loop_arithmetic_setpoint_hold_weight_and_tare():
    import math

    from flap_force_control.supervisor import (
        GRAVITY,
        LoopConfig,
        held_setpoint,
        outboard_weight,
        tare,
    )
    assert held_setpoint(None, 0.01, 0.02) is None
    assert held_setpoint((10.0, 100.0, 1000.0), 0.01, 0.02) == pytest.approx((11.05, 110.0, 1000.0))
    assert held_setpoint((10.0, 100.0, 0.0), 5.0, 0.02) == pytest.approx((12.0, 100.0, 0.0))
    assert held_setpoint((10.0, 100.0, 0.0), -1.0, 0.02) == (10.0, 100.0, 0.0)
    assert outboard_weight(1.0, 0.0) == GRAVITY and abs(outboard_weight(1.0, math.pi / 2)) < 1e-12
    offset, msg = tare([3.0, 3.0, math.nan, 3.0], 3, True, 'wait', 1.0, 0.0)
    assert offset == pytest.approx(3.0 + GRAVITY) and 'from 3 samples' in msg
    assert tare([3.0] * 5, 3, True, 'track', 0.0, 0.0) == (
        None, 'tare refused: the loop is engaged (track); tare with the wheel off the workpiece')
    assert tare([3.0] * 2, 3, True, 'wait', 0.0, 0.0)[0] is None
    assert tare([3.0] * 5, 3, False, 'safe', 0.0, 0.0)[0] is None
    assert LoopConfig().tilt_angle == math.pi / 2
    with pytest.raises(ValueError, match='tare_samples'):
        LoopConfig(tare_samples=0)


MS = 1_000_000   # [ns]


def test_stamps_give_dt_clamped_to_the_period_range():
    from flap_force_control.supervisor import DT_MAX_PERIODS, DT_MIN_PERIODS
    sup = Supervisor(period=1e-3)
    t = 1_700_000_000 * 1000 * MS
    assert sup.accept_sample(t, t + MS // 10) == 1e-3            # the first: the nominal period
    assert sup.accept_sample(t + 2 * MS, t + 2 * MS) == pytest.approx(2e-3)
    assert sup.accept_sample(t + 2 * MS + 10_000, t + 3 * MS) == DT_MIN_PERIODS * 1e-3  # 0.01 ms
    assert sup.accept_sample(t + 40 * MS, t + 40 * MS) == DT_MAX_PERIODS * 1e-3        # a gap
    assert sup.stamp_counts == {'stale_stamp': 0, 'bad_stamp': 0, 'dt_clamped': 2,
                                'clock_steps': 0}
    assert sup.stamp_detail == '' and sup.rejected == ''   # clamped, not refused


def test_a_backward_clock_step_restarts_the_stamp_history_instead_of_refusing_samples():
    """The clock of stamps and arrivals steps back 5 s (NTP step): the loop goes on.

    Before, every sample was refused as out of order until the clock had passed the old stamps
    again: 5 s of bad_stamp, the valve held safe.
    """
    sup = Supervisor(SupervisorConfig(watchdog_timeout=0.05), period=1e-3)
    t = 1_700_000_000 * 1000 * MS
    for k in range(5):
        assert sup.accept_sample(t + k * MS, t + k * MS + MS // 5) > 0
    back = t + 4 * MS - 5000 * MS
    assert sup.accept_sample(back, back + MS // 5) == pytest.approx(1e-3)   # nominal period
    assert sup.stamp_counts['clock_steps'] == 1 and sup.rejected == ''
    assert 'stepped back 5.000 s' in sup.stamp_detail
    assert sup.accept_sample(back + MS, back + MS) == pytest.approx(1e-3)
    assert sup.accept_sample(back, back + 2 * MS) == 0.0 and sup.rejected == 'bad_stamp'
    # a reordered datagram (1 ms before the previous) is still refused, not a clock step
    assert sup.stamp_counts['clock_steps'] == 1
    # samples that are old on arrival are stale, whatever the history
    assert sup.accept_sample(back - 200 * MS, back + 3 * MS) == 0.0
    assert sup.rejected == 'stale_stamp'


@pytest.mark.parametrize('stamp_ms, fault, words', [
    (None, 'bad_stamp', 'zero stamp'),
    (1100.0, 'bad_stamp', 'in the future'),     # 100 ms ahead of its arrival
    (900.0, 'stale_stamp', 'old on arrival'),   # 100 ms old, watchdog 50 ms
    (994.0, 'bad_stamp', 'out of order'),       # before the previous sample (995 ms)
    (995.0, 'bad_stamp', 'repeated'),
])
def test_a_sample_with_a_bad_stamp_is_refused_counted_and_named(stamp_ms, fault, words):
    sup = Supervisor(SupervisorConfig(watchdog_timeout=0.05, future_stamp_tolerance=0.002))
    now = 1000 * MS
    assert sup.accept_sample(995 * MS, now) > 0
    stamp = 0 if stamp_ms is None else int(stamp_ms * MS)
    assert sup.accept_sample(stamp, now) == 0.0
    assert sup.rejected == fault and sup.stamp_counts[fault] == 1
    assert sup.stamp_detail.startswith(fault) and words in sup.stamp_detail, sup.stamp_detail
    # a good sample after it: used, dt from the last accepted one, the rejection forgotten
    assert sup.accept_sample(996 * MS, now) == pytest.approx(1e-3)
    assert sup.rejected == ''


def test_future_stamp_within_tolerance_is_used():
    sup = Supervisor(SupervisorConfig(future_stamp_tolerance=0.002))
    assert sup.accept_sample(1001 * MS, 1000 * MS) > 0
    sup.config = SupervisorConfig(future_stamp_tolerance=0.0)   # live change takes effect
    assert sup.accept_sample(1003 * MS, 1002 * MS) == 0.0 and sup.rejected == 'bad_stamp'


def test_only_refused_samples_trip_the_watchdog_under_the_stamp_fault_and_good_data_resumes():
    sup = Supervisor(SupervisorConfig(watchdog_timeout=0.05, resume_hold=0.1, soft_touch=False))
    run(sup, 0.0, 300, force=30.0)
    assert sup.mode == 'track'
    # one refused sample while the previous good one is still fresh: no fault
    assert sup.accept_sample(0, 10 * MS) == 0.0
    out = sup.step(0.3, DT, 30.0, 0.01, 0.01, SP)
    assert out.engaged and out.fault == ''
    # nothing usable for longer than the watchdog: the fault is named after the refusal
    out = sup.step(0.36, DT, 30.0, 0.06, 0.01, SP)
    assert (out.mode, out.fault, out.engaged) == ('safe', 'bad_stamp', False)
    # good data again: resume after the hold, through the ramp
    assert sup.accept_sample(400 * MS, 400 * MS) > 0
    outs = run(sup, 0.4, 100, force=30.0)
    assert not outs[0].engaged and outs[0].fault == 'bad_stamp'   # recovering, still named
    out = sup.step(0.501, DT, 30.0, 0.0, 0.01, SP)
    assert out.engaged and out.mode == 'ramp'
    # never a sample at all: stale_force as before
    assert Supervisor().step(0.0, DT, None, None).fault == 'stale_force'


def test_implausible_reading_is_checked_before_the_force_limit():
    sup = Supervisor(SupervisorConfig(force_min=-300.0))
    assert sup.step(0.0, DT, -250.0, 0.0, None, SP).fault == 'force_limit'
    sup = Supervisor(SupervisorConfig(force_min=-20.0))
    assert sup.step(0.0, DT, -19.0, 0.0, None, SP).fault == ''
    assert sup.step(0.0, DT, -21.0, 0.0, None, SP).fault == 'implausible_force'


@pytest.mark.parametrize('kwargs, words', [
    (dict(force_min=0.0), 'force_min'),
    (dict(force_min=math.nan), 'force_min'),
    (dict(force_min=-math.inf), 'force_min'),
    (dict(future_stamp_tolerance=-1e-3), 'future_stamp_tolerance'),
    (dict(future_stamp_tolerance=math.inf), 'future_stamp_tolerance'),
])
def test_bad_plausibility_and_stamp_settings_are_refused(kwargs, words):
    with pytest.raises(ValueError, match=words):
        SupervisorConfig(**kwargs)


def test_trigger_setting_and_period_are_checked():
    from flap_force_control.supervisor import LoopConfig
    assert LoopConfig().trigger == 'sample'
    with pytest.raises(ValueError, match='trigger'):
        LoopConfig(trigger='interrupt')
    with pytest.raises(ValueError, match='period'):
        Supervisor(period=0.0)


class _Recorder:
    """A stub law and rate filter that records its calls."""

    def __init__(self):
        self.calls = []

    def reset(self):
        self.calls.append('reset')

    def update(self, *args):
        self.calls.append(('update', args[0]))
        return SimpleNamespace(command=4.2, limited=True) if len(args) > 2 else 0.0


def test_loop_step_engages_the_law_afresh_and_holds_the_safe_voltage_otherwise():
    """One period as the controller node and the path harness run it (supervisor.loop_step)."""
    sup, law, filt = Supervisor(SupervisorConfig(soft_touch=False)), _Recorder(), _Recorder()
    step = loop_step(sup, law, filt, 0.0, False, 0.0, DT, 30.0, 0.0, 0.01, SP)
    assert step.supervisor.mode == 'ramp' and (step.command, step.limited) == (4.2, True)
    assert law.calls == ['reset', ('update', 30.0)] and filt.calls == ['reset', ('update', 30.0)]
    step = loop_step(sup, law, filt, 0.0, True, DT, DT, 30.0, 0.0, 0.01, SP)   # no new reset
    assert law.calls[2:] == [('update', 30.0)] and filt.calls[2:] == [('update', 30.0)]
    # a fault: the safe voltage, the law untouched, the filter fed only with finite samples
    for force, fed in ((250.0, True), (math.nan, False), (None, False)):
        n_law, n_filt = len(law.calls), len(filt.calls)
        step = loop_step(sup, law, filt, -1.5, True, 2 * DT, DT, force, 0.0, 0.01, SP)
        assert not step.supervisor.engaged and step.output is None
        assert (step.command, step.limited) == (-1.5, False)
        assert len(law.calls) == n_law and len(filt.calls) == n_filt + fed
