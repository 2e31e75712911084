"""Commissioning excitation: force setpoints that make one recorded run identify the plant.

ROS-free, numpy only. SI units: N, N/s, N/s^2, s, Hz.

:class:`ExcitationProfile` is a setpoint profile like those of :mod:`flap_force_control.setpoint`
(``evaluate(t) -> (F, dF/dt, d2F/dt2)``, vectorised over ``t``), run by the ``setpoint_generator``
as ``mode = excitation``. Two kinds, both about a preload ``F_p`` that keeps the wheel in contact:

* ``prbs``: a pseudo-random multi-level sequence. Levels are drawn uniformly in
  ``[F_p - A, F_p + A]`` (consecutive ones at least ``A/4`` apart), each held for a
  log-uniform time in ``[1/(2 f_hi), 1/(2 f_lo)]``; one level moves to the next along the
  quintic smooth step of :func:`~flap_force_control.setpoint.smoothstep5` in ``0.2/f_hi``.
  The short holds excite the valve's and chamber's dynamics up to ``f_hi``, the long ones
  show the static balance (dead band, leakage, friction) down to ``f_lo``; the last level is
  ``F_p``, reached at ``duration``. The sequence is fixed by ``seed``.
* ``chirp``: ``F = F_p + A e(t) sin(phi(t))`` with a logarithmic sweep
  ``phi' = 2 pi f_lo (f_hi/f_lo)^(t/T)`` from ``f_lo`` to ``f_hi`` over ``T = duration`` and
  an envelope ``e(t) = S(t/T_e) S((T - t)/T_e)``, ``T_e = min(1/f_lo, T/10)``, that starts and
  ends the sweep smoothly at ``F_p``.

Before ``start_time`` and after ``start_time + duration`` the force is ``F_p``. Force, rate
and acceleration are continuous everywhere (the controller gets a smooth reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .setpoint import _Config, _out, smoothstep5

__all__ = ['ExcitationProfile', 'EXCITATION_KINDS']

#: Accepted values of :attr:`ExcitationProfile.kind`.
EXCITATION_KINDS = ('prbs', 'chirp')
#: Highest band edge accepted [Hz] (the valve and sensor chain ends near 50 Hz).
F_HI_MAX = 50.0


@dataclass(frozen=True)
class ExcitationProfile(_Config):
    """Commissioning excitation about a preload: a multi-level pseudo-random sequence or a chirp.

    Parameters
    ----------
    kind : str
        ``prbs`` (pseudo-random multi-level steps) or ``chirp`` (logarithmic sine sweep).
    preload : float
        Mean force [N]; ``preload - amplitude`` must stay > 0 N so the wheel keeps contact.
    amplitude : float
        Largest deviation from the preload [N], >= 0.
    f_lo, f_hi : float
        Band of the excitation [Hz], ``0 < f_lo <= f_hi <= 50``.
    duration : float
        Length of the excitation [s], at least one period of ``f_lo``.
    seed : int
        Seed of the pseudo-random sequence (``prbs``), >= 0.
    start_time : float
        Time the excitation begins [s] (the generator's ``start_delay``).

    Raises
    ------
    ValueError
        From construction with the reason :meth:`validate` gives.
    """

    kind: str = 'prbs'         # prbs | chirp
    preload: float = 60.0      # mean force [N]
    amplitude: float = 30.0    # deviation from the preload [N]
    f_lo: float = 0.2          # lowest frequency of the band [Hz]
    f_hi: float = 5.0          # highest frequency of the band [Hz]
    duration: float = 30.0     # length of the excitation [s]
    seed: int = 0              # seed of the pseudo-random sequence [-]
    start_time: float = 0.0    # start of the excitation [s]

    _strings = ('kind',)

    def __post_init__(self):
        super().__post_init__()
        if self.kind == 'prbs':
            t, lv = self._sequence()
            object.__setattr__(self, '_switch', t)
            object.__setattr__(self, '_levels', lv)

    def validate(self):
        """Return None when valid, otherwise the reason (str)."""
        r = self._check_types()
        if r:
            return r
        if self.kind not in EXCITATION_KINDS:
            return f'kind must be one of {", ".join(EXCITATION_KINDS)}, got {self.kind!r}'
        for n in ('preload', 'amplitude', 'f_lo', 'f_hi', 'duration', 'start_time'):
            if not math.isfinite(getattr(self, n)):
                return f'{n} must be finite'
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or self.seed < 0:
            return f'seed must be an integer >= 0, got {self.seed!r}'
        if self.amplitude < 0:
            return f'amplitude must be >= 0 N, got {self.amplitude!r}'
        if not self.preload - self.amplitude > 0:
            return (f'preload ({self.preload!r} N) must exceed amplitude ({self.amplitude!r} N): '
                    'the wheel must stay in contact during the excitation')
        if not 0 < self.f_lo <= self.f_hi <= F_HI_MAX:
            return (f'the band must satisfy 0 < f_lo <= f_hi <= {F_HI_MAX:g} Hz, got '
                    f'f_lo={self.f_lo!r}, f_hi={self.f_hi!r}')
        if not self.duration * self.f_lo >= 1.0:
            return (f'duration ({self.duration!r} s) must cover at least one period of f_lo '
                    f'({1.0 / self.f_lo:.6g} s)')
        return None

    # ---------------------------------------------------------------------------- prbs
    @property
    def rise_time(self) -> float:
        """Duration of one level change of the ``prbs`` kind [s]."""
        return 0.2 / self.f_hi

    def _sequence(self):
        """Switch instants [s, from the start] and levels [N] of the ``prbs`` kind.

        Level ``i`` is reached along a smooth step that begins at ``switch[i]``; ``levels[0]``
        is the preload at time 0 and the last level is the preload again.
        """
        rng = np.random.default_rng(int(self.seed))
        lo, hi = math.log(0.5 / self.f_hi), math.log(0.5 / self.f_lo)
        P, A, T = self.preload, self.amplitude, self.duration
        tr = self.rise_time
        switch, levels = [0.0], [P]
        t = 0.0
        while True:
            hold = max(math.exp(rng.uniform(lo, hi)), 2.0 * tr)
            level = levels[-1]
            for _ in range(20):
                level = rng.uniform(P - A, P + A)
                if abs(level - levels[-1]) >= 0.25 * A:
                    break
            if t + hold + tr > T - tr:
                break
            switch.append(t)
            levels.append(level)
            t += hold
        switch.append(max(T - tr, t))
        levels.append(P)
        # the first entry is the preload before the start; the step to levels[1] starts at 0
        return np.array(switch[1:]), np.array(levels)

    # ---------------------------------------------------------------------------- evaluate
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
        tau = np.asarray(t, dtype=float) - self.start_time
        if self.kind == 'prbs':
            return self._eval_prbs(tau)
        return self._eval_chirp(tau)

    def _eval_prbs(self, tau):
        sw, lv = self._switch, self._levels
        i = np.searchsorted(sw, tau, side='right')   # steps begun so far; lv[i] is the target
        k = np.clip(i - 1, 0, sw.size - 1)
        frm = lv[np.maximum(i - 1, 0)]
        to = lv[i]
        tr = self.rise_time
        S, dS, ddS = smoothstep5((tau - sw[k]) / tr)
        before = i == 0
        d = np.where(before, 0.0, to - frm)
        F = np.where(before, self.preload, frm + d * S)
        return _out(F), _out(d * dS / tr), _out(d * ddS / tr ** 2)

    def _eval_chirp(self, tau):
        T, f0 = self.duration, self.f_lo
        Te = min(1.0 / f0, 0.1 * T)
        x = np.clip(tau, 0.0, T)
        k = self.f_hi / f0
        if k > 1.0 + 1e-12:
            lk = math.log(k)
            phi = 2.0 * math.pi * f0 * T * (np.power(k, x / T) - 1.0) / lk
            w = 2.0 * math.pi * f0 * np.power(k, x / T)
            dw = w * lk / T
        else:
            phi = 2.0 * math.pi * f0 * x
            w = np.full_like(x, 2.0 * math.pi * f0)
            dw = np.zeros_like(x)
        S1, d1, dd1 = smoothstep5(tau / Te)
        S2, d2, dd2 = smoothstep5((T - tau) / Te)
        d1, dd1 = d1 / Te, dd1 / Te ** 2
        d2, dd2 = -d2 / Te, dd2 / Te ** 2
        e = S1 * S2
        de = d1 * S2 + S1 * d2
        dde = dd1 * S2 + 2.0 * d1 * d2 + S1 * dd2
        s, c = np.sin(phi), np.cos(phi)
        A = self.amplitude
        F = self.preload + A * e * s
        dF = A * (de * s + e * c * w)
        ddF = A * (dde * s + 2.0 * de * c * w + e * (c * dw - s * w * w))
        return _out(F), _out(dF), _out(ddF)
