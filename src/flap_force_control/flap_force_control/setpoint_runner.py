"""Online force-setpoint generator (ROS-free).

Clock, path progress, end of path, one reference filter.

The core of the ``setpoint_generator`` node (:mod:`flap_force_control.nodes.setpoint_node`, which
only converts parameters and messages). It builds on the setpoint core
(:mod:`flap_force_control.setpoint`:
profiles, strategies, limits, reference filter, :class:`~flap_force_control.setpoint.PathSetpoint`)
and the path geometry (:mod:`flap_force_control.path`), and adds what a running generator needs, in
:class:`SetpointRunner`:

* a clock: the profile time ``t - t_0`` since the last (re)start, ``t_0`` the restart time [s] and
  ``start_delay`` the wait before the profile (or the path) begins [s];
* the one online path follower of the suite: progress along the path, integrated online so that the
  feed override can change at run time without a jump::

      ds/dt = k v(s)          (progress_source = time; k = feed_override [-], v the path's feed
      [m/s]) s = tracker(x, y, z)    (progress_source = joint_states; monotone, ProgressTracker) [m]

* the target at the previewed arc length ``s_p = s + k v(s) T_lead`` [m] (wrapped to the start when
  looping), ``F_t = clip(strategy(R(s_p)), f_min, f_max)`` [N], followed in time by one online
  :class:`~flap_force_control.setpoint.ReferenceFilter` (force, rate and acceleration continuous,
  ``|dF/dt| <= rate_max``, ``|d2F/dt2| <= accel_max``); the same filter is seeded from the last
  output
  on every restart, so mode switches, loops and the end-of-path lift-off are continuous in force and
  rate;
* the end of the path (``at_end``): ``end_force`` (go, rate limited, to the end force; 0 N lifts
  off),
  ``hold`` (keep the target at the path end) or ``loop`` (start the next pass; in joint_states mode
  when the position is back near the path start).

Step, sine and ramp are produced exactly as the core evaluates them (the paper's references), force
clipped to ``[0, f_max]`` (derivatives 0 while clipped); ``filter_profiles`` passes them through the
reference filter as well. ``f_min`` is the path's contact floor and does not apply to the profiles.

The parameters of the node are specified here (:data:`SPECS`, ROS-free
:class:`~flap_force_common.params.ParamSpec`); :func:`build` turns their values into the runner's
objects through :func:`~flap_force_common.params.config_from_values`. A spec that maps onto a
configuration field takes its default from that dataclass (:data:`CONFIG_SPECS`), so each default is
written once.

No rclpy and no ROS message types in this module: it runs, and is tested, on plain Python.
"""
from __future__ import annotations

import dataclasses
import inspect
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from flap_force_common.config import ConfigMixin
from flap_force_common.params import ParamSpec, config_from_values
from flap_force_sim.contact import ContactModel, ContactParams

from .excitation import EXCITATION_KINDS, ExcitationProfile
from .path import MM, PolishPath, ProgressTracker
from .setpoint import (
    SHAPING_MODES,
    ConstantProfile,
    ForceLimits,
    ForceStrategy,
    PathSetpoint,
    RampProfile,
    ReferenceFilter,
    SetpointSample,
    SineProfile,
    StepProfile,
)

__all__ = ['GeneratorConfig', 'LimitActivity', 'SetpointRunner', 'Build', 'build', 'SPECS',
           'SPECS_BY_NAME', 'CONFIG_SPECS', 'sample_path_file', 'MODES', 'PROGRESS_SOURCES',
           'AT_END', 'STRATEGIES']

PACKAGE = 'flap_force_control'
SAMPLE_PATH = 'paths/blade_section.csv'
MODES = ('step', 'sine', 'ramp', 'path', 'excitation')
PROGRESS_SOURCES = ('time', 'joint_states')
AT_END = ('end_force', 'hold', 'loop')
STRATEGIES = ('constant_force', 'constant_pressure', 'constant_infeed')
_END_TOL = 1e-6  # progress within this of the path length counts as the end [m]


