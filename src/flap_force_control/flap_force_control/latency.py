"""Timing statistics of the force loop (ROS-free): sample-to-command latency and command gaps.

:class:`LatencyWindow` is a ring buffer of the last ``size`` latencies with percentiles on demand;
:class:`LoopDelayEstimate` is the running sample-to-actuation delay that AFSMC's loop-delay
schedule is given; :class:`LoopStats` counts what the controller node reports on ``/diagnostics``
(``samples_in``, ``commands_out``, ``late_commands``, ``overruns``, ``max_period_s`` and the
``latency_*_ms`` keys).

Both are built for the hot path: recording costs a few list and attribute stores (no allocation, no
numpy); the percentiles are computed only when the diagnostics are published (once a second).
"""
from __future__ import annotations

import math

__all__ = ['LATE_PERIODS', 'OVERRUN_PERIODS', 'LatencyWindow', 'LoopDelayEstimate', 'LoopStats']

#: A command later than this many nominal periods after the previous one counts as late [-].
LATE_PERIODS = 1.5
#: A gap of more than this many periods counts as an overrun (the node's older, coarser count) [-].
OVERRUN_PERIODS = 2.0


class LatencyWindow:
    """Ring buffer of the last ``size`` values with percentiles.

    Parameters
    ----------
    size : int
        Number of values kept (the sliding window) [-].
    """

    __slots__ = ('size', '_buf', '_i', '_n', 'total')

    def __init__(self, size: int = 2000):
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise ValueError(f'size must be an integer >= 1, got {size!r}')
        self.size = size
        self._buf = [0.0] * size
        self._i = 0
        self._n = 0
        #: Values recorded since construction or :meth:`clear` (also those out of the window) [-].
        self.total = 0

    def add(self, value: float) -> None:
        """Record one value (overwrites the oldest once the window is full)."""
        i = self._i
        self._buf[i] = value
        i += 1
        self._i = 0 if i == self.size else i
        if self._n < self.size:
            self._n += 1
        self.total += 1

    def __len__(self) -> int:
        return self._n

    def clear(self) -> None:
        """Forget every value."""
        self._i = self._n = self.total = 0

    def values(self) -> list[float]:
        """Return the values in the window, oldest first."""
        if self._n < self.size:
            return self._buf[:self._n]
        return self._buf[self._i:] + self._buf[:self._i]

    def percentile(self, q: float) -> float:
        """Return the ``q``-th percentile (0..100) of the window (linear); NaN when empty."""
        return self.percentiles((q,))[0]

    def percentiles(self, qs) -> list[float]:
        """Percentiles ``qs`` (each 0..100) of the window from one sort; NaNs when empty.

        Linear interpolation between the closest ranks (numpy's default ``'linear'`` method).
        """
        n = self._n
        if n == 0:
            return [math.nan] * len(qs)
        data = sorted(self._buf[:n])
        out = []
        for q in qs:
            if not 0.0 <= q <= 100.0:
                raise ValueError(f'percentile must be in [0, 100], got {q!r}')
            pos = (n - 1) * q / 100.0
            lo = int(pos)
            hi = min(lo + 1, n - 1)
            out.append(data[lo] + (data[hi] - data[lo]) * (pos - lo))
        return out

    def max(self) -> float:
        """Largest value in the window; NaN when empty."""
        return max(self._buf[:self._n]) if self._n else math.nan


