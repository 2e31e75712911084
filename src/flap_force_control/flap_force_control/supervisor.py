"""Safety supervisor and soft-touch sequencing of the force loop (ROS-free core).

The controller node asks :class:`Supervisor` once per control period what the control law may do. It
decides between holding the valve in its safe state and letting the law run, and shapes the
reference the law tracks:

======== =====================================================================================
mode     meaning
======== =====================================================================================
safe     a fault is present (or was, until the measurement has been healthy for
         ``resume_hold``): the valve is held in its safe state (exhausted, no force)
wait     healthy, but no setpoint has arrived yet: valve safe, no fault
approach soft touch: the wheel is not yet in contact (or lost it); the law tracks the small
         ``approach_force``
ramp     in contact: the reference starts at the measured force and closes the gap to the
         setpoint at ``ramp_rate``; it moves with the setpoint where the setpoint moves away
         from it (bumpless), and never passes it
track    the reference is the setpoint with its derivatives
======== =====================================================================================

Faults, by name (the names appear on ``/diagnostics`` and in ``ValveCommand.fault``):

* ``stale_force``: no force sample for longer than ``watchdog_timeout`` (or none yet);
* ``non_finite_force``: the latest force sample is NaN or infinite;
* ``implausible_force``: the raw reading is below ``force_min``, the bottom of a compression
  sensor's range (a wiring or amplifier fault, not a force);
* ``force_limit``: ``|F| > force_limit``;
* ``stroke_limit``: the slide position is beyond ``stroke_limit`` (or not finite), when known;
* ``non_finite_setpoint``: the setpoint or one of its derivatives is not finite;
* ``stale_stamp``, ``bad_stamp``: no usable sample for ``watchdog_timeout`` while samples did
  arrive, the last of them refused by :meth:`Supervisor.accept_sample` for its header stamp
  (``stale_stamp``: older than ``watchdog_timeout`` on arrival; ``bad_stamp``: zero, more than
  ``future_stamp_tolerance`` in the future, or not after the previous sample's).

A sample refused for its stamp is not used (the loop goes on with the previous one, as if it had not
arrived) and is counted in :attr:`Supervisor.stamp_counts`; a single one (a reordered datagram)
does not interrupt the loop, a stream of them trips the watchdog under the stamp fault's name, and
the first good sample starts the resume. A step of the clock (stamps and arrivals on the same
clock, e.g. an NTP step) is not a stream of bad stamps: a backward step restarts the stamp history
(``clock_steps``), a forward one gives one clamped ``dt``; the loop goes on either way. The time
between two accepted samples' stamps is the law's ``dt``, clamped to ``[DT_MIN_PERIODS,
DT_MAX_PERIODS]`` nominal periods (counted as ``dt_clamped`` when outside).

After a fault the loop resumes only when the measurement has been healthy for ``resume_hold``, and
then always through ``approach`` (if not in contact) and ``ramp``: never with a jump to the
setpoint.

Loss of contact is no fault, but it is sequenced like one: in ``ramp`` or ``track``, with a
setpoint of at least ``approach_force``, a measured force below ``contact_threshold`` for
``contact_loss_time`` (the wheel lifted off: an edge, a retract of the CNC, a worn-through flap)
sends the loop back to ``approach`` (counted in :attr:`Supervisor.contact_losses`). Without it the
law would see the whole setpoint as error, open the valve fully and hit the surface at speed on
touch-down; with it the touch-down is as soft as the first one. Setpoints below
``approach_force`` (the path's end, a retract to 0 N) never count as a loss.

:class:`LoopConfig` holds the settings of the loop around the law and the supervisor (rate, safe
voltage, tool-weight compensation, tare, setpoint hold), and :func:`held_setpoint`,
:func:`outboard_weight` and :func:`tare` are the loop's arithmetic on the measurement and the
setpoint, and :func:`loop_step` is one period of the loop (supervisor, then the law or the safe
voltage), so the controller node only converts messages and the offline path harness runs the
same period.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from math import isfinite
from typing import Any, NamedTuple

from flap_force_common.config import ConfigMixin
from flap_force_common.realtime import check_priority

__all__ = ['DT_MAX_PERIODS', 'DT_MIN_PERIODS', 'ENGAGED_MODES', 'FAULTS', 'GRAVITY', 'MODES',
           'STAMP_FAULTS', 'TRIGGERS', 'LoopConfig', 'LoopStep', 'SupervisorConfig',
           'SupervisorOutput', 'Supervisor', 'held_setpoint', 'loop_step', 'outboard_weight',
           'tare']

MODES = ('safe', 'wait', 'approach', 'ramp', 'track')
#: Modes in which the control law runs.
ENGAGED_MODES = ('approach', 'ramp', 'track')
GRAVITY = 9.80665  # standard gravity [m/s^2]
FAULTS = ('stale_force', 'non_finite_force', 'implausible_force', 'force_limit', 'stroke_limit',
          'non_finite_setpoint', 'stale_stamp', 'bad_stamp')
#: Faults named after the stamps of refused samples (see :meth:`Supervisor.accept_sample`).
STAMP_FAULTS = ('stale_stamp', 'bad_stamp')
#: What runs the loop (:attr:`LoopConfig.trigger`).
TRIGGERS = ('sample', 'timer')
#: Range of the sample-to-sample ``dt`` the law gets, in nominal periods [-].
DT_MIN_PERIODS = 0.2
DT_MAX_PERIODS = 5.0


@dataclass(frozen=True)
class SupervisorConfig(ConfigMixin):
    """Limits and soft-touch settings of the force loop.

    Attributes
    ----------
    watchdog_timeout : float
        Largest age of the latest force sample [s] before ``stale_force``.
    force_limit : float
        Largest admissible ``|F|`` [N] before ``force_limit``.
    force_min : float
        Lowest plausible raw reading [N] (< 0) before ``implausible_force``.
    future_stamp_tolerance : float
        How far a sample's stamp may be ahead of its arrival [s] (clock offset) before
        ``bad_stamp``.
    stroke_limit : float
        Largest admissible slide position [m] before ``stroke_limit`` (inf disables the check).
    soft_touch : bool
        Approach with ``approach_force`` until contact, instead of ramping from the measured force.
    approach_force : float
        Reference while approaching the surface [N].
    contact_threshold : float
        Measured force that counts as contact [N]; must be below ``approach_force``.
    ramp_rate : float
        Rate at which the reference closes its gap to the setpoint after contact or a resume,
        on top of the setpoint's own motion away from it [N/s].
    resume_hold : float
        How long the measurement must be healthy before the loop resumes after a fault [s].
    contact_loss_time : float
        How long the force must stay below ``contact_threshold`` (setpoint at least
        ``approach_force``) before the loop re-enters ``approach`` [s]; 0 disables it.
    """

    watchdog_timeout: float = 0.05   # [s]
    force_limit: float = 200.0       # [N]
    force_min: float = -20.0         # [N]
    future_stamp_tolerance: float = 0.002  # [s]
    stroke_limit: float = 0.049      # [m]
    soft_touch: bool = True
    approach_force: float = 5.0      # [N]
    contact_threshold: float = 2.0   # [N]
    ramp_rate: float = 200.0         # [N/s]
    resume_hold: float = 0.1         # [s]
    contact_loss_time: float = 0.004  # [s]; 0: off (a lift-off stays in track)

    _prefix_reason = False

    def validate(self) -> str | None:
        """Return None when usable, else the reason why not."""
        for name in ('watchdog_timeout', 'force_limit', 'approach_force', 'contact_threshold',
                     'ramp_rate'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v <= 0:
                return f'{name} must be a finite number > 0, got {v!r}'
        if isinstance(self.force_min, bool) or not isinstance(self.force_min, (int, float)) \
                or not -math.inf < self.force_min < 0:
            return (f'force_min must be a finite number < 0 [N] (a healthy unloaded sensor reads '
                    f'about 0), got {self.force_min!r}')
        t = self.future_stamp_tolerance
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not 0 <= t < math.inf:
            return f'future_stamp_tolerance must be a finite number >= 0 [s], got {t!r}'
        if not isinstance(self.resume_hold, (int, float)) or not (0 <= self.resume_hold < math.inf):
            return f'resume_hold must be a finite number >= 0 [s], got {self.resume_hold!r}'
        v = self.contact_loss_time
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 <= v < math.inf):
            return f'contact_loss_time must be a finite number >= 0 [s], got {v!r}'
        if not isinstance(self.stroke_limit, (int, float)) or math.isnan(self.stroke_limit) \
                or self.stroke_limit <= 0:
            return f'stroke_limit must be > 0 [m] (inf disables it), got {self.stroke_limit!r}'
        if self.contact_threshold >= self.approach_force:
            return (f'contact_threshold ({self.contact_threshold} N) must be below approach_force '
                    f'({self.approach_force} N), or contact is never detected')
        if self.approach_force >= self.force_limit:
            return (f'approach_force ({self.approach_force} N) must be below force_limit '
                    f'({self.force_limit} N)')
        return None


@dataclass(frozen=True)
class LoopConfig(ConfigMixin):
    """Settings of the force loop around the law and the supervisor.

    The controller node's general parameters; SI units, the node states ``tilt_angle`` in deg.

    Attributes
    ----------
    controller_type : str
        Active control law (one of ``flap_force_control.controllers.CONTROLLER_NAMES``).
    trigger : str
        What runs the loop: ``'sample'`` (each accepted force sample, ``dt`` from the stamps; the
        timer is the watchdog) or ``'timer'`` (a timer at ``rate``, ``dt = 1/rate``, the latest
        sample).
    rate : float
        Control rate [Hz] of the timer; with ``trigger`` ``'sample'`` the nominal sample rate (the
        scale of the ``dt`` clamp and of late commands) and the watchdog's rate.
    safe_voltage : float
        Valve voltage of the safe state [V] (full exhaust: no force).
    tilt_source : str
        ``'parameter'`` (``tilt_angle``) or ``'joint_states'`` (the A axis).
    tilt_angle : float
        A-axis angle of the spindle axis from down-vertical [rad] (pi/2: horizontal).
    a_axis_joint : str
        Name of the A axis in ``joint_states``.
    tool_mass : float
        Mass outboard of the force sensor [kg].
    tare_samples : int
        Samples averaged by a tare [-].
    frame_id : str
        ``frame_id`` of the published messages.
    setpoint_hold_max : float
        Longest time the latest setpoint is carried forward with its derivatives [s].
    rt_priority : int
        ``SCHED_FIFO`` priority of the node's process (0: time-shared;
        :mod:`flap_force_common.realtime`) [-].
    """

    controller_type: str = 'afsmc'
    trigger: str = 'sample'
    rate: float = 1000.0             # [Hz]
    safe_voltage: float = 0.0        # [V]
    tilt_source: str = 'parameter'
    tilt_angle: float = math.pi / 2  # [rad]
    a_axis_joint: str = 'A'
    tool_mass: float = 0.0           # [kg]
    tare_samples: int = 200          # [-]
    frame_id: str = 'tool_contact'
    setpoint_hold_max: float = 0.02  # [s]
    rt_priority: int = 0             # [-]

    _prefix_reason = False

    def validate(self) -> str | None:
        """Return None when usable, else the reason why not."""
        if not (isinstance(self.rate, float) and math.isfinite(self.rate) and self.rate > 0):
            return f'rate must be a finite number > 0 [Hz], got {self.rate!r}'
        if self.trigger not in TRIGGERS:
            return f"trigger must be 'sample' or 'timer', got {self.trigger!r}"
        if self.tilt_source not in ('parameter', 'joint_states'):
            return f"tilt_source must be 'parameter' or 'joint_states', got {self.tilt_source!r}"
        if isinstance(self.tare_samples, bool) or not isinstance(self.tare_samples, int) \
                or self.tare_samples < 1:
            return f'tare_samples must be an integer >= 1, got {self.tare_samples!r}'
        reason = check_priority(self.rt_priority)
        if reason:
            return reason
        for name in ('safe_voltage', 'tilt_angle', 'tool_mass', 'setpoint_hold_max'):
            v = getattr(self, name)
            if not math.isfinite(v) or (name in ('tool_mass', 'setpoint_hold_max') and v < 0):
                return (f'{name} must be a finite number'
                        f'{" >= 0" if name != "safe_voltage" else ""}, got {v!r}')
        return None


def held_setpoint(setpoint, age: float, hold_max: float):
    """Carry the setpoint ``(F, dF/dt, d2F/dt2)`` forward by ``age`` [s].

    The age is clipped to ``[0, hold_max]``; the setpoint is carried with its own derivatives
    (second-order hold), so a setpoint stream slower
    than the control rate gives a smooth reference; None stays None.
    """
    if setpoint is None:
        return None
    f, df, ddf = setpoint
    age = min(max(age, 0.0), hold_max)
    return (f + df * age + 0.5 * ddf * age * age, df + ddf * age, ddf)


def outboard_weight(tool_mass: float, tilt: float) -> float:
    """Weight of the mass outboard of the sensor along the sensor axis [N].

    At the A-axis angle ``tilt`` [rad] from down-vertical; the sensor reads minus this (hanging
    down: ``-m g``).
    """
    return tool_mass * GRAVITY * math.cos(tilt)


def tare(raw_samples, needed: int, fresh: bool, mode: str, tool_mass: float, tilt: float):
    """Tare from raw force samples taken off the workpiece.

    Returns ``(offset [N], message)``, or ``(None, reason)`` when refused (the loop is engaged in
    ``mode``, fewer than ``needed`` finite
    samples, or the latest one is not ``fresh``). The offset is the samples' mean plus the outboard
    weight, so that the compensated reading ``raw - offset + weight`` is zero.
    """
    if mode in ENGAGED_MODES:
        return None, (f'tare refused: the loop is engaged ({mode}); tare with the wheel off the '
                      'workpiece')
    samples = [s for s in raw_samples if math.isfinite(s)]
    if len(samples) < needed or not fresh:
        return None, f'tare refused: need {needed} recent force samples, have {len(samples)}'
    offset = sum(samples) / len(samples) + outboard_weight(tool_mass, tilt)
    return offset, f'tare offset {offset:.4f} N from {len(samples)} samples'


class SupervisorOutput(NamedTuple):
    """What the law may do this period.

    Immutable; a named tuple, which costs a third of a frozen dataclass to build (once per step).

    Attributes
    ----------
    mode : str
        One of :data:`MODES`.
    fault : str
        Name of the active fault (one of :data:`FAULTS`), or ``''``.
    engaged : bool
        True when the control law runs (approach, ramp, track); False: command the safe state.
    reference, reference_rate, reference_accel : float
        Reference force [N] and its derivatives [N/s], [N/s^2] for the law (NaN when not engaged).
    """

    mode: str
    fault: str
    engaged: bool
    reference: float
    reference_rate: float
    reference_accel: float


class Supervisor:
    """Fault detection, resume hold and soft-touch reference shaping (see module docstring).

    Parameters
    ----------
    config : SupervisorConfig, optional
        Limits and soft-touch settings (replaceable at run time: assign :attr:`config`).
    period : float
        Nominal sample or control period [s]: the ``dt`` of the first accepted sample and the scale
        of the ``dt`` clamp of :meth:`accept_sample`.
    """

    def __init__(self, config: SupervisorConfig | None = None, period: float = 1e-3):
        if not (isinstance(period, float) and math.isfinite(period) and period > 0):
            raise ValueError(f'period must be a finite number > 0 [s], got {period!r}')
        self.period = period
        self._dt_min = DT_MIN_PERIODS * period
        self._dt_max = DT_MAX_PERIODS * period
        self.config = config or SupervisorConfig()
        self.reset()

    @property
    def config(self) -> SupervisorConfig:
        """The limits in use; assigning a new configuration takes effect at the next call."""
        return self._config

    @config.setter
    def config(self, config: SupervisorConfig) -> None:
        self._config = config
        self._watchdog_ns = config.watchdog_timeout * 1e9
        self._future_ns = config.future_stamp_tolerance * 1e9

    def reset(self) -> None:
        """Back to ``wait`` with no history (the next healthy period starts the resume hold)."""
        self.mode = 'wait'
        self.fault = ''
        self._healthy_since = None
        self._ref = 0.0
        self._sp_prev = None   # the setpoint of the previous ramp period (None: not ramping)
        self._was_engaged = False
        #: Number of times a fault interrupted the loop after it had first engaged [-].
        self.fault_count = 0
        #: Number of losses of contact that sent the loop back to ``approach`` [-].
        self.contact_losses = 0
        self._below_since = None
        self._prev_stamp = None
        #: Fault name of the last sample refused since the last accepted one (``''``: none).
        self.rejected = ''
        #: Refused samples by fault name, and the accepted ones whose ``dt`` was clamped [-].
        self.stamp_counts = {'stale_stamp': 0, 'bad_stamp': 0, 'dt_clamped': 0, 'clock_steps': 0}
        #: Why the last refused sample was refused, in words (``''``: none yet).
        self.stamp_detail = ''

    def accept_sample(self, stamp: int, arrival: int) -> float:
        """Check a force sample's header stamp against its arrival; return its ``dt`` or 0.

        Parameters
        ----------
        stamp : int
            The sample's header stamp [ns].
        arrival : int
            When it arrived [ns], on the clock of the stamps.

        Returns
        -------
        float
            ``dt`` [s] since the previous accepted sample, clamped to ``[DT_MIN_PERIODS,
            DT_MAX_PERIODS]`` periods (the first sample: the nominal period); 0.0 when the sample
            must not be used: its stamp is zero, more than ``future_stamp_tolerance`` ahead of its
            arrival, older than ``watchdog_timeout`` on arrival, or not after the previous accepted
            one. Then :attr:`rejected` names the fault and :attr:`stamp_counts` counts it.
            A sample more than ``watchdog_timeout`` before the previous one but current on its
            arrival is a backward step of the clock: it is used (``dt`` the nominal period), the
            stamp history restarts from it and ``clock_steps`` counts it; a forward step gives
            one ``dt`` clamped to ``DT_MAX_PERIODS``.
        """
        prev = self._prev_stamp
        if (prev is not None and prev - stamp > self._watchdog_ns and stamp > 0
                and -self._watchdog_ns <= stamp - arrival <= self._future_ns):
            # Far before the previous sample yet current on arrival: the clock of stamps and
            # arrivals stepped back (NTP/PTP step, sim time restarted). Refusing every sample
            # until the clock passes the old stamps again would hold the valve safe that long;
            # start the stamp history afresh instead (dt of this sample: the nominal period).
            self.stamp_counts['clock_steps'] += 1
            self.stamp_detail = (f'clock stepped back {1e-9 * (prev - stamp):.3f} s: stamp '
                                 f'history restarted')
            self._prev_stamp = stamp
            self.rejected = ''
            return self.period
        if stamp <= 0 or stamp - arrival > self._future_ns or arrival - stamp > self._watchdog_ns \
                or (prev is not None and stamp <= prev):
            return self._refuse(stamp, arrival, prev)
        self._prev_stamp = stamp
        self.rejected = ''
        if prev is None:
            return self.period
        dt = (stamp - prev) * 1e-9
        if self._dt_min <= dt <= self._dt_max:
            return dt
        self.stamp_counts['dt_clamped'] += 1
        return self._dt_min if dt < self._dt_min else self._dt_max

    def _refuse(self, stamp: int, arrival: int, prev) -> float:
        if stamp <= 0:
            name, why = 'bad_stamp', 'zero stamp' if stamp == 0 else 'negative stamp'
        elif stamp - arrival > self._future_ns:
            name, why = 'bad_stamp', f'{1e-6 * (stamp - arrival):.3f} ms in the future'
        elif arrival - stamp > self._watchdog_ns:
            name, why = 'stale_stamp', f'{1e-6 * (arrival - stamp):.3f} ms old on arrival'
        else:
            name = 'bad_stamp'
            why = ('repeated stamp' if stamp == prev else
                   f'out of order, {1e-6 * (prev - stamp):.3f} ms before the previous sample')
        self.rejected = name
        self.stamp_counts[name] += 1
        self.stamp_detail = f'{name}: {why}'
        return 0.0

    def check(self, force, force_age, position=None, setpoint=None, raw=None) -> str:
        """Name of the first fault present, or ``''`` (see :data:`FAULTS`).

        ``raw``: the sensor's reading before tare and weight compensation (the plausibility check's
        input; None: ``force``).
        """
        c = self._config
        if force is None or force_age is None or not force_age <= c.watchdog_timeout:
            return self.rejected or 'stale_force'
        if not isfinite(force):
            return 'non_finite_force'
        if (force if raw is None else raw) < c.force_min:
            return 'implausible_force'
        if abs(force) > c.force_limit:
            return 'force_limit'
        if position is not None and not (math.isfinite(position) and position <= c.stroke_limit):
            return 'stroke_limit'
        if setpoint is not None and not (isfinite(setpoint[0]) and isfinite(setpoint[1])
                                         and isfinite(setpoint[2])):
            return 'non_finite_setpoint'
        return ''

    def step(self, t: float, dt: float, force, force_age, position=None,
             setpoint=None, raw=None) -> SupervisorOutput:
        """Advance one control period.

        Parameters
        ----------
        t : float
            Current time [s] (monotonic).
        dt : float
            Control period [s].
        force : float or None
            Latest measured force [N] (None: none received yet).
        force_age : float or None
            Age of that sample [s].
        position : float, optional
            Slide position [m], when a position sensor exists.
        setpoint : tuple of 3 floats, optional
            Setpoint ``(F_d [N], dF_d/dt [N/s], d2F_d/dt2 [N/s^2])``; None before the first one.
        raw : float, optional
            The sensor's reading before compensation [N], for ``implausible_force`` (None: the
            check uses ``force``).
        """
        c = self._config
        fault = self.check(force, force_age, position, setpoint, raw)
        nan = math.nan
        if fault:
            if fault != self.fault and self._was_engaged:
                self.fault_count += 1  # an interruption of a loop that had been running
            self.fault = fault
            self.mode = 'safe'
            self._healthy_since = None
            self._below_since = None
            self._sp_prev = None
            return SupervisorOutput('safe', fault, False, nan, nan, nan)
        if self.mode in ('safe', 'wait'):
            if self._healthy_since is None:
                self._healthy_since = t
            if self.mode == 'safe' and t - self._healthy_since < c.resume_hold - 1e-9:
                return SupervisorOutput('safe', self.fault, False, nan, nan, nan)  # recovering
            self.fault = ''
            if setpoint is None:
                self.mode = 'wait'
                return SupervisorOutput('wait', '', False, nan, nan, nan)
            self._ref = max(0.0, force)
            self.mode = 'approach' if c.soft_touch and force < c.contact_threshold else 'ramp'
            self._was_engaged = True
        if setpoint is None:  # setpoint lost after start: keep the last reference, no motion
            return SupervisorOutput(self.mode, '', True, self._ref, 0.0, 0.0)
        sp, sp_rate, sp_accel = setpoint
        if self.mode == 'approach':
            if force >= c.contact_threshold:
                self.mode = 'ramp'
                self._ref = max(self._ref, force)
            else:
                return self._move_towards(min(c.approach_force, sp) if sp > 0 else 0.0, dt,
                                          'approach')
        if c.soft_touch and c.contact_loss_time > 0.0 and sp >= c.approach_force:
            if force >= c.contact_threshold:
                self._below_since = None
            elif self._below_since is None:
                self._below_since = t
            elif t - self._below_since >= c.contact_loss_time - 1e-9:
                # lifted off: approach again from the force now (no jump), ramp on contact
                self._below_since = None
                self.contact_losses += 1
                self.mode = 'approach'
                self._sp_prev = None
                self._ref = min(self._ref, max(0.0, force))
                return self._move_towards(min(c.approach_force, sp), dt, 'approach')
        else:
            self._below_since = None
        if self.mode == 'ramp':
            # Close the gap to the setpoint at ramp_rate, and where the setpoint moves away from
            # the reference move with it (a re-contact on a path's rising flank joins the flank
            # in gap / ramp_rate instead of chasing it at ramp_rate alone). Where the setpoint
            # moves towards the reference, the reference does not follow it: the two meet, and
            # the reference never passes the setpoint nor leaves [min, max] of the two. For a
            # constant setpoint this is the plain ramp at ramp_rate.
            ref = self._ref
            follow = 0.0
            if self._sp_prev is not None:
                d_sp = sp - self._sp_prev
                if d_sp * (self._sp_prev - ref) > 0.0:   # moving away from the reference
                    follow = d_sp
            step = c.ramp_rate * dt
            moved = ref + follow
            closed = min(max(sp - moved, -step), step)
            self._ref = moved + closed
            self._sp_prev = sp
            if abs(sp - self._ref) <= 1e-9:
                self.mode = 'track'
                self._sp_prev = None
                return SupervisorOutput('track', '', True, sp, sp_rate, sp_accel)
            closing = closed / dt if dt > 0 else 0.0
            if follow:
                return SupervisorOutput('ramp', '', True, self._ref, sp_rate + closing, sp_accel)
            return SupervisorOutput('ramp', '', True, self._ref, closing, 0.0)
        self._ref = sp
        return SupervisorOutput('track', '', True, sp, sp_rate, sp_accel)

    def _move_towards(self, target: float, dt: float, mode: str) -> SupervisorOutput:
        step = self.config.ramp_rate * dt
        delta = min(max(target - self._ref, -step), step)
        self._ref += delta
        return SupervisorOutput(mode, '', True, self._ref, delta / dt if dt > 0 else 0.0, 0.0)


class LoopStep(NamedTuple):
    """One period of the force loop (:func:`loop_step`).

    Attributes
    ----------
    supervisor : SupervisorOutput
        What the supervisor decided.
    output : object or None
        The law's output (None in the safe state).
    command : float
        Valve command [V]: the law's, or the safe voltage.
    limited : bool
        The law's command was clipped.
    """

    supervisor: SupervisorOutput
    output: Any
    command: float
    limited: bool


def loop_step(supervisor: Supervisor, law, rate_filter, safe_voltage: float, was_engaged: bool,
              t: float, dt: float, force, force_age, position=None, setpoint=None,
              raw=None) -> LoopStep:
    """Run one period of the force loop: the supervisor, then the law or the safe voltage.

    Engaging (``was_engaged`` False, the supervisor engaged now) starts the law and the rate
    filter afresh: no transfer from the exhaust voltage, which would hold the valve open to
    exhaust while the blend decays; the supervisor's approach and ramp keep the start soft. In
    the safe state the rate filter still sees every finite sample.

    Parameters
    ----------
    supervisor : Supervisor
    law
        The control law (``update(force, rate, r, dr, ddr, dt)``, ``reset()``).
    rate_filter
        Measured-rate filter (``update(force, dt)``, ``reset()``).
    safe_voltage : float
        Valve command in the safe state [V].
    was_engaged : bool
        The previous period's mode was one of :data:`ENGAGED_MODES`.
    t, dt, force, force_age, position, setpoint, raw
        As for :meth:`Supervisor.step`.
    """
    sup = supervisor.step(t, dt, force, force_age, position, setpoint, raw)
    if sup.engaged:
        if not was_engaged:
            law.reset()
            rate_filter.reset()
        rate = rate_filter.update(force, dt)
        out = law.update(force, rate, sup.reference, sup.reference_rate, sup.reference_accel, dt)
        return LoopStep(sup, out, out.command, out.limited)
    if force is not None and force - force == 0.0:   # finite
        rate_filter.update(force, dt)
    return LoopStep(sup, None, safe_voltage, False)