# ------------------------------------------------------------------------------------------------
# run-time settings of the generator
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GeneratorConfig(ConfigMixin):
    """Settings of :class:`SetpointRunner` beyond the core's profiles, strategy and limits.

    Parameters
    ----------
    mode : str
        ``step``, ``sine``, ``ramp``, ``path`` or ``excitation`` (the commissioning excitation
        of :class:`~flap_force_control.excitation.ExcitationProfile`).
    progress_source : str
        ``time`` (progress from the feed) or ``joint_states`` (from the CNC position).
    start_delay : float
        Wait after a (re)start before the profile or the path begins [s], >= 0.
    filter_profiles : bool
        Pass step, sine and ramp through the reference filter too.
    feed_override : float
        Factor on the path's feed [-], > 0.
    default_feed : float
        Feed where the path file has none [m/s], > 0.
    lead_time : float
        Preview of the target along the path [s], >= 0.
    at_end : str
        ``end_force``, ``hold`` or ``loop``.
    end_force : float
        Force after the path with ``at_end = end_force`` [N], in ``[0, f_max]``.
    f_max : float
        Upper force limit of the profiles [N] (the path's is that of its ForceLimits).
    max_path_distance : float
        CNC positions farther than this from the path are reported, and do not restart a loop [m],
        > 0.
    search_window : float
        Forward search window of the position tracker [m], > 0.
    tracked_offset : float
        Distance of the tracked point from the contact point along the surface normal [m].
    shaping : str
        Path setpoint: ``preview`` publishes the target shaped for the actuator
        (:meth:`~flap_force_control.setpoint.PathSetpoint.shaped_at`: its rates and
        acceleration times ``shaping_margin``, anticipating up to ``shaping_horizon``);
        ``filter`` publishes the reference filter chasing the target previewed by
        ``lead_time``. Default preview, on the evidence in docs/controllers.md ("Along the
        blade path").

    Raises
    ------
    ValueError
        From ``__post_init__`` with the reason :meth:`validate` gives.
    """

    mode: str = 'step'
    progress_source: str = 'time'
    start_delay: float = 0.0
    filter_profiles: bool = False
    feed_override: float = 1.0
    default_feed: float = 2.5e-3
    lead_time: float = 0.1
    at_end: str = 'end_force'
    end_force: float = 0.0
    f_max: float = 150.0
    max_path_distance: float = 2e-3
    search_window: float = 5e-3
    tracked_offset: float = 0.0
    shaping: str = 'preview'

    _prefix_reason = False

    def validate(self) -> str | None:
        """Return None when the settings are consistent, otherwise the reason (str)."""
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type in ('str', str):
                if not isinstance(v, str):
                    return f'{f.name} must be a string, got {v!r}'
            elif f.type in ('bool', bool):
                if not isinstance(v, bool):
                    return f'{f.name} must be a bool, got {v!r}'
            elif isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                return f'{f.name} must be a finite number, got {v!r}'
        for name, allowed in (('mode', MODES), ('progress_source', PROGRESS_SOURCES),
                              ('at_end', AT_END), ('shaping', SHAPING_MODES)):
            if getattr(self, name) not in allowed:
                return f'{name} must be one of {", ".join(allowed)}, got {getattr(self, name)!r}'
        for name in ('feed_override', 'default_feed', 'max_path_distance', 'search_window'):
            if not getattr(self, name) > 0:
                return f'{name} must be > 0, got {getattr(self, name)!r}'
        for name in ('start_delay', 'lead_time', 'end_force'):
            if getattr(self, name) < 0:
                return f'{name} must be >= 0, got {getattr(self, name)!r}'
        if self.end_force > self.f_max:
            return f'end_force ({self.end_force} N) must not exceed f_max ({self.f_max} N)'
        return None


@dataclass
class LimitActivity:
    """Which limits acted on a setpoint (one step) or over a reporting period (or-ed).

    Attributes
    ----------
    force : bool
        The target was clipped to ``[f_min, f_max]`` (path) or ``[0, f_max]`` (profiles).
    rate : bool
        ``|dF/dt|`` was at ``rate_max``.
    accel : bool
        ``|d2F/dt2|`` was at ``accel_max``.
    """

    force: bool = False
    rate: bool = False
    accel: bool = False

    def merge(self, other: 'LimitActivity'):
        """Or ``other`` into this record."""
        self.force |= other.force
        self.rate |= other.rate
        self.accel |= other.accel