class LoopDelayEstimate:
    r"""Running estimate of a loop's sample-to-actuation delay ``D`` [s].

    Each step that computes a command from a fresh sample adds its latency ``l`` (sample stamp
    to the command's publication) and the interval ``h`` since the previous sample (by their
    stamps). The command then waits for the next exchange with the valve and is held until the
    one after; with irregular intervals the wait of an arbitrary instant is the size-biased
    interval, so

    .. math::

        D = \bar l + \overline{h^2} / \bar h,

    each mean exponentially weighted over ``tau`` seconds of nominal periods (``D = l + h`` for
    a regular loop). Inputs above ``cap`` are counted as ``cap``: a gap that long is the
    supervisor's (a stale sample puts the valve in its safe state), not the loop's delay.

    Parameters
    ----------
    period : float
        Nominal control period [s] (sets the weight ``1 - exp(-period / tau)`` of each step).
    tau : float
        Averaging time [s], > 0.
    cap : float
        Largest latency or interval counted [s], > 0.
    """

    __slots__ = ('_w', 'cap', '_l', '_h', '_h2')

    def __init__(self, period: float, tau: float = 0.5, cap: float = 0.05):
        for name, v in (('period', period), ('tau', tau), ('cap', cap)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be a finite number > 0 [s], got {v!r}')
        self._w = 1.0 - math.exp(-period / tau)
        self.cap = float(cap)
        self._l = self._h = self._h2 = None

    def add(self, latency: float, interval: float) -> None:
        """Add one step's ``latency`` and sample ``interval`` [s] (NaN or negative: ignored)."""
        if not (latency >= 0.0 and interval > 0.0):   # False for NaN
            return
        lat, h = min(latency, self.cap), min(interval, self.cap)
        if self._l is None:
            self._l, self._h, self._h2 = lat, h, h * h
            return
        w = self._w
        self._l += w * (lat - self._l)
        self._h += w * (h - self._h)
        self._h2 += w * (h * h - self._h2)

    @property
    def delay(self) -> float | None:
        """The estimate ``D`` [s]; None before the first step."""
        if self._l is None:
            return None
        return self._l + self._h2 / self._h


class LoopStats:
    """Counters and latency window of the force loop.

    Parameters
    ----------
    period : float
        Nominal control period [s] (``1 / rate``): the scale of ``late_commands`` and ``overruns``.
    window : int
        Number of commands the latency percentiles are taken over [-].
    """

    __slots__ = ('period', 'latency', 'samples_in', 'commands_out', 'late_commands', 'overruns',
                 'max_gap', '_late_gap', '_overrun_gap', '_last')

    def __init__(self, period: float, window: int = 2000):
        if not (isinstance(period, float) and math.isfinite(period) and period > 0):
            raise ValueError(f'period must be a finite number > 0 [s], got {period!r}')
        self.period = period
        self._late_gap = LATE_PERIODS * period
        self._overrun_gap = OVERRUN_PERIODS * period
        self.latency = LatencyWindow(window)
        self.samples_in = 0      #: force samples received (also those not used) [-]
        self.commands_out = 0    #: valve commands published [-]
        self.late_commands = 0   #: commands more than 1.5 periods after the previous one [-]
        self.overruns = 0        #: commands more than 2 periods after the previous one [-]
        self.max_gap = 0.0       #: largest gap between two commands since the last report [s]
        self._last = None

    def command(self, t: float, latency: float | None = None) -> None:
        """Count a command published at ``t`` [s, monotonic], ``latency`` [s] after its sample.

        ``latency`` None: not computed from a fresh sample (a watchdog command), not in the window.
        """
        last = self._last
        self._last = t
        self.commands_out += 1
        if last is not None:
            gap = t - last
            if gap > self._late_gap:
                self.late_commands += 1
                if gap > self._overrun_gap:
                    self.overruns += 1
            if gap > self.max_gap:
                self.max_gap = gap
        if latency is not None:
            self.latency.add(latency)

    def report(self) -> dict:
        """Return the diagnostics values; reset ``max_gap`` (the largest gap since the last report).

        Keys: ``samples_in``, ``commands_out``, ``late_commands``, ``overruns``, ``max_period_s``,
        ``latency_p50_ms``, ``latency_p99_ms``, ``latency_max_ms`` (NaN before the first one) and
        ``latency_window`` (commands in the window).
        """
        p50, p99 = self.latency.percentiles((50.0, 99.0))
        out = {'samples_in': self.samples_in, 'commands_out': self.commands_out,
               'late_commands': self.late_commands, 'overruns': self.overruns,
               'max_period_s': self.max_gap,
               'latency_p50_ms': 1e3 * p50, 'latency_p99_ms': 1e3 * p99,
               'latency_max_ms': 1e3 * self.latency.max(),
               'latency_window': len(self.latency)}
        self.max_gap = 0.0
        return out
