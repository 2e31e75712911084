"""Force setpoint core: reference profiles, curvature-to-force strategies, reference filter.

ROS-free, numpy only (plus the contact model of ``flap_force_sim``). SI inside:
N, N/s, N/s^2, s, m, m/s, Pa. Only :class:`SetpointSample` carries the path's arc
length and curvature radius in mm, as the ``ForceSetpoint`` message does.

Profiles (each ``evaluate(t) -> (F, dF/dt, d2F/dt2)``, vectorised over ``t``):

* :class:`StepProfile`: ``F = F_0 + (F_1 - F_0) S((t - t_0)/T_r)`` with the quintic
  smooth step ``S(x) = 10x^3 - 15x^4 + 6x^5`` on [0, 1] (C2: force, rate and
  acceleration are continuous and bounded); ``T_r = 0`` is an ideal step (reported
  derivatives 0).
* :class:`SineProfile`: ``F = F_p + A sin(2 pi f (t - t_0) + phi)``; refuses
  ``F_p < A`` (a contact force cannot pull) unless ``allow_negative``.
* :class:`RampProfile`: linear from ``F_0`` to ``F_1`` over ``[t_0, t_0 + T]``
  (kinks at both ends: pass it through :class:`ReferenceFilter` if that matters).
* :class:`ConstantProfile`.
* the path profile :class:`PathSetpoint` (``evaluate`` and ``at_time``, offline; the
  online generator that follows a path as it runs is
  :class:`flap_force_control.setpoint_runner.SetpointRunner`).

Strategies (:class:`ForceStrategy`), from the signed workpiece radius ``R_jq``,
with ``1/R_bg = 1/R_b + 1/R_jq`` and ``F_ref`` the force on a flat surface:

* ``constant_force``:    ``F = F_ref``
* ``constant_pressure``: ``F = F_ref (R_bg / R_b)^2``  (Preston: even removal)
* ``constant_infeed``:   ``F = C_z(R_jq) d_ref^1.5``, ``d_ref = (F_ref / C_z(inf))^(2/3)``,
  i.e. ``F = F_ref sqrt(R_bg / R_b)``

Reference filter (:class:`ReferenceFilter`), a critically damped second-order
filter with rate and acceleration limits::

    e = r - x
    v_des = sign(e) min(rate_max, (w/2)|e|, sqrt(accel_max |e|))
    a = clip(2 w (v_des - v), -accel_max, accel_max)
    dv/dt = a,  dx/dt = v

Unsaturated it is ``x'' + 2 w x' + w^2 x = w^2 r`` (double pole at ``-w``); ``|v| <=
rate_max`` and ``|a| <= accel_max`` hold by construction, ``v`` is continuous, and
``a`` is continuous wherever ``r`` is. Its lag on a ramp is ``2/w``; the ``preview``
of :class:`PathSetpoint` can compensate it.

Preview shaping (:func:`shape_preview`, ``PathSetpoint(shaping='preview')``): instead of
chasing the target with a causal filter, the whole upcoming target ``F_t(t)`` (known from the
path and the feed) is made feasible for the actuator with a backward then a forward
rate-limited pass and a centred moving average::

    backward  x_k = clip(F_t,k, x_{k+1} - r_up(x_{k+1}) dt, x_{k+1} + r_dn(x_{k+1}) dt)
    forward   y_k = clip(x_k,  y_{k-1} - r_dn(y_{k-1}) dt, y_{k-1} + r_up(y_{k-1}) dt)
    average   F_k = mean of y over [t_k - T/2, t_k + T/2],  T = (max r_up + max r_dn) / a_max

The backward pass starts every rise and fall early enough to arrive on time (it looks ahead
by the time the actuator needs), the forward pass only repairs the start, and the average
(width ``T``, non-causal, so no lag) bounds the acceleration by ``a_max`` without exceeding
the rate limits. ``r_up(F)``, ``r_dn(F)`` [N/s] and ``a_max`` [N/s^2] are the actuator's
(:class:`ActuatorLimits`, from an offline run of the plant model with the valve fully open
and fully closed: :func:`actuator_limits_from_plant`) times a margin for the controller.
Where the shaped force leaves the target by more than a tolerance the path asks more than the
actuator gives; :func:`feed_override_needed` finds the feed override that makes it feasible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from numbers import Real
from typing import Any, Mapping, NamedTuple

import numpy as np

from flap_force_common.config import ConfigMixin
from flap_force_sim.contact import ContactModel

from .path import MM, PolishPath

__all__ = [
    'SetpointSample',
    'StepProfile',
    'SineProfile',
    'RampProfile',
    'ConstantProfile',
    'profile_from_dict',
    'ForceStrategy',
    'ForceLimits',
    'ReferenceFilter',
    'filter_offline',
    'PathSetpoint',
    'smoothstep5',
    'ActuatorLimits',
    'actuator_limits_from_plant',
    'shape_preview',
    'shaping_deviation',
    'feed_override_needed',
    'SHAPING_MODES',
]

#: Sample period of the preview shaping (whatever the offline trajectory's ``dt``) [s].
SHAPING_DT = 1e-3
#: Values of ``shaping``: ``filter`` (the reference filter chases the target; not ``off``,
#: which a ROS parameter reads as false) or ``preview``.
SHAPING_MODES = ('filter', 'preview')


def _out(x):
    x = np.asarray(x)
    return x[()] if x.ndim == 0 else x


class SetpointSample(NamedTuple):
    """One setpoint (fields scalars or arrays of equal shape).

    Attributes
    ----------
    force : float or ndarray
        Desired normal force [N].
    force_rate : float or ndarray
        Its first time derivative [N/s].
    force_accel : float or ndarray
        Its second time derivative [N/s^2].
    arc_length_mm : float or ndarray
        Arc length along the path at the contact point [mm] (0 without a path).
    curvature_radius_mm : float or ndarray
        Signed workpiece radius at the contact point [mm], > 0 convex, < 0 concave,
        ``inf`` flat or no path.
    """

    force: Any
    force_rate: Any
    force_accel: Any
    arc_length_mm: Any
    curvature_radius_mm: Any


# --------------------------------------------------------------------------------------
# frozen-dataclass configuration helpers
# --------------------------------------------------------------------------------------
class _Config(ConfigMixin):
    """The profiles' configuration base: type checks shared by their ``validate()``."""

    _prefix_reason = False
    _optional: tuple = ()   # fields that may be None
    _strings: tuple = ()    # fields that are strings

    def _check_types(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in self._strings:
                if not isinstance(v, str):
                    return f'{f.name} must be a string, got {v!r}'
                continue
            if v is None and f.name in self._optional:
                continue
            if f.type in ('bool', bool):
                if not isinstance(v, bool):
                    return f'{f.name} must be true or false, got {v!r}'
                continue
            if isinstance(v, bool) or not isinstance(v, Real):
                return f'{f.name} must be a real number, got {v!r}'
            if math.isnan(v):
                return f'{f.name} must not be NaN'
        return None


# --------------------------------------------------------------------------------------
# profiles
# --------------------------------------------------------------------------------------
def smoothstep5(x):
    """Quintic smooth step and its first two derivatives with respect to x.

    ``S(x) = 10x^3 - 15x^4 + 6x^5`` on [0, 1], 0 below, 1 above; ``S'``, ``S''``
    vanish at both ends.

    Parameters
    ----------
    x : array_like
        Normalised time [-].

    Returns
    -------
    (S, dS, ddS) : tuple of ndarray
    """
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    S = x ** 3 * (10.0 + x * (-15.0 + 6.0 * x))
    dS = 30.0 * x ** 2 * (1.0 - x) ** 2
    ddS = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    return S, dS, ddS


@dataclass(frozen=True)
class StepProfile(_Config):
    """Step from ``initial`` to ``amplitude`` at ``start_time``, optionally smooth.

    ``F = F_0 + (F_1 - F_0) S((t - t_0) / T_r)``, S the quintic smooth step
    (:func:`smoothstep5`), so ``max |dF/dt| = 1.875 |F_1 - F_0| / T_r`` and
    ``max |d2F/dt2| = 5.774 |F_1 - F_0| / T_r^2``. With ``rise_time = 0`` the step is
    ideal and the reported derivatives are 0.
    """

    amplitude: float = 60.0    # force after the step [N]
    start_time: float = 0.0    # start of the step [s]
    rise_time: float = 0.0     # duration of the smooth rise, 0 = ideal step [s]
    initial: float = 0.0       # force before the step [N]

    def validate(self):
        """Return None when valid, otherwise the reason (str)."""
        r = self._check_types()
        if r:
            return r
        for n in ('amplitude', 'start_time', 'rise_time', 'initial'):
            if not math.isfinite(getattr(self, n)):
                return f'{n} must be finite'
        if self.rise_time < 0:
            return f'rise_time must be >= 0, got {self.rise_time!r}'
        if self.amplitude < 0 or self.initial < 0:
            return 'amplitude and initial must be >= 0 N (a contact force cannot pull)'
        return None

    def evaluate(self, t):
        """Force and derivatives at time t.

        Parameters
        ----------
        t : float or array_like
            Time [s].

        Returns
        -------
        (F, dF, ddF) : tuple
            [N], [N/s], [N/s^2].
        """
        t = np.asarray(t, dtype=float)
        dF0 = self.amplitude - self.initial
        if self.rise_time == 0.0:
            F = np.where(t >= self.start_time, self.amplitude, self.initial)
            z = np.zeros_like(t)
            return _out(F), _out(z), _out(z.copy())
        S, dS, ddS = smoothstep5((t - self.start_time) / self.rise_time)
        return (_out(self.initial + dF0 * S), _out(dF0 * dS / self.rise_time),
                _out(dF0 * ddS / self.rise_time ** 2))


@dataclass(frozen=True)
class SineProfile(_Config):
    """Sine about a preload, ``F = F_p + A sin(2 pi f (t - t_0) + phi)``.

    The paper's ``60 sin(pi t)`` goes negative, which a contact force cannot; the
    default runs it as a deviation about 70 N (10..130 N). ``allow_negative`` lifts
    the check (to reproduce the paper's raw reference).
    """

    preload: float = 70.0       # mean force [N]
    amplitude: float = 60.0     # amplitude [N]
    frequency: float = 0.5      # frequency [Hz]
    phase: float = 0.0          # phase at start_time [rad]
    start_time: float = 0.0     # time origin [s]
    allow_negative: bool = False  # accept preload < amplitude

    def validate(self):
        """Return None when valid, otherwise the reason (str)."""
        r = self._check_types()
        if r:
            return r
        for n in ('preload', 'amplitude', 'frequency', 'phase', 'start_time'):
            if not math.isfinite(getattr(self, n)):
                return f'{n} must be finite'
        if self.frequency <= 0:
            return f'frequency must be > 0 Hz, got {self.frequency!r}'
        if self.amplitude < 0:
            return f'amplitude must be >= 0, got {self.amplitude!r}'
        if not self.allow_negative and self.preload - self.amplitude < 0:
            return (f'preload ({self.preload!r} N) below amplitude ({self.amplitude!r} N) '
                    'makes the force negative; raise the preload or set allow_negative')
        return None

    def evaluate(self, t):
        """Force and derivatives at time t [s]; returns ([N], [N/s], [N/s^2])."""
        w = 2.0 * math.pi * self.frequency
        ph = w * (np.asarray(t, dtype=float) - self.start_time) + self.phase
        s, c = np.sin(ph), np.cos(ph)
        return (_out(self.preload + self.amplitude * s), _out(self.amplitude * w * c),
                _out(-self.amplitude * w * w * s))


@dataclass(frozen=True)
class RampProfile(_Config):
    """Linear ramp from ``initial`` to ``final`` over ``[start_time, start_time + duration]``.

    dF/dt jumps at both ends (d2F/dt2 reported 0); use :class:`ReferenceFilter` or a
    smooth step where that matters.
    """

    initial: float = 0.0      # force before the ramp [N]
    final: float = 60.0       # force after the ramp [N]
    start_time: float = 0.0   # ramp start [s]
    duration: float = 1.0     # ramp duration [s], > 0

    def validate(self):
        """Return None when valid, otherwise the reason (str)."""
        r = self._check_types()
        if r:
            return r
        for n in ('initial', 'final', 'start_time', 'duration'):
            if not math.isfinite(getattr(self, n)):
                return f'{n} must be finite'
        if self.duration <= 0:
            return f'duration must be > 0 s, got {self.duration!r}'
        if self.initial < 0 or self.final < 0:
            return 'initial and final must be >= 0 N'
        return None

    def evaluate(self, t):
        """Force and derivatives at time t [s]; returns ([N], [N/s], [N/s^2])."""
        t = np.asarray(t, dtype=float)
        x = (t - self.start_time) / self.duration
        inside = (x >= 0.0) & (x < 1.0)
        F = self.initial + (self.final - self.initial) * np.clip(x, 0.0, 1.0)
        dF = np.where(inside, (self.final - self.initial) / self.duration, 0.0)
        return _out(F), _out(dF), _out(np.zeros_like(F))


@dataclass(frozen=True)
class ConstantProfile(_Config):
    """Constant force."""

    force: float = 60.0  # force [N], >= 0

    def validate(self):
        """Return None when valid, otherwise the reason (str)."""
        r = self._check_types()
        if r:
            return r
        if not (math.isfinite(self.force) and self.force >= 0):
            return f'force must be finite and >= 0, got {self.force!r}'
        return None

    def evaluate(self, t):
        """Force and derivatives at time t [s]; returns ([N], [N/s], [N/s^2])."""
        z = np.zeros_like(np.asarray(t, dtype=float))
        return _out(z + self.force), _out(z), _out(z.copy())


_PROFILES = {'step': StepProfile, 'sine': SineProfile, 'ramp': RampProfile,
             'constant': ConstantProfile}


def profile_from_dict(d: Mapping[str, Any]):
    """Build a profile from ``{"type": "step"|"sine"|"ramp"|"constant", ...fields}``.

    Raises
    ------
    ValueError
        Unknown type or key, or invalid values.
    """
    d = dict(d)
    kind = d.pop('type', None)
    if kind not in _PROFILES:
        raise ValueError(f"profile type must be one of {', '.join(_PROFILES)}, got {kind!r}")
    return _PROFILES[kind].from_dict(d)


# --------------------------------------------------------------------------------------
# strategy and limits
# --------------------------------------------------------------------------------------
_MODES = ('constant_force', 'constant_pressure', 'constant_infeed')


@dataclass(frozen=True)
class ForceStrategy(_Config):
    """How the setpoint follows the workpiece curvature.

    ``force_ref`` is the force on a flat surface; it fixes the mean pressure
    (``constant_pressure``) or the infeed (``constant_infeed``) unless ``pressure``
    or ``infeed`` is given explicitly. Formulas in the module docstring.
    """

    mode: str = 'constant_pressure'   # constant_force | constant_pressure | constant_infeed
    force_ref: float = 60.0           # force on a flat surface [N], > 0
    pressure: float | None = None     # mean contact pressure, constant_pressure only [Pa]
    infeed: float | None = None       # infeed, constant_infeed only [m]

    _optional = ('pressure', 'infeed')
    _strings = ('mode',)

    def validate(self):
        """Return None when valid, otherwise the reason (str)."""
        r = self._check_types()
        if r:
            return r
        if self.mode not in _MODES:
            return f"mode must be one of {', '.join(_MODES)}, got {self.mode!r}"
        if not (math.isfinite(self.force_ref) and self.force_ref > 0):
            return f'force_ref must be finite and > 0 N, got {self.force_ref!r}'
        for n, m in (('pressure', 'constant_pressure'), ('infeed', 'constant_infeed')):
            v = getattr(self, n)
            if v is None:
                continue
            if self.mode != m:
                return f'{n} applies to mode {m} only (mode is {self.mode})'
            if not (math.isfinite(v) and v > 0):
                return f'{n} must be finite and > 0, got {v!r}'
        return None

    def reference_pressure(self, model: ContactModel) -> float:
        """Mean contact pressure of the constant-pressure strategy [Pa]."""
        if self.pressure is not None:
            return self.pressure
        return float(model.pressure_at_force(self.force_ref, np.inf))

    def reference_infeed(self, model: ContactModel) -> float:
        """Infeed of the constant-infeed strategy [m]."""
        if self.infeed is not None:
            return self.infeed
        return float(model.deformation(self.force_ref, np.inf))

    def target_force(self, model: ContactModel, R_jq):
        """Unlimited target force for signed workpiece radii.

        Parameters
        ----------
        model : ContactModel
            Contact model.
        R_jq : float or array_like
            Signed workpiece radius [m] (polishable: see ``ContactModel.clip_radius``).

        Returns
        -------
        float or ndarray
            Force [N].
        """
        R = np.asarray(R_jq, dtype=float)
        if self.mode == 'constant_force':
            model.effective_radius(R)  # same input checks as the other modes
            return _out(np.full(R.shape, self.force_ref))
        if self.mode == 'constant_pressure':
            return model.force_for_pressure(self.reference_pressure(model), R)
        return model.force(self.reference_infeed(model), R)


@dataclass(frozen=True)
class ForceLimits(_Config):
    """Limits of the force setpoint and the reference filter's bandwidth."""

    f_min: float = 10.0       # smallest force while in contact [N], >= 0
    f_max: float = 120.0      # largest force [N], > f_min
    rate_max: float = 200.0   # largest |dF/dt| [N/s], > 0
    accel_max: float = 2000.0  # largest |d2F/dt2| [N/s^2], > 0
    bandwidth: float = 20.0   # reference filter's double pole w [rad/s], > 0

    def validate(self):
        """Return None when valid, otherwise the reason (str)."""
        r = self._check_types()
        if r:
            return r
        for n in ('f_min', 'f_max', 'rate_max', 'accel_max', 'bandwidth'):
            if not math.isfinite(getattr(self, n)):
                return f'{n} must be finite'
        if self.f_min < 0:
            return f'f_min must be >= 0 N, got {self.f_min!r}'
        if self.f_max <= self.f_min:
            return f'f_max ({self.f_max!r} N) must exceed f_min ({self.f_min!r} N)'
        for n in ('rate_max', 'accel_max', 'bandwidth'):
            if getattr(self, n) <= 0:
                return f'{n} must be > 0, got {getattr(self, n)!r}'
        return None

    def clip(self, F):
        """Clip forces to ``[f_min, f_max]`` [N]."""
        return _out(np.clip(np.asarray(F, dtype=float), self.f_min, self.f_max))


# --------------------------------------------------------------------------------------
# reference filter
# --------------------------------------------------------------------------------------
class ReferenceFilter:
    """Rate- and acceleration-limited critically damped 2nd-order reference filter.

    Law in the module docstring. Stateful, one :meth:`step` per control period
    (plain float arithmetic, a few microseconds per call, fine at 1 kHz). Large
    steps ``dt`` are split internally so that ``2 w dt_sub <= 0.5``.

    Parameters
    ----------
    limits : ForceLimits
        Uses ``rate_max``, ``accel_max`` and ``bandwidth``.
    x0 : float
        Initial output [N].
    """

    def __init__(self, limits: ForceLimits | None = None, x0: float = 0.0):
        self.limits = ForceLimits() if limits is None else limits
        self.reset(x0)

    def reset(self, x0: float = 0.0, v0: float = 0.0):
        """Set the state: output x0 [N], rate v0 [N/s], acceleration 0."""
        if not (math.isfinite(x0) and math.isfinite(v0)):
            raise ValueError(f'filter state must be finite, got {x0!r}, {v0!r}')
        self.x = float(x0)
        self.v = float(np.clip(v0, -self.limits.rate_max, self.limits.rate_max))
        self.a = 0.0

    def step(self, r: float, dt: float):
        """Advance by ``dt`` toward the reference ``r``.

        Parameters
        ----------
        r : float
            Reference (target) force [N], held over the step.
        dt : float
            Time step [s], > 0.

        Returns
        -------
        (x, v, a) : tuple of float
            Filtered force [N], rate [N/s], acceleration [N/s^2].
        """
        if not dt > 0:
            raise ValueError(f'dt must be > 0, got {dt!r}')
        r = float(r)
        if not math.isfinite(r):
            raise ValueError(f'reference must be finite, got {r!r}')
        lim = self.limits
        w, vmax, amax = lim.bandwidth, lim.rate_max, lim.accel_max
        n = max(1, math.ceil(4.0 * w * dt))
        h = dt / n
        x, v, a = self.x, self.v, self.a
        for _ in range(n):
            e = r - x
            ae = abs(e)
            vd = min(vmax, 0.5 * w * ae, math.sqrt(amax * ae))
            vd = vd if e >= 0.0 else -vd
            a = 2.0 * w * (vd - v)
            a = amax if a > amax else (-amax if a < -amax else a)
            v_new = v + a * h
            v_new = vmax if v_new > vmax else (-vmax if v_new < -vmax else v_new)
            x += 0.5 * (v + v_new) * h
            v = v_new
        self.x, self.v, self.a = x, v, a
        return x, v, a


def filter_offline(r, dt: float, limits: ForceLimits | None = None, x0=None, v0: float = 0.0):
    """Run :class:`ReferenceFilter` over a sampled reference.

    Parameters
    ----------
    r : array_like, shape (N,)
        Reference at ``t_k = k dt`` [N].
    dt : float
        Sample period [s].
    limits : ForceLimits, optional
    x0 : float, optional
        Initial output [N]; default ``r[0]``.
    v0 : float
        Initial rate [N/s].

    Returns
    -------
    (x, v, a) : tuple of ndarray, shape (N,)
        Output, rate and acceleration at ``t_k``; sample 0 is the initial state.
    """
    r = np.asarray(r, dtype=float).reshape(-1)
    if r.size == 0:
        z = np.zeros(0)
        return z, z.copy(), z.copy()
    f = ReferenceFilter(limits, float(r[0]) if x0 is None else float(x0))
    f.reset(f.x, v0)
    x = np.empty_like(r)
    v = np.empty_like(r)
    a = np.empty_like(r)
    x[0], v[0], a[0] = f.x, f.v, f.a
    rl = r.tolist()
    for k in range(1, r.size):
        x[k], v[k], a[k] = f.step(rl[k - 1], dt)
    return x, v, a


# --------------------------------------------------------------------------------------
# preview shaping: what the pneumatics can follow
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ActuatorLimits(_Config):
    """Largest force rates and acceleration the actuator gives, by force level.

    ``rate_up[i]`` and ``rate_down[i]`` (both > 0) apply at ``force[i]`` (increasing);
    between grid points they are interpolated linearly, outside held.
    """

    force: tuple = (0.0, 200.0)        # force grid [N], increasing
    rate_up: tuple = (2000.0, 2000.0)  # largest dF/dt at each force, valve fully open [N/s]
    rate_down: tuple = (500.0, 500.0)  # largest -dF/dt at each force, valve exhausting [N/s]
    accel: float = 1e5                 # largest |d2F/dt2| [N/s^2]

    def validate(self):
        """Return None when valid, otherwise the reason (str)."""
        try:
            f = np.asarray(self.force, dtype=float)
            up = np.asarray(self.rate_up, dtype=float)
            dn = np.asarray(self.rate_down, dtype=float)
        except (TypeError, ValueError):
            return 'force, rate_up and rate_down must be sequences of numbers'
        if f.ndim != 1 or f.size < 2 or up.shape != f.shape or dn.shape != f.shape:
            return 'force, rate_up and rate_down need the same length, at least 2'
        if not (np.all(np.isfinite(f)) and np.all(np.diff(f) > 0)):
            return 'force must be finite and increasing'
        if not (np.all(np.isfinite(up)) and np.all(up > 0)
                and np.all(np.isfinite(dn)) and np.all(dn > 0)):
            return 'rate_up and rate_down must be finite and > 0 N/s'
        if isinstance(self.accel, bool) or not (isinstance(self.accel, Real)
                                                and math.isfinite(self.accel) and self.accel > 0):
            return f'accel must be finite and > 0 N/s^2, got {self.accel!r}'
        return None

    def scaled(self, margin: float) -> 'ActuatorLimits':
        """Return the same limits times ``margin`` [-] (rates and acceleration)."""
        if not (math.isfinite(margin) and margin > 0):
            raise ValueError(f'margin must be finite and > 0, got {margin!r}')
        return ActuatorLimits(tuple(self.force), tuple(margin * np.asarray(self.rate_up)),
                              tuple(margin * np.asarray(self.rate_down)), margin * self.accel)

    def rates_at(self, F):
        """``(rate_up, rate_down)`` at forces F [N] -> ([N/s], [N/s])."""
        F = np.asarray(F, dtype=float)
        return (_out(np.interp(F, self.force, self.rate_up)),
                _out(np.interp(F, self.force, self.rate_down)))


def _bang_rates(F, dt, grid):
    """Secant rate of a monotone force run F (sampled at dt) at each force of ``grid``."""
    F = np.maximum.accumulate(F) if F[-1] >= F[0] else np.minimum.accumulate(F)
    t = np.arange(F.size) * dt
    inc = F[-1] >= F[0]
    Fi, ti = (F, t) if inc else (F[::-1], t[::-1])
    Fi, idx = np.unique(Fi, return_index=True)
    ti = ti[idx]
    half = 0.5 * (grid[1] - grid[0])
    lo = np.interp(grid - half, Fi, ti)
    hi = np.interp(grid + half, Fi, ti)
    return 2.0 * half / np.maximum(np.abs(hi - lo), dt)


def actuator_limits_from_plant(params=None, f_lo: float = 5.0, f_hi: float = 150.0,
                               step: float = 5.0, dt: float = 2e-4) -> ActuatorLimits:
    """Actuator limits from offline runs of the plant model, valve fully open and closed.

    Derivation: the plant (:class:`flap_force_sim.plant.PneumaticPlant`, noise off) starts
    touching at ``f_lo`` and runs with the valve fully open (``u_max``: supply into the
    chamber) until the force passes ``f_hi``; a second run starts at ``f_hi`` with the valve
    fully exhausting (``u_min``) until it falls below ``f_lo``. The largest rise rate at a
    force ``F`` is the secant ``step / (t(F + step/2) - t(F - step/2))`` of the first run (so
    the slide's ringing does not count as rate), the fall rate that of the second. These
    contain everything the model has: valve flow at supply, orifice choking, chamber volume,
    slide friction and the contact stiffness. The acceleration limit is the largest rise
    rate divided by the time the open run takes to reach it from rest (valve lag, chamber
    filling).

    Parameters
    ----------
    params : PlantParams, optional
        The plant model; default nominal.
    f_lo, f_hi : float
        Force band [N], 0 < f_lo < f_hi.
    step : float
        Force grid step and secant width [N], > 0.
    dt : float
        Sample period of the runs [s].

    Returns
    -------
    ActuatorLimits
    """
    import dataclasses

    from flap_force_sim.params import PlantParams
    from flap_force_sim.plant import PneumaticPlant

    if not (0 < f_lo < f_hi and step > 0 and dt > 0):
        raise ValueError(f'need 0 < f_lo < f_hi, step > 0, dt > 0; got {f_lo}, {f_hi}, '
                         f'{step}, {dt}')
    p = dataclasses.replace(params or PlantParams(), sensor_noise_rms=0.0)
    pl = PneumaticPlant(p, seed=0, backend='python')

    def run(F0, u, stop):
        pl.reset(force=F0)
        out = [float(pl.true_force[0])]
        for _ in range(int(1.0 / dt)):
            pl.step(u, dt)
            out.append(float(pl.true_force[0]))
            if stop(out[-1]):
                break
        return np.asarray(out)

    up = run(f_lo, p.u_max, lambda F: F > f_hi + step)
    dn = run(f_hi, p.u_min, lambda F: F < f_lo - step)
    grid = np.arange(f_lo, f_hi + 0.5 * step, step)
    r_up = _bang_rates(up, dt, grid)
    r_dn = _bang_rates(dn, dt, grid)
    if up[-1] < f_hi or dn[-1] > f_lo:
        raise ValueError(f'the plant does not span {f_lo}..{f_hi} N with the valve fully '
                         f'open and closed (reached {up[-1]:.1f} and {dn[-1]:.1f} N)')
    k_peak = int(np.argmax(np.gradient(up, dt)))
    accel = float(np.max(r_up) / max(k_peak * dt, dt))
    return ActuatorLimits(tuple(grid.tolist()), tuple(r_up.tolist()), tuple(r_dn.tolist()),
                          accel)


def _rate_tables(limits: ActuatorLimits, dt: float):
    f = np.asarray(limits.force, dtype=float)
    lo, hi = float(f[0]), float(f[-1])
    n = max(2, int(math.ceil(hi - lo)) + 1)
    grid = np.linspace(lo, hi, n)
    up = np.interp(grid, f, limits.rate_up) * dt
    dn = np.interp(grid, f, limits.rate_down) * dt
    return lo, (n - 1) / (hi - lo), n - 1, up.tolist(), dn.tolist()


def shape_preview(target, dt: float, limits: ActuatorLimits, x0: float | None = None,
                  horizon: float = math.inf):
    """Make a sampled force target feasible for the actuator, looking ahead (module docstring).

    Parameters
    ----------
    target : array_like, shape (N,)
        Target force at ``t_k = k dt`` [N], the whole upcoming window.
    dt : float
        Sample period [s], > 0.
    limits : ActuatorLimits
        Rate and acceleration limits (already times any margin).
    x0 : float, optional
        Force at ``t_0`` [N]; default the shaped value (no constraint at the start).
    horizon : float
        How far ahead the shaping may anticipate [s], >= 0: after the backward pass the
        force is kept within the target's range over ``[t_k, t_k + horizon]`` (so no rise or
        fall starts more than ``horizon`` before the target's), and the forward pass then
        makes it feasible again (late where the horizon is shorter than the actuator needs).
        ``inf``: the whole window (arrives on time); 0: no anticipation (causal, the
        actuator's rates instead of a reference filter's).

    Returns
    -------
    (F, dF, ddF) : tuple of ndarray, shape (N,)
        Shaped force [N], rate [N/s] and acceleration [N/s^2]:
        ``r_dn(F) <= -dF/dt``, ``dF/dt <= r_up(F)`` (up to the interpolation of the limits
        between grid forces) and ``|d2F/dt2| <= accel``; equal to ``target`` where the
        target itself respects them (away from its kinks, which the average rounds over
        ``T``).
    """
    r = np.asarray(target, dtype=float).reshape(-1)
    if not dt > 0:
        raise ValueError(f'dt must be > 0, got {dt!r}')
    if r.size == 0 or not np.all(np.isfinite(r)):
        raise ValueError('target must be a non-empty array of finite forces')
    if not horizon >= 0:
        raise ValueError(f'horizon must be >= 0 s, got {horizon!r}')
    lo, scale, top, up, dn = _rate_tables(limits, dt)
    off = 0.5 - lo * scale    # grid index of a force x: int(x * scale + off), clipped

    rl = r.tolist()
    n = len(rl)
    x = [0.0] * n
    x[-1] = rl[-1]
    for k in range(n - 2, -1, -1):
        nxt = x[k + 1]
        i = int(nxt * scale + off)
        i = 0 if i < 0 else (top if i > top else i)
        v = rl[k]
        lo_k, hi_k = nxt - up[i], nxt + dn[i]
        x[k] = lo_k if v < lo_k else (hi_k if v > hi_k else v)
    w = int(round(horizon / dt)) if math.isfinite(horizon) else n
    if w < n - 1:
        from scipy.ndimage import maximum_filter1d, minimum_filter1d

        # range of the target over [t_k, t_k + horizon] (the window starts at k)
        size = w + 1
        origin = -(size // 2)
        hi_w = maximum_filter1d(r, size, mode='nearest', origin=origin)
        lo_w = minimum_filter1d(r, size, mode='nearest', origin=origin)
        x = np.clip(np.asarray(x), lo_w, hi_w).tolist()
        if x0 is None:
            x0 = x[0]
    y = x
    if x0 is not None:
        y = [0.0] * n
        y[0] = float(x0)
        for k in range(1, n):
            prev = y[k - 1]
            i = int(prev * scale + off)
            i = 0 if i < 0 else (top if i > top else i)
            v = x[k]
            lo_k, hi_k = prev - dn[i], prev + up[i]
            y[k] = lo_k if v < lo_k else (hi_k if v > hi_k else v)
    y = np.asarray(y)
    T = (max(up) + max(dn)) / dt / limits.accel
    m = int(round(T / dt)) | 1     # odd: centred exactly on t_k
    if m >= 3:
        # centred moving average over m samples (edges: the end values held)
        pad = np.concatenate((np.full(m, y[0]), y, np.full(m, y[-1])))
        c = np.concatenate(([0.0], np.cumsum(pad)))
        a = m // 2
        start = np.arange(n) + m - a
        F = (c[start + m] - c[start]) / m
    else:
        F = y
    dF = np.gradient(F, dt) if n > 1 else np.zeros(1)
    ddF = np.gradient(dF, dt) if n > 1 else np.zeros(1)
    return F, dF, ddF


def shaping_deviation(target_of_tau, tau_end: float, feed_override: float,
                      limits: ActuatorLimits, samples: int = 20000):
    """Largest ``|shaped - target|`` of a path run at a feed override.

    Parameters
    ----------
    target_of_tau : callable
        Target force at path time ``tau`` [s] at the file's feed (vectorised) -> [N].
    tau_end : float
        Path duration at the file's feed [s].
    feed_override : float
        Factor on the feed [-], > 0: the target in time is ``target_of_tau(k t)``.
    limits : ActuatorLimits
    samples : int
        Samples over the run (the period is the run time divided by this).

    Returns
    -------
    (deviation, tau_at) : (float, float)
        Largest deviation [N] and the path time (at the file's feed) where it is [s].
    """
    k = float(feed_override)
    T = tau_end / k
    dt = max(T / samples, 1e-4)
    t = np.arange(int(math.ceil(T / dt)) + 1) * dt
    target = np.asarray(target_of_tau(np.minimum(t * k, tau_end)), dtype=float)
    F, _, _ = shape_preview(target, dt, limits)
    d = np.abs(F - target)
    i = int(np.argmax(d))
    return float(d[i]), float(t[i] * k)


def feed_override_needed(target_of_tau, tau_end: float, feed_override: float,
                         limits: ActuatorLimits, tolerance: float, *, lowest: float = 1e-3,
                         iterations: int = 14):
    """Feed override at which the shaped path stays within ``tolerance`` of the target.

    Slowing the feed by ``c`` divides every force rate the path asks by ``c`` and every
    acceleration by ``c^2``; the shaped force's deviation from the target therefore falls
    with the override, and a bisection on it (``iterations`` halvings of the log interval
    between ``lowest`` and ``feed_override``) finds the largest override that is feasible.

    Parameters
    ----------
    target_of_tau, tau_end, limits
        As for :func:`shaping_deviation`.
    feed_override : float
        The override in use [-].
    tolerance : float
        Largest admissible deviation of the shaped force from the target [N], > 0.
    lowest : float
        Smallest override considered [-].
    iterations : int
        Bisection steps.

    Returns
    -------
    dict
        ``feasible`` (bool, at ``feed_override``), ``feed_override_needed`` (the override
        in use when feasible, else the largest feasible one found, ``lowest`` when none
        is), ``max_deviation`` [N] at ``feed_override`` and ``at_path_time`` [s, file's
        feed] where it is.
    """
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f'tolerance must be finite and > 0 N, got {tolerance!r}')
    dev, tau = shaping_deviation(target_of_tau, tau_end, feed_override, limits)
    out = {'feasible': dev <= tolerance, 'feed_override_needed': float(feed_override),
           'max_deviation': dev, 'at_path_time': tau}
    if dev <= tolerance:
        return out
    lo, hi = math.log(lowest), math.log(feed_override)
    if shaping_deviation(target_of_tau, tau_end, lowest, limits)[0] > tolerance:
        out['feed_override_needed'] = float(lowest)
        return out
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if shaping_deviation(target_of_tau, tau_end, math.exp(mid), limits)[0] <= tolerance:
            lo = mid
        else:
            hi = mid
    out['feed_override_needed'] = float(math.exp(lo))
    return out


# --------------------------------------------------------------------------------------
# path setpoint
# --------------------------------------------------------------------------------------
_ACTUATOR_CACHE = {}
#: ``feed_override_needed`` results by (path setpoint's shaping key, override, tolerance): a
#: rebuilt generator (every parameter change) or harness run does not search again
_FEASIBILITY_CACHE = {}
#: shaped trajectories by (shaping key, override, dt): the same, for ``PathSetpoint.shaped``
_SHAPED_CACHE = {}


def _nominal_actuator(f_lo, f_hi):
    key = (float(f_lo), float(f_hi))
    if key not in _ACTUATOR_CACHE:
        hi = min(float(f_hi), 170.0)   # about what the nominal plant reaches at 7 bar
        lo = min(max(float(f_lo), 2.0), hi - 10.0)
        _ACTUATOR_CACHE[key] = actuator_limits_from_plant(None, lo, hi)
    return _ACTUATOR_CACHE[key]


def _moving_average(s, y, length):
    """Centred moving average of y(s) over ``length`` (window shrinks at the ends).

    Exact for piecewise-linear y: uses the integral of the linear interpolant.
    """
    cum_int = np.concatenate(([0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(s))))
    lo = np.clip(s - 0.5 * length, s[0], s[-1])
    hi = np.clip(s + 0.5 * length, s[0], s[-1])

    def integral(x):
        i = np.clip(np.searchsorted(s, x, side='right') - 1, 0, len(s) - 2)
        h = x - s[i]
        slope = (y[i + 1] - y[i]) / (s[i + 1] - s[i])
        return cum_int[i] + h * (y[i] + 0.5 * slope * h)

    return (integral(hi) - integral(lo)) / (hi - lo)


class PathSetpoint:
    """Force setpoint along a polishing path from curvature, strategy and limits.

    Target along the path: ``F_t(s) = clip(strategy(R_c(s)), f_min, f_max)`` with
    ``R_c`` the path's signed radius clipped to polishable values
    (``ContactModel.clip_radius(R, min_concave_ratio)``). The setpoint is ``F_t``
    passed through :class:`ReferenceFilter` in time.

    Offline, :meth:`at_time` / :meth:`evaluate` advance by the feed, ``s(t)`` with
    ``t(s) = int ds / v(s)`` from ``start_time`` on; precomputed once at ``dt`` and
    interpolated (vectorised, repeatable, no state). The one online follower (progress
    integrated from the feed or tracked from measured positions, end of path, one
    stateful filter) is :class:`flap_force_control.setpoint_runner.SetpointRunner`,
    which takes the target along the path from :meth:`target_force`.

    ``preview`` [s] evaluates the target ahead (at ``s(t + preview)``); ``2 / bandwidth``
    compensates the filter's lag on ramps.

    Parameters
    ----------
    path : PolishPath
    model : ContactModel, optional
    strategy : ForceStrategy, optional
    limits : ForceLimits, optional
    feed : float, optional
        Feed [m/s] where the path has no feed column.
    start_time : float
        Time the contact point is at the path start [s].
    preview : float
        Lead time [s], >= 0.
    dt : float
        Period of the offline trajectory [s], in (0, 0.1].
    min_concave_ratio : float
        Concave radii are clipped to at least this multiple of R_b [-], > 1.
    smooth_length : float
        Length of a centred moving average of the limited target along the path [m],
        0 = off. About the contact-patch length (2a, 2-4 mm) mimics the averaging of
        the real contact and removes the spline's ringing at curvature jumps.
    shaping : {'filter', 'preview'}
        Offline trajectory (:meth:`evaluate`): ``preview`` = the target shaped with preview
        for the actuator (:meth:`shaped`, :func:`shape_preview`) at the file's feed, without
        the reference filter and the ``preview`` lead; ``filter`` = the reference filter chases
        the previewed target. (The online generator chooses by its own
        ``GeneratorConfig.shaping`` and takes the shaped trajectory from :meth:`shaped_at`.)
    shaping_margin : float
        Share of the actuator's rates and acceleration the shaping uses [-], in (0, 1]
        (the rest is the controller's headroom).
    shaping_tolerance : float
        The path counts as feasible where the shaped force stays within this of the
        target [N], > 0; elsewhere :meth:`feasibility` reports the feed override needed.
    shaping_horizon : float
        How far ahead the preview shaping may anticipate a change [s], >= 0 (real time at
        the feed in use; :func:`shape_preview`); longer than the path = the whole path.
    actuator : ActuatorLimits, optional
        The actuator's limits; default :func:`actuator_limits_from_plant` of the nominal
        plant over ``[f_min, f_max]`` (computed on first use, about 0.3 s).
    """

    def __init__(self, path: PolishPath, model: ContactModel | None = None,
                 strategy: ForceStrategy | None = None, limits: ForceLimits | None = None,
                 *, feed: float | None = None, start_time: float = 0.0, preview: float = 0.0,
                 dt: float = 1e-3, min_concave_ratio: float = 1.25, smooth_length: float = 0.0,
                 shaping: str = 'filter', shaping_margin: float = 0.1,
                 shaping_tolerance: float = 2.0, shaping_horizon: float = 0.0,
                 actuator: ActuatorLimits | None = None):
        if not isinstance(path, PolishPath):
            raise TypeError('path must be a PolishPath')
        for n, v in (('start_time', start_time), ('preview', preview), ('dt', dt)):
            if not math.isfinite(v):
                raise ValueError(f'{n} must be finite, got {v!r}')
        if preview < 0:
            raise ValueError(f'preview must be >= 0 s, got {preview!r}')
        if not 0 < dt <= 0.1:
            raise ValueError(f'dt must be in (0, 0.1] s, got {dt!r}')
        if not (math.isfinite(smooth_length) and smooth_length >= 0):
            raise ValueError(f'smooth_length must be finite and >= 0 m, got {smooth_length!r}')
        if shaping not in SHAPING_MODES:
            raise ValueError(f"shaping must be one of {', '.join(SHAPING_MODES)}, got "
                             f'{shaping!r}')
        for n, v in (('shaping_margin', shaping_margin), ('shaping_tolerance', shaping_tolerance),
                     ('shaping_horizon', shaping_horizon)):
            if isinstance(v, bool) or not isinstance(v, Real):
                raise ValueError(f'{n} must be a real number, got {v!r}')
        if not (math.isfinite(shaping_margin) and 0 < shaping_margin <= 1):
            raise ValueError(f'shaping_margin must be in (0, 1], got {shaping_margin!r}')
        if not (math.isfinite(shaping_tolerance) and shaping_tolerance > 0):
            raise ValueError(f'shaping_tolerance must be finite and > 0 N, got '
                             f'{shaping_tolerance!r}')
        if not shaping_horizon >= 0:
            raise ValueError(f'shaping_horizon must be >= 0 s, got {shaping_horizon!r}')
        if actuator is not None and not isinstance(actuator, ActuatorLimits):
            raise TypeError('actuator must be an ActuatorLimits')
        self.shaping = shaping
        self.shaping_margin = float(shaping_margin)
        self.shaping_tolerance = float(shaping_tolerance)
        self.shaping_horizon = float(shaping_horizon)
        self._actuator = actuator
        self._shaped = {}
        self._feasibility = {}
        self._key = None
        self.path = path
        self.model = ContactModel() if model is None else model
        self.strategy = ForceStrategy() if strategy is None else strategy
        self.limits = ForceLimits() if limits is None else limits
        self.feed = feed
        self.start_time = float(start_time)
        self.preview = float(preview)
        self.dt = float(dt)
        self.min_concave_ratio = float(min_concave_ratio)

        s = np.asarray(path.s_grid)
        self._s = s
        self._R_geo = np.asarray(path.radius_at(s), dtype=float)           # m
        self._R_clip = np.asarray(self.model.clip_radius(self._R_geo, min_concave_ratio))
        self._F_raw = np.asarray(self.strategy.target_force(self.model, self._R_clip))
        self._F_target = np.asarray(self.limits.clip(self._F_raw))
        self.smooth_length = float(smooth_length)
        if self.smooth_length > 0:
            self._F_target = np.asarray(self.limits.clip(
                _moving_average(s, self._F_target, self.smooth_length)))

        s_tab, t_tab = path.time_table(feed)
        self._t_tab = t_tab
        self.duration = float(t_tab[-1])  #: time to run the path at the feed [s]
        L = self.limits
        settle = 10.0 / L.bandwidth + (L.f_max - L.f_min) / L.rate_max
        n = int(math.ceil((self.duration + settle) / self.dt)) + 1
        self._t_grid = np.arange(n) * self.dt
        if self.shaping == 'preview':
            tau, F, dF, ddF = self.shaped(1.0)
            self._F = np.interp(self._t_grid, tau, F)
            self._dF = np.interp(self._t_grid, tau, dF)
            self._ddF = np.interp(self._t_grid, tau, ddF)
        else:
            s_prev = np.interp(self._t_grid + self.preview, t_tab, s_tab)
            r = np.interp(s_prev, s, self._F_target)
            self._F, self._dF, self._ddF = filter_offline(r, self.dt, self.limits)

    # ------------------------------------------------------------ preview shaping
    @property
    def actuator(self) -> ActuatorLimits:
        """The actuator's limits (derived from the nominal plant on first use)."""
        if self._actuator is None:
            self._actuator = _nominal_actuator(self.limits.f_min, self.limits.f_max)
        return self._actuator

    @property
    def shaping_limits(self) -> ActuatorLimits:
        """The actuator's limits times ``shaping_margin``: what the shaping uses."""
        return self.actuator.scaled(self.shaping_margin)

    def path_time(self, s):
        """Time to reach arc length s at the file's feed [s] (``tau(s)``)."""
        return _out(np.interp(np.asarray(s, dtype=float), self._s, self._t_tab))

    def _shaping_key(self):
        """Return a digest of what the shaping depends on (target, time table, limits, horizon)."""
        import hashlib

        if self._key is None:
            h = hashlib.sha1()
            for a in (self._F_target, self._t_tab, self._s):
                h.update(np.ascontiguousarray(a, dtype=float).tobytes())
            lim = self.shaping_limits
            h.update(repr((lim.force, lim.rate_up, lim.rate_down, lim.accel,
                           self.shaping_horizon)).encode())
            self._key = h.hexdigest()
        return self._key

    def _target_of_tau(self, tau):
        return np.interp(np.interp(tau, self._t_tab, self._s), self._s, self._F_target)

    def shaped(self, feed_override: float = 1.0):
        """Return the target shaped with preview for a run at ``feed_override`` (cached).

        Parameters
        ----------
        feed_override : float
            Factor on the feed [-], > 0.

        Returns
        -------
        (tau, F, dF, ddF) : tuple of ndarray
            Path time at the file's feed [s] (``t feed_override``, t the time since the
            path start) and the shaped force [N], its rate [N/s] and acceleration [N/s^2]
            in real time at that feed.
        """
        k = float(feed_override)
        if not (math.isfinite(k) and k > 0):
            raise ValueError(f'feed_override must be finite and > 0, got {feed_override!r}')
        hit = self._shaped.get(k)
        if hit is None:
            hit = _SHAPED_CACHE.get((self._shaping_key(), k, self.dt))
        if hit is None:
            T = self.duration / k
            # 1 ms, coarser only for very slow runs (at most 2e5 samples: 200 s at 1 ms)
            h = max(min(self.dt, SHAPING_DT), T / 2e5)
            n = int(math.ceil(T / h)) + 1
            t = np.arange(n) * h
            tau = np.minimum(t * k, self.duration)
            F, dF, ddF = shape_preview(self._target_of_tau(tau), h, self.shaping_limits,
                                       horizon=self.shaping_horizon)
            hit = (t * k, F, dF, ddF)
            if len(_SHAPED_CACHE) > 16:
                _SHAPED_CACHE.clear()
            _SHAPED_CACHE[(self._shaping_key(), k, self.dt)] = hit
        if len(self._shaped) > 8:
            self._shaped.clear()
        self._shaped[k] = hit
        return hit

    def shaped_at(self, s, feed_override: float = 1.0):
        """Shaped setpoint ``(F, dF, ddF)`` at arc length s [m] for ``feed_override``."""
        tau, F, dF, ddF = self.shaped(feed_override)
        x = np.interp(np.asarray(s, dtype=float), self._s, self._t_tab)
        return (_out(np.interp(x, tau, F)), _out(np.interp(x, tau, dF)),
                _out(np.interp(x, tau, ddF)))

    def feasibility(self, feed_override: float = 1.0) -> dict:
        """Whether the actuator can follow the path at ``feed_override``, and what would.

        Returns
        -------
        dict
            ``path_feasible`` (bool), ``feed_override_needed`` [-] (the override in use
            when feasible; else the largest at which the shaped force stays within
            ``shaping_tolerance`` of the target: :func:`feed_override_needed`),
            ``shaping_max_deviation`` [N] and ``shaping_deviation_at_mm`` (arc length of
            the largest deviation) [mm]; with the shaping's limits (``shaping_margin``
            of the actuator's).
        """
        k = float(feed_override)
        hit = self._feasibility.get(k)
        if hit is None:
            key = (self._shaping_key(), k, self.shaping_tolerance)
            r = _FEASIBILITY_CACHE.get(key)
            if r is None:
                r = feed_override_needed(self._target_of_tau, self.duration, k,
                                         self.shaping_limits, self.shaping_tolerance)
                if len(_FEASIBILITY_CACHE) > 64:
                    _FEASIBILITY_CACHE.clear()
                _FEASIBILITY_CACHE[key] = r
            at = float(np.interp(r['at_path_time'], self._t_tab, self._s))
            hit = self._feasibility[k] = {
                'path_feasible': bool(r['feasible']),
                'feed_override_needed': r['feed_override_needed'],
                'shaping_max_deviation': r['max_deviation'],
                'shaping_deviation_at_mm': at / MM,
            }
        return dict(hit)

    # ----------------------------------------------------------- target along s
    def target_force(self, s):
        """Limited target force before filtering at arc length s [m] -> [N]."""
        return _out(np.interp(np.asarray(s, dtype=float), self._s, self._F_target))

    def raw_force(self, s):
        """Strategy force before limits and filtering at arc length s [m] -> [N]."""
        return _out(np.interp(np.asarray(s, dtype=float), self._s, self._F_raw))

    def arc_length_at_time(self, t):
        """Arc length reached at time t from the feed [m] (0 before, L after)."""
        tr = np.asarray(t, dtype=float) - self.start_time
        return _out(np.interp(tr, self._t_tab, self._s))

    # ------------------------------------------------------------- time based
    def evaluate(self, t):
        """Force setpoint and derivatives at time t (vectorised).

        Parameters
        ----------
        t : float or array_like
            Time [s].

        Returns
        -------
        (F, dF, ddF) : tuple
            [N], [N/s], [N/s^2]; the initial value with zero derivatives before
            ``start_time``, the final value after the trajectory has settled.
        """
        tr = np.asarray(t, dtype=float) - self.start_time
        tg = self._t_grid
        F = np.interp(tr, tg, self._F)
        dF = np.interp(tr, tg, self._dF)
        ddF = np.interp(tr, tg, self._ddF)
        outside = (tr < 0.0) | (tr > tg[-1])
        dF = np.where(outside, 0.0, dF)
        ddF = np.where(outside, 0.0, ddF)
        return _out(F), _out(dF), _out(ddF)

    def at_time(self, t) -> SetpointSample:
        """Setpoint at time t [s] with the arc length [mm] and signed radius [mm]."""
        F, dF, ddF = self.evaluate(t)
        s = np.asarray(self.arc_length_at_time(t))
        R = np.asarray(self.path.radius_at(s))
        return SetpointSample(F, dF, ddF, _out(s / MM), _out(R / MM))