# ------------------------------------------------------------------------------------------------
# the runner
# ------------------------------------------------------------------------------------------------
class SetpointRunner:
    """Online force-setpoint generator: clock, path progress, end of path, reference filter.

    Call :meth:`restart` once, then :meth:`step` at the publishing rate with the current time; with
    ``progress_source = joint_states`` feed the CNC position with :meth:`set_position`.

    Parameters
    ----------
    config : GeneratorConfig
        Mode, progress source, feed override, lead time, end of path.
    profiles : dict
        ``{'step': StepProfile, 'sine': SineProfile, 'ramp': RampProfile or ConstantProfile,
        'excitation': ExcitationProfile}`` with their ``start_time`` equal to
        ``config.start_delay`` [s] (only the active mode's is needed).
    path_setpoint : PathSetpoint
        Path, contact model, strategy and limits of the path mode (its ``limits`` also set the
        reference filter's rate [N/s] and acceleration [N/s^2] limits and bandwidth [rad/s]).

    Attributes
    ----------
    s : float
        Progress along the path [m].
    passes : int
        Completed passes of the path since the last restart.
    last : SetpointSample or None
        The latest setpoint.
    activity : LimitActivity
        Limit activity since the caller last replaced it.
    position : ndarray, shape (3,), or None
        Latest CNC position [m].
    path_distance : float
        Distance of the latest position from the path [m] (NaN before one).
    positions_used : int
        Positions the tracker has used.
    """

    def __init__(self, config: GeneratorConfig, profiles: Mapping[str, Any],
                 path_setpoint: PathSetpoint):
        self.config = config
        self.profiles = dict(profiles)
        self.ps = path_setpoint
        self.tracker = self._new_tracker()
        self.filter = ReferenceFilter(path_setpoint.limits)
        self.t0 = 0.0           # time of the last restart [s]
        self.t_prev = None      # time of the previous step [s]
        self.s = 0.0            # progress along the path [m]
        self.passes = 0         # completed passes since the restart
        self.at_path_end = False  # held at the end of the path (not looping)
        self.last: SetpointSample | None = None
        self.activity = LimitActivity()
        self.position = None    # latest CNC position [m], shape (3,)
        self._position_new = False
        self.path_distance = math.nan  # distance of the latest position from the path [m]
        self.positions_used = 0
        self._seeded = False    # the filter has a state to continue from
        self._locked = False    # preview shaping: the output is on the shaped trajectory
        self._join = None       # preview shaping: (e_0, e_0', time) of the join, or None

    # ---------------------------------------------------------------------------- configuration
    @property
    def path(self) -> PolishPath:
        """The active path."""
        return self.ps.path

    def _new_tracker(self) -> ProgressTracker:
        return ProgressTracker(self.ps.path, window=self.config.search_window,
                               offset=self.config.tracked_offset)

    def reconfigure(self, config: GeneratorConfig, profiles: Mapping[str, Any],
                    path_setpoint: PathSetpoint, restart_at: float | None = None,
                    restart_path: bool = False):
        """Swap in new settings, keeping the output continuous.

        Parameters
        ----------
        config, profiles, path_setpoint
            As for the constructor.
        restart_at : float, optional
            Restart the profile clock (and the path) at this time [s].
        restart_path : bool
            Restart the path progress at its start (new path file or progress source).
        """
        self.config = config
        self.profiles = dict(profiles)
        old_path = self.ps.path
        self.ps = path_setpoint
        self.tracker = self._new_tracker()
        self._locked = False   # a new shaped trajectory is joined without a jump
        self._join = None
        f = self.filter
        self.filter = ReferenceFilter(path_setpoint.limits)
        self.filter.reset(f.x, f.v)
        self.filter.a = float(np.clip(f.a, -path_setpoint.limits.accel_max,
                                      path_setpoint.limits.accel_max))
        if restart_at is not None:
            self.restart(restart_at)
        elif restart_path or path_setpoint.path is not old_path:
            self._restart_path()
        else:
            self.s = min(self.s, self.path.length)
            self.tracker.reset(self.s)

    def restart(self, t: float):
        """Restart the profile clock and the path at time ``t`` [s]; the filter keeps its state."""
        self.t0 = float(t)
        self.t_prev = self.t0
        self._restart_path()

    def _restart_path(self):
        self.s = 0.0
        self.passes = 0
        self.at_path_end = False
        self.tracker.reset(0.0)
        self._seeded = self.last is not None
        self._locked = False
        self._join = None

    def set_position(self, xyz):
        """Set the latest CNC position (X, Y, Z) of the tracked point in the path frame [m].

        A non-finite one is ignored.
        """
        q = np.asarray(xyz, dtype=float).reshape(3)
        if np.all(np.isfinite(q)):
            self.position = q
            self._position_new = True

    @property
    def progress(self) -> float:
        """Arc length / path length in path mode, in [0, 1]; 0 otherwise [-]."""
        if self.config.mode != 'path':
            return 0.0
        return float(min(max(self.s / self.path.length, 0.0), 1.0))

    @property
    def path_complete(self) -> bool:
        """True once a full pass of the path is done since the last restart (path mode only)."""
        return self.config.mode == 'path' and self.passes > 0

    # ------------------------------------------------------------------------------ one step
    def step(self, t: float) -> tuple[SetpointSample, LimitActivity]:
        """Setpoint at time ``t``.

        Parameters
        ----------
        t : float
            Current time [s] (non-decreasing; a step back is taken as no time passing).

        Returns
        -------
        (SetpointSample, LimitActivity)
            Force [N], rate [N/s], acceleration [N/s^2], arc length [mm], signed radius [mm]; and
            which limits acted.
        """
        t = float(t)
        dt = 0.0 if self.t_prev is None else max(t - self.t_prev, 0.0)
        self.t_prev = t
        if self.config.mode == 'path':
            sample, act = self._path_step(t, dt)
        else:
            sample, act = self._profile_step(t, dt)
        self.last = sample
        self.activity.merge(act)
        return sample, act

    def _filter(self, r: float, dt: float, act: LimitActivity):
        f = self.filter
        if not self._seeded:
            f.reset(r)
            self._seeded = True
        elif dt > 0:
            f.step(r, dt)
        lim = f.limits
        act.rate = abs(f.v) >= lim.rate_max * (1.0 - 1e-9)
        act.accel = abs(f.a) >= lim.accel_max * (1.0 - 1e-9)
        return f.x, f.v, f.a

    def _profile_step(self, t, dt):
        cfg = self.config
        prof = self.profiles[cfg.mode]
        tr = t - self.t0
        act = LimitActivity()
        if cfg.mode == 'sine' and tr < cfg.start_delay:
            F, _, _ = prof.evaluate(cfg.start_delay)   # hold the start value until the start
            dF = ddF = 0.0
        else:
            F, dF, ddF = prof.evaluate(tr)
        F, dF, ddF = float(F), float(dF), float(ddF)
        lo = -math.inf if getattr(prof, 'allow_negative', False) else 0.0
        if F > cfg.f_max or F < lo:
            F = min(max(F, lo), cfg.f_max)
            dF = ddF = 0.0
            act.force = True
        if cfg.filter_profiles:
            F, dF, ddF = self._filter(F, dt, act)
        else:
            f = self.filter  # keep the filter on the output for a continuous switch later
            f.reset(F, dF)
            f.a = float(np.clip(ddF, -f.limits.accel_max, f.limits.accel_max))
            self._seeded = True
        return SetpointSample(F, dF, ddF, 0.0, math.inf), act

    def _path_step(self, t, dt):
        """Follow the path online: advance ``s`` (feed or position), preview, limit, filter."""
        cfg, ps, path = self.config, self.ps, self.path
        L = path.length
        loop = cfg.at_end == 'loop'
        if cfg.progress_source == 'time':
            if t - self.t0 >= cfg.start_delay and not self.at_path_end:
                h = min(dt, t - self.t0 - cfg.start_delay)
                self.s += cfg.feed_override * self._feed(self.s) * h
                if self.s >= L - _END_TOL:
                    self.passes += 1
                    if loop:
                        self.s = self.s - L if self.s > L else 0.0
                        self.s = min(self.s, L)
                        self._locked, self._join = False, None  # shaped: join the next pass
                    else:
                        self.s = L
                        self.at_path_end = True
        elif self._position_new:
            self._position_new = False
            self._track(self.position, L, loop)
        act = LimitActivity()
        if self.at_path_end and cfg.at_end == 'end_force':
            r = cfg.end_force
        elif cfg.shaping == 'preview':
            return self._shaped_step(dt, act)
        else:
            s_p = self.s + cfg.feed_override * self._feed(self.s) * cfg.lead_time
            if s_p > L:
                s_p = (s_p - L) % L if loop else L
            r = float(ps.target_force(s_p))
            raw = float(ps.raw_force(s_p))
            act.force = raw < ps.limits.f_min or raw > ps.limits.f_max
        x, v, a = self._filter(r, dt, act)
        R = float(path.radius_at(self.s))
        return SetpointSample(x, v, a, self.s / MM, R / MM), act

    def _shaped_step(self, dt, act):
        """Preview shaping: publish the shaped setpoint at the current arc length.

        After a restart or a reconfiguration the output joins the shaped trajectory without a
        jump: the difference ``e`` between the previous output and the trajectory (force and
        rate) decays critically damped at the reference filter's bandwidth ``w``,
        ``e(t) = (e_0 + (e_0' + w e_0) t) exp(-w t)``, and is dropped after ``12 / w``. From
        then on the shaped force, rate and acceleration are published as they are; the filter
        only keeps their state for a later switch.
        """
        ps, cfg = self.ps, self.config
        F, dF, ddF = (float(x) for x in ps.shaped_at(self.s, cfg.feed_override))
        raw = float(ps.raw_force(self.s))
        act.force = raw < ps.limits.f_min or raw > ps.limits.f_max
        R = float(self.path.radius_at(self.s)) / MM
        f = self.filter
        if not self._locked:
            if self._join is None:
                self._join = ((f.x - F, f.v - dF, 0.0) if self._seeded and self.last is not None
                              else None)
                if self._join is None:
                    self._locked = True
            if self._join is not None:
                e0, e1, tj = self._join
                tj += dt
                w = ps.limits.bandwidth
                if w * tj >= 12.0:
                    self._locked = True
                else:
                    self._join = (e0, e1, tj)
                    c = e1 + w * e0
                    ex = math.exp(-w * tj)
                    F += (e0 + c * tj) * ex
                    dF += (c - w * (e0 + c * tj)) * ex
                    ddF += (-2.0 * w * c + w * w * (e0 + c * tj)) * ex
        self._seeded = True
        f.x, f.v = F, float(np.clip(dF, -f.limits.rate_max, f.limits.rate_max))
        f.a = float(np.clip(ddF, -f.limits.accel_max, f.limits.accel_max))
        return SetpointSample(F, dF, ddF, self.s / MM, R), act

    def _feed(self, s):
        return float(self.path.feed_at(s, self.config.default_feed))

    def _track(self, q, L, loop):
        """Progress from the position ``q`` [m] (joint_states mode)."""
        cfg, tracker = self.config, self.tracker
        if self.at_path_end:
            if not loop:
                self.path_distance = self.path.nearest(q, offset=cfg.tracked_offset)[1]
                return
            s_new, d = self.path.nearest(q, 0.0, min(cfg.search_window, L),
                                         offset=cfg.tracked_offset)
            self.path_distance = d
            if d > cfg.max_path_distance:
                return  # not back at the start yet
            tracker.reset(s_new)
            self.at_path_end = False
            self._locked, self._join = False, None  # shaped: join the next pass
        self.s = tracker.update(q)
        self.path_distance = tracker.distance
        self.positions_used += 1
        if self.s >= L - _END_TOL:
            self.passes += 1
            self.s = L
            self.at_path_end = True


