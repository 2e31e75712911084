r"""Ringing detector of the force loop (ROS-free): an oscillation at a steady setpoint, named.

A loop that rings trips no fault: the force stays in range, the samples are fresh, the valve is
driven. On a real cell that is the failure a slow I/O module or a gain set too hot for the cell
produces (docs/controllers.md, "The loop-delay schedule"), and the operator should see it named
on ``/diagnostics`` rather than infer it from a plot.

Over consecutive windows of ``window`` seconds of tracking steps, a window is judged when the
reference stays within ``steady_band`` (peak to peak) over it and over the window before it (so
the transient after a setpoint change, which ends within the window after the change, is never
judged): with ``e = y - r`` and ``\bar e`` its mean over the window,

.. math::

    \mathrm{rms} = \sqrt{\overline{(e - \bar e)^2}}, \qquad
    f = \frac{\#\{\text{sign changes of } e - \bar e\}}{2\,T_{window}},

and the loop is ringing while ``rms > threshold``. The mean is removed, so a steady offset (a
force ceiling, a wrong tare) is not ringing; a window whose reference moves (a path, a sine, a
ramp), and the window after it, are not judged and clear the verdict (nothing is claimed where
nothing was judged), as does leaving tracking (:meth:`RingingDetector.restart`). A ringing loop is
so named from two windows after it starts, for as long as it rings at a steady setpoint.
Sensor noise of 0.1 N RMS and normal tracking at a hold (0.1-0.3 N) stay far below the default
threshold of 1 N; the chain's ringing without the loop-delay schedule was 2-9 N mean |e|.
"""
from __future__ import annotations

import math

__all__ = ['RingingDetector']


class RingingDetector:
    """Judge windows of (time, reference, measured) for an oscillation at a steady reference.

    Parameters
    ----------
    window : float
        Window length [s], > 0.
    threshold : float
        RMS of the error about its mean above which a steady window counts as ringing [N], > 0.
    steady_band : float
        Largest peak-to-peak of the reference within a window that is judged [N], >= 0.
    min_samples : int
        Fewest samples a window needs to be judged (fewer: the window is dropped) [-], >= 2.

    Attributes
    ----------
    ringing : bool
        The verdict of the last window: False where it was not judged.
    rms : float
        The last judged window's error RMS about the mean [N] (NaN before the first).
    frequency : float
        Its error's sign-change frequency [Hz] (NaN before the first judged window).
    windows : int
        Windows judged so far [-].
    """

    __slots__ = ('window', 'threshold', 'steady_band', 'min_samples', 'ringing', 'rms',
                 'frequency', 'windows', '_t0', '_e', '_r_lo', '_r_hi', '_prev')

    def __init__(self, window: float = 1.0, threshold: float = 1.0, steady_band: float = 1.0,
                 min_samples: int = 20):
        for name, v, low in (('window', window, 0.0), ('threshold', threshold, 0.0)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > low):
                raise ValueError(f'{name} must be a finite number > 0, got {v!r}')
        if not (isinstance(steady_band, (int, float)) and math.isfinite(steady_band)
                and steady_band >= 0):
            raise ValueError(f'steady_band must be a finite number >= 0 [N], got {steady_band!r}')
        if isinstance(min_samples, bool) or not isinstance(min_samples, int) or min_samples < 2:
            raise ValueError(f'min_samples must be an integer >= 2, got {min_samples!r}')
        self.window = float(window)
        self.threshold = float(threshold)
        self.steady_band = float(steady_band)
        self.min_samples = min_samples
        self.ringing = False
        self.rms = self.frequency = math.nan
        self.windows = 0
        self.restart()

    @property
    def collecting(self) -> bool:
        """Whether a window is in progress."""
        return self._t0 is not None

    def restart(self) -> None:
        """Drop the window in progress and the one before, and clear the verdict."""
        self._new_window()
        self._prev = None   # (r_lo, r_hi) of the window before, or None
        self.ringing = False

    def _new_window(self) -> None:
        self._t0 = None
        self._e = []
        self._r_lo = math.inf
        self._r_hi = -math.inf

    def add(self, t: float, reference: float, measured: float) -> None:
        """Add one tracking step at ``t`` [s]; non-finite values are ignored."""
        e = measured - reference
        if not (e - e == 0.0 and t - t == 0.0):   # NaN or inf
            return
        if self._t0 is None:
            self._t0 = t
        elif t - self._t0 >= self.window:
            self._judge()
            self._prev = (self._r_lo, self._r_hi) if len(self._e) >= self.min_samples else None
            self._new_window()
            self._t0 = t
        self._e.append(e)
        if reference < self._r_lo:
            self._r_lo = reference
        if reference > self._r_hi:
            self._r_hi = reference

    def _judge(self) -> None:
        e = self._e
        if len(e) < self.min_samples or self._prev is None or max(
                self._r_hi, self._prev[1]) - min(self._r_lo, self._prev[0]) > self.steady_band:
            self.ringing = False   # not judged: nothing claimed
            return
        mean = sum(e) / len(e)
        d = [x - mean for x in e]
        self.rms = math.sqrt(sum(x * x for x in d) / len(d))
        changes = sum(1 for a, b in zip(d[:-1], d[1:], strict=True) if (a < 0.0) != (b < 0.0))
        self.frequency = changes / (2.0 * self.window)
        self.ringing = self.rms > self.threshold
        self.windows += 1