# ------------------------------------------------------------------------------------------------
# parameters
# ------------------------------------------------------------------------------------------------
#: Default instances the specs read their defaults from.
_DEFAULTS = {cls: cls() for cls in (GeneratorConfig, StepProfile, SineProfile, RampProfile,
                                    ForceStrategy, ForceLimits, ContactParams,
                                    ExcitationProfile)}


def _kwarg_default(func, name):
    return inspect.signature(func).parameters[name].default


def _on(targets, name: str, description: str, unit: str = '', min=None, max=None, **kw):
    """Make a spec mapped onto a field of each of ``targets``.

    A target is a config class or ``PathSetpoint`` (whose keyword argument it then is); the
    default is read from the first of them.
    """
    targets = targets if isinstance(targets, tuple) else (targets,)
    spec = ParamSpec(name, None, description, unit, min, max, **kw)
    first = targets[0]
    if first in _DEFAULTS:
        spec = spec.with_default_from(_DEFAULTS[first])
    else:
        spec = dataclasses.replace(
            spec, default=spec.from_field(_kwarg_default(first, spec.field_name)))
    return spec, targets


def _plain(*args, **kw):
    """Make a spec of the node or of :func:`build` itself.

    No configuration field; the default is given here.
    """
    return ParamSpec(*args, **kw), ()


def _table():
    """``[(spec, targets), ...]`` in the order of the declarations (README and YAML order)."""
    S, G, ST, SI, RA = _plain, GeneratorConfig, StepProfile, SineProfile, RampProfile
    FS, FL, CP, PS = ForceStrategy, ForceLimits, ContactParams, PathSetpoint
    EX = ExcitationProfile
    return [
        S('rate', 200.0, 'Publishing rate of force_setpoint (the controller carries the latest one '
          'forward with its rate and acceleration between messages).',
          'Hz', 1.0, 5000.0, read_only=True),
        S('frame_id', 'tool_contact', 'header.frame_id of the setpoints.', read_only=True),
        S('diagnostics_period', 1.0, 'Period of the /diagnostics report.', 's', 0.05, 60.0,
          read_only=True),
        _on(G, 'mode', 'Setpoint profile; setting it (even to the same value) restarts the '
            'profile.', choices=MODES),
        S('wait_for_subscribers', 0, 'Hold the profile at its start until force_setpoint has at '
          'least this many matched subscribers (0: start at once).', '-', 0, 1000, read_only=True),
        _on(G, 'start_delay', 'Wait after a (re)start before the profile or the path begins.', 's',
            0.0, 3600.0),
        _on(G, 'filter_profiles', 'Pass step, sine and ramp through the rate/acceleration-limited '
            'reference filter (path mode always is).'),
        _on(ST, 'step.amplitude', 'Force after the step.', 'N', 0.0, 1000.0),
        _on(ST, 'step.initial', 'Force before the step.', 'N', 0.0, 1000.0),
        _on(ST, 'step.rise_time', 'Duration of the quintic smooth rise; 0 = ideal step.', 's', 0.0,
            60.0),
        _on(SI, 'sine.preload', 'Mean force of the sine.', 'N', 0.0, 1000.0),
        _on(SI, 'sine.amplitude', 'Amplitude of the sine about the preload.', 'N', 0.0, 1000.0),
        _on(SI, 'sine.frequency', 'Frequency of the sine.', 'Hz', 1e-3, 100.0),
        _on(SI, 'sine.phase', 'Phase of the sine at its start.', 'rad', -10.0, 10.0),
        _on(SI, 'sine.allow_negative', "Accept preload < amplitude (negative forces, the paper's "
            'raw 60 sin(pi t)).'),
        _on(RA, 'ramp.initial', 'Force at the start of the ramp.', 'N', 0.0, 1000.0),
        _on(RA, 'ramp.final', 'Force at the end of the ramp (held afterwards).', 'N', 0.0, 1000.0),
        S('ramp.rate', 30.0, 'Slope of the ramp.', 'N/s', 1e-3, 1e6),
        _on(EX, 'excitation.kind', 'Commissioning excitation: pseudo-random multi-level steps '
            '(prbs) or a logarithmic sine sweep (chirp) about the preload.',
            choices=EXCITATION_KINDS),
        _on(EX, 'excitation.preload', 'Mean force of the excitation (must exceed its '
            'amplitude: the wheel stays in contact).', 'N', 0.0, 1000.0),
        _on(EX, 'excitation.amplitude', 'Largest deviation of the excitation from the preload.',
            'N', 0.0, 1000.0),
        _on(EX, 'excitation.f_lo', 'Lowest frequency of the excitation band (prbs: longest hold '
            '1/(2 f_lo)).', 'Hz', 1e-3, 50.0),
        _on(EX, 'excitation.f_hi', 'Highest frequency of the excitation band (prbs: shortest '
            'hold 1/(2 f_hi), level change in 0.2/f_hi).', 'Hz', 1e-3, 50.0),
        _on(EX, 'excitation.duration', 'Length of the excitation; the preload is held '
            'afterwards.', 's', 0.1, 36000.0),
        _on(EX, 'excitation.seed', 'Seed of the pseudo-random sequence (prbs).', '-', 0,
            2**31 - 1),
        S('path_file', '', 'CNC path CSV (x, y, z [mm], optional nx, ny, nz, feed [mm/min]); '
          'empty = the sample blade section in the package share. A malformed file is refused '
          'with file, line and reason.'),
        _on(G, 'progress_source', 'Progress along the path: from the feed (time) or from the CNC '
            'position on joint_states; a change restarts the path.', choices=PROGRESS_SOURCES),
        S('joint_x', 'X', 'joint_states name of the CNC X axis (position in m).'),
        S('joint_y', 'Y', 'joint_states name of the CNC Y axis (position in m).'),
        S('joint_z', 'Z', 'joint_states name of the CNC Z axis (position in m).'),
        S('joint_origin', [0.0, 0.0, 0.0], "Machine (X, Y, Z) position of the path frame's origin: "
          'the path point is the joint position minus this (no A/C rotation is applied).', 'm', 3),
        _on(G, 'tracked_offset', 'Distance of the point joint_states positions from the contact '
            'point along the surface normal (0 = contact point, the wheel radius = wheel centre).',
            'm', -1.0, 1.0),
        _on(G, 'search_window', 'Forward search window of the position tracker (largest advance '
            'per position).', 'm', 1e-5, 1.0),
        _on(G, 'max_path_distance', 'CNC positions farther than this from the path raise a '
            'warning (and do not restart a loop).', 'm', 1e-6, 1.0),
        _on(G, 'default_feed', 'Feed where the path file has no feed column (2.5e-3 m/s = '
            '150 mm/min).', 'm/s', 1e-6, 1.0),
        _on(G, 'feed_override', 'Factor on the feed (time progress and preview).', '-', 0.01,
            1000.0),
        _on(G, 'lead_time', 'Preview: the target is taken this far ahead along the path '
            '(2/bandwidth cancels the filter lag on ramps).', 's', 0.0, 10.0),
        _on(G, 'at_end', 'At the end of the path: go to end_force, hold the last target, or '
            'loop to the start.', choices=AT_END),
        _on(G, 'end_force', 'Force after the path with at_end = end_force (0 = lift off).', 'N',
            0.0, 1000.0),
        _on(FS, 'strategy', 'How the force follows the workpiece curvature.', choices=STRATEGIES,
            field='mode'),
        _on(FS, 'force_ref', 'Force on a flat surface; fixes the pressure or infeed unless given.',
            'N', 1e-3, 1000.0),
        # 0 stands for the strategy's None (derive from force_ref): mapped by build()
        S('pressure', 0.0, 'Mean contact pressure of constant_pressure; 0 = from force_ref.', 'Pa',
          0.0, 1e9),
        S('infeed', 0.0, 'Infeed of constant_infeed; 0 = from force_ref.', 'm', 0.0, 0.1),
        _on(CP, 'wheel_radius', 'Flap wheel radius R_b of the contact model.', 'm', 1e-4, 1.0,
            field='R_wheel'),
        S('contact_file', '', 'YAML of flap_force_sim ContactParams (SI); empty = defaults. '
          'wheel_radius overrides its R_wheel.'),
        _on(PS, 'smooth_length', 'Centred moving average of the target along the path (about the '
            "contact-patch length, 2-4 mm, mimics the contact's averaging); 0 = off.", 'm', 0.0,
            0.1),
        _on(G, 'shaping', 'Setpoint shaping along the path: preview = the target made feasible '
            'for the actuator (its largest force rates and acceleration, from the plant model) '
            'looking ahead by the time the actuator needs, published without the reference '
            'filter and lead_time; filter = the reference filter chases the previewed target.',
            choices=SHAPING_MODES),
        _on(PS, 'shaping_margin', "Share of the actuator's force rates and acceleration the "
            'preview shaping uses (the rest is left to the controller).', '-', 0.01, 1.0),
        _on(PS, 'shaping_tolerance', 'The path is feasible where the shaped force stays within '
            'this of the target; elsewhere feed_override_needed on /diagnostics says how far '
            'to slow the feed.', 'N', 1e-3, 1000.0),
        _on(PS, 'shaping_horizon', 'How far ahead the preview shaping may start a rise or fall '
            'of the force (0: not at all, the actuator-limited force follows the target; 10 s '
            'or more: the whole path, arriving exactly on time).', 's', 0.0, 600.0),
        _on(PS, 'min_concave_ratio', 'Concave radii are clipped to at least this multiple of the '
            'wheel radius.', '-', 1.001, 100.0),
        _on(FL, 'f_min', 'Smallest force along the path (contact floor; not applied to '
            'step/sine/ramp).', 'N', 0.0, 1000.0),
        _on((G, FL), 'f_max', 'Largest force, all modes.', 'N', 0.0, 1000.0),
        _on(FL, 'rate_max', 'Largest |dF/dt| of the reference filter.', 'N/s', 1e-3, 1e7),
        _on(FL, 'accel_max', 'Largest |d2F/dt2| of the reference filter.', 'N/s^2', 1e-3, 1e9),
        _on(FL, 'bandwidth', 'Double pole of the reference filter.', 'rad/s', 1e-3, 1e4),
    ]


_TABLE = _table()
#: Every parameter of the ``setpoint_generator`` node, in declaration order.
SPECS = [spec for spec, _ in _TABLE]
SPECS_BY_NAME = {s.name: s for s in SPECS}
#: ``{config class (or PathSetpoint): (spec, ...)}``: the specs that map onto its fields.
CONFIG_SPECS = {target: tuple(spec for spec, targets in _TABLE if target in targets)
                for target in (*_DEFAULTS, PathSetpoint)}


def _config(cls, values: Mapping[str, Any], base=None, **extra):
    return config_from_values(cls, values, CONFIG_SPECS[cls], base=base, **extra)


def sample_path_file() -> str:
    """Locate the sample blade section: in the package share, else next to the sources."""
    try:
        from ament_index_python.packages import get_package_share_directory
        share = Path(get_package_share_directory(PACKAGE)) / SAMPLE_PATH
        if share.exists():
            return str(share)
    except (ImportError, LookupError, ValueError):
        pass
    return str(Path(__file__).resolve().parents[1] / SAMPLE_PATH)


@dataclass
class Build:
    """Everything a parameter set turns into.

    Attributes
    ----------
    config : GeneratorConfig
    profiles : dict
        ``{'step': StepProfile, 'sine': SineProfile, 'ramp': RampProfile or ConstantProfile}``.
    path_param : str
        The ``path_file`` parameter as given (``''`` = the sample path).
    path_file : str
        The file read.
    path : PolishPath
    path_setpoint : PathSetpoint
    """

    config: GeneratorConfig
    profiles: dict
    path_param: str
    path_file: str
    path: PolishPath
    path_setpoint: PathSetpoint


def build(values: Mapping[str, Any], previous: Build | None = None) -> Build:
    """Turn parameter values into the runner's objects.

    Parameters
    ----------
    values : mapping
        ``{parameter name: value}`` for every spec in :data:`SPECS` (SI units).
    previous : Build, optional
        The active build; its path is reused when ``path_file`` did not change.

    Returns
    -------
    Build

    Raises
    ------
    ValueError
        With the core's reason (a :class:`~flap_force_control.path.PathFileError` names the file,
        the line and the reason).
    """
    v = values
    if len(v['joint_origin']) != 3:
        raise ValueError('joint_origin needs 3 values (X, Y, Z in m), '
                         f'got {len(v["joint_origin"])}')
    cfg = _config(GeneratorConfig, v)
    delay = cfg.start_delay
    profiles = {'step': _config(StepProfile, v, start_time=delay),
                'sine': _config(SineProfile, v, start_time=delay),
                'excitation': _config(ExcitationProfile, v, start_time=delay)}
    span = v['ramp.final'] - v['ramp.initial']
    profiles['ramp'] = (ConstantProfile(force=v['ramp.final']) if span == 0 else
                        _config(RampProfile, v, start_time=delay,
                                duration=abs(span) / v['ramp.rate']))
    limits = _config(ForceLimits, v)
    mode = v['strategy']
    strategy = _config(
        ForceStrategy, v,
        pressure=v['pressure'] if mode == 'constant_pressure' and v['pressure'] > 0 else None,
        infeed=v['infeed'] if mode == 'constant_infeed' and v['infeed'] > 0 else None)
    if v['contact_file']:
        try:
            params = ContactParams.from_yaml(v['contact_file'])
        except OSError as exc:
            raise ValueError(f'contact_file: cannot read {v["contact_file"]}: {exc}') from None
    else:
        params = ContactParams()
    model = ContactModel(_config(ContactParams, v, base=params))
    path_file = v['path_file'] or sample_path_file()
    if previous is not None and previous.path_param == v['path_file']:
        path = previous.path
    else:
        path = PolishPath.from_csv(path_file)
    kwargs = {s.field_name: s.to_field(v[s.name]) for s in CONFIG_SPECS[PathSetpoint]}
    ps = PathSetpoint(path, model, strategy, limits, feed=cfg.default_feed, preview=cfg.lead_time,
                      dt=0.1, **kwargs)
    if cfg.mode == 'path':
        # computed here, not in the running generator's first step or report (about 0.1 s,
        # plus 0.3 s once for the actuator's limits): a stall there would skip path
        ps.feasibility(cfg.feed_override)
        if cfg.shaping == 'preview':
            ps.shaped(cfg.feed_override)
    return Build(cfg, profiles, v['path_file'], path_file, path, ps)
