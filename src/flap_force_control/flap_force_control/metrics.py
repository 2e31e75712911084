"""Force-tracking quality metrics (ROS-free core).

The paper (Hong, Zhou, Qi 2024, Section 6, Table 2) reports an "average control error" and
a qualitative "chattering extent" without defining either. This module fixes one
reproducible reading (PAPER_NOTES section 4) and uses it everywhere: in the metrics node
(sliding window), in the offline paper reproduction and in the bag analysis tool.

Definitions, for samples ``k = 0 .. n-1`` at times ``t_k`` (non-decreasing) [s]:

* tracking error ``e_k = y_k - r_k`` [N] (the paper's ``e = x - x_d``; only ``|e|`` and
  ``e^2`` enter the metrics, so the sign convention does not matter here);
* ``mean_abs_error = (1/n) sum_k |e_k|`` [N]: the sample mean over the whole run,
  transient included (the paper's "average control error" read this way);
* ``mean_abs_error_settled``: the same mean over the samples with
  ``t_k >= t_0 + settle_time`` [N] (NaN when no sample qualifies);
* ``rms_error = sqrt((1/n) sum_k e_k^2)`` [N], ``max_abs_error = max_k |e_k|`` [N];
* ``chattering_tv = sum_k |u_{k+1} - u_k| / (t_{n-1} - t_0)`` [V/s]: the total variation
  of the valve command per second ("chattering extent", first reading);
* ``chattering_hf_rms = sqrt((1/n) sum_k h_k^2)`` [V]: the RMS of ``h = HP(u)``, the
  command passed through a causal 2nd-order Butterworth high-pass filter with corner
  ``hf_cutoff_hz`` ("chattering extent", second reading). The filter is designed for the
  command's sample rate ``fs = 1 / median(t_{k+1} - t_k)``, the median taken over the
  first :data:`RATE_ESTIMATE_INTERVALS` intervals (so a streaming accumulator knows the
  rate after a bounded prefix and agrees exactly with the batch function); the samples
  are taken as uniformly spaced at that rate. The filter state starts at the steady
  state of a constant input ``u_0``, so a constant offset (e.g. the valve's 5 V neutral)
  produces no start-up transient. NaN when ``fs <= 2 hf_cutoff_hz`` or the rate cannot
  be estimated;
* ``saturation_fraction = (1/n) sum_k limited_k`` [-] (NaN when ``limited`` is not given);
* process error ``p_k = y_k - P(s_k)`` [N] along a path: the force against the UNSHAPED
  process target ``P`` at the arc length ``s_k`` reached at ``t_k`` (the strategy's force from
  the contact model in ``[f_min, f_max]``, before the reference filter, its rate and
  acceleration limits and the preview shaping), apart from the tracking error against the
  published setpoint: :func:`process_error` gives its ``rms``, ``max`` (of ``|p|``) and
  ``mean_abs`` [N]; :func:`process_error_from_arc_length` first holds the setpoints' arc
  length onto the force stamps (:func:`align_by_time`, zero-order: the arc length is a position).

Reference of a recorded run (metrics node with ``source`` ``force``, ``analyze_bag``, the cell
demo): the setpoint messages come at their own rate (200 Hz), the force at 1 kHz. The reference
at a force stamp ``t`` is the latest setpoint with ``t_j <= t`` carried forward with its own
derivatives, as the controller carries it (:func:`flap_force_control.supervisor.held_setpoint`):
``r = F_j + F'_j a + F''_j a^2 / 2`` with the age ``a = min(t - t_j, hold_max)``
(:func:`hold_setpoint`; ``hold_max`` default :data:`SETPOINT_HOLD_MAX`, the controller's
``setpoint_hold_max``), so the live figures measure what the offline harness
(:func:`flap_force_control.harness.simulate_path`) measures. ``hold_max = 0`` gives the zero-order
hold of :func:`align_by_time`, the former measure: on a ramp of rate ``F'`` it lags the reference
the controller follows by up to ``F'`` times the setpoint period (several N at the hundreds of N/s
of a blade's leading edge), an artefact of the message rate, not a tracking error.

All functions check their inputs and raise :class:`ValueError` with a message naming the
problem (mismatched lengths, non-monotone or non-finite time, non-finite data, a negative
``hold_max``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Optional, Tuple

import numpy as np

from flap_force_control.supervisor import LoopConfig

__all__ = [
    'RATE_ESTIMATE_INTERVALS',
    'expected_abs',
    'TrackingMetricsResult',
    'tracking_metrics',
    'chattering_tv',
    'chattering_hf_rms',
    'highpass_sos',
    'MetricsAccumulator',
    'WindowedMetrics',
    'align_by_time',
    'SETPOINT_HOLD_MAX',
    'hold_setpoint',
    'ProcessErrorResult',
    'process_error',
    'process_error_from_arc_length',
    'combine_metrics',
    'preload',
]

#: Number of leading sample intervals whose median defines the command's sample rate for
#: the high-pass filter (batch and streaming use the same prefix, so they agree exactly).
RATE_ESTIMATE_INTERVALS = 1000

#: Longest age a setpoint is carried forward by :func:`hold_setpoint` by default [s]: the
#: controller's own (``LoopConfig.setpoint_hold_max``, its ``setpoint_hold_max`` parameter).
SETPOINT_HOLD_MAX = LoopConfig.setpoint_hold_max

#: What :func:`hold_setpoint` does with a non-finite rate or acceleration.
NON_FINITE_CHOICES = ('raise', 'refuse')

_HP_ORDER = 2


def _signal():
    """Return ``scipy.signal``, imported on first use.

    It takes seconds to import; nodes that import this module should start fast.
    """
    from scipy import signal
    return signal


def preload() -> None:
    """Import ``scipy.signal`` now (about 1-2 s).

    Call it e.g. from a background thread at node start, so that the first chattering
    computation does not stall an executor.
    """
    _signal()


# --------------------------------------------------------------------------------------
# result type
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrackingMetricsResult:
    """Tracking-quality figures of one run or window.

    Attributes
    ----------
    duration_s : float
        ``t_{n-1} - t_0`` [s] (0 for a single sample, NaN for none).
    samples : int
        Number of samples ``n`` [-].
    mean_abs_error : float
        Mean absolute tracking error over all samples [N].
    mean_abs_error_settled : float
        Mean absolute error over the samples with ``t >= t_0 + settle_time`` [N].
    rms_error : float
        Root-mean-square tracking error [N].
    max_abs_error : float
        Maximum absolute tracking error [N].
    chattering_tv : float
        Total variation of the valve command divided by the duration [V/s]; NaN without
        a command or for a zero duration.
    chattering_hf_rms : float
        RMS of the command's content above the high-pass cutoff [V]; NaN without a
        command or when the sample rate does not resolve the cutoff.
    saturation_fraction : float
        Share of samples whose command was limited [-]; NaN without ``limited``.
    """

    duration_s: float
    samples: int
    mean_abs_error: float
    mean_abs_error_settled: float
    rms_error: float
    max_abs_error: float
    chattering_tv: float
    chattering_hf_rms: float
    saturation_fraction: float

    @classmethod
    def empty(cls) -> 'TrackingMetricsResult':
        """Return the result for zero samples: ``samples = 0`` and every figure NaN."""
        nan = float('nan')
        return cls(nan, 0, nan, nan, nan, nan, nan, nan, nan)

    def to_dict(self) -> dict:
        """Plain ``dict`` of the fields (floats and one int), e.g. for JSON output."""
        return asdict(self)


def combine_metrics(errors: 'TrackingMetricsResult',
                    command: Optional['TrackingMetricsResult']) -> 'TrackingMetricsResult':
    """Error figures from ``errors`` and chattering/saturation from ``command``.

    For streams on different time bases: the error figures come from force samples with the
    setpoint held onto their stamps, the chattering and saturation from the valve commands on
    their own stamps (sampling the command at the force stamps would skip commands and bias
    the total variation low). ``analyze_bag`` and the ``metrics`` node (``source`` = ``force``)
    both combine this way.

    Parameters
    ----------
    errors : TrackingMetricsResult
        Metrics of the force/setpoint samples (their command figures are ignored).
    command : TrackingMetricsResult or None
        Metrics of the command samples (their error figures are ignored); None: no command,
        so chattering and saturation are NaN.

    Returns
    -------
    TrackingMetricsResult
    """
    nan = float('nan')
    return TrackingMetricsResult(
        duration_s=errors.duration_s, samples=errors.samples, mean_abs_error=errors.mean_abs_error,
        mean_abs_error_settled=errors.mean_abs_error_settled, rms_error=errors.rms_error,
        max_abs_error=errors.max_abs_error,
        chattering_tv=command.chattering_tv if command else nan,
        chattering_hf_rms=command.chattering_hf_rms if command else nan,
        saturation_fraction=command.saturation_fraction if command else nan)


# --------------------------------------------------------------------------------------
# input checking
# --------------------------------------------------------------------------------------
def expected_abs(e, sigma: float):
    """``E|e + n|`` for ``n ~ N(0, sigma^2)`` (the folded normal's mean) [N], vectorised.

    ``sigma sqrt(2/pi) exp(-e^2 / (2 sigma^2)) + e erf(e / (sigma sqrt 2))``: the mean |error|
    the metric sees, in expectation over the sensor noise, of a sample whose noise-free error
    is ``e``. It is at least ``max(|e|, sigma sqrt(2/pi))``.
    """
    from scipy.special import erf  # scipy is imported lazily in this module

    e = np.asarray(e, dtype=float)
    if sigma <= 0.0:
        return np.abs(e)
    return (sigma * math.sqrt(2.0 / math.pi) * np.exp(-0.5 * (e / sigma) ** 2)
            + e * erf(e / (sigma * math.sqrt(2.0))))


def _as_1d(name: str, x, n: Optional[int] = None, dtype=float) -> np.ndarray:
    arr = np.asarray(x, dtype=dtype)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(f'{name} must be one-dimensional, got shape {arr.shape}')
    if n is not None and arr.shape[0] != n:
        raise ValueError(f'{name} has {arr.shape[0]} samples but t has {n}: lengths must match')
    if dtype is float and not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise ValueError(f'{name} contains {bad} non-finite value(s) (NaN or inf)')
    return arr


def _check_time(t, name: str = 't') -> np.ndarray:
    t = _as_1d(name, t)
    if t.size > 1:
        d = np.diff(t)
        if np.any(d < 0):
            k = int(np.argmax(d < 0))
            raise ValueError(
                f'{name} must be non-decreasing (monotone): {name}[{k + 1}] = {t[k + 1]!r} '
                f'< {name}[{k}] = {t[k]!r}')
    return t


def _check_cutoff(hf_cutoff_hz: float) -> float:
    c = float(hf_cutoff_hz)
    if not math.isfinite(c) or c <= 0.0:
        raise ValueError('hf_cutoff_hz must be a finite positive frequency [Hz], '
                         f'got {hf_cutoff_hz!r}')
    return c


def _check_settle(settle_time: float) -> float:
    s = float(settle_time)
    if not math.isfinite(s) or s < 0.0:
        raise ValueError(f'settle_time must be finite and >= 0 [s], got {settle_time!r}')
    return s


# --------------------------------------------------------------------------------------
# building blocks
# --------------------------------------------------------------------------------------
def highpass_sos(cutoff_hz: float, sample_rate_hz: float) -> Optional[np.ndarray]:
    """Second-order Butterworth high-pass filter as second-order sections.

    Parameters
    ----------
    cutoff_hz : float
        Corner frequency [Hz] (-3 dB).
    sample_rate_hz : float
        Sample rate ``fs`` [Hz].

    Returns
    -------
    numpy.ndarray or None
        SOS array of shape (1, 6), or None when ``fs <= 2 cutoff_hz`` (the cutoff is at
        or above the Nyquist frequency, so there is no content "above" it to measure) or
        ``fs`` is not finite and positive.
    """
    c = _check_cutoff(cutoff_hz)
    fs = float(sample_rate_hz)
    if not math.isfinite(fs) or fs <= 0.0 or fs <= 2.0 * c:
        return None
    return _signal().butter(_HP_ORDER, c, btype='highpass', fs=fs, output='sos')


def _rate_from_prefix(t: np.ndarray) -> float:
    """Sample rate [Hz] from the median of the first RATE_ESTIMATE_INTERVALS intervals."""
    if t.size < 2:
        return float('nan')
    dt = float(np.median(np.diff(t[:RATE_ESTIMATE_INTERVALS + 1])))
    return 1.0 / dt if dt > 0.0 else float('nan')


def chattering_tv(t, u) -> float:
    """Total variation of a command per unit time.

    ``TV/T = sum_k |u_{k+1} - u_k| / (t_{n-1} - t_0)``

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times [s], non-decreasing.
    u : array_like, shape (n,)
        Command [V].

    Returns
    -------
    float
        Total variation per second [V/s]; NaN for fewer than two samples or zero duration.

    Raises
    ------
    ValueError
        Mismatched lengths, non-monotone or non-finite input.
    """
    t = _check_time(t)
    u = _as_1d('u', u, t.size)
    if t.size < 2:
        return float('nan')
    dur = float(t[-1] - t[0])
    if dur <= 0.0:
        return float('nan')
    return float(np.sum(np.abs(np.diff(u)))) / dur


def chattering_hf_rms(t, u, cutoff_hz: float = 10.0, *,
                      sample_rate_hz: Optional[float] = None) -> float:
    """RMS of a command's content above a cutoff frequency.

    ``h = HP(u)`` with a causal 2nd-order Butterworth high-pass (``scipy.signal.sosfilt``)
    whose state starts at the steady state for the constant input ``u_0``;
    result ``sqrt(mean(h^2))``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times [s], non-decreasing; they only set the sample rate (see
        ``sample_rate_hz``), the samples are treated as uniformly spaced.
    u : array_like, shape (n,)
        Command [V].
    cutoff_hz : float, optional
        High-pass corner frequency [Hz], default 10.
    sample_rate_hz : float, optional
        Sample rate [Hz] to design the filter for; default ``1/median(dt)`` over the first
        :data:`RATE_ESTIMATE_INTERVALS` intervals.

    Returns
    -------
    float
        High-frequency RMS [V]; NaN for fewer than two samples (without an explicit rate)
        or when the rate does not exceed twice the cutoff.

    Raises
    ------
    ValueError
        Mismatched lengths, non-monotone or non-finite input, bad cutoff.
    """
    t = _check_time(t)
    u = _as_1d('u', u, t.size)
    _check_cutoff(cutoff_hz)
    if t.size == 0:
        return float('nan')
    fs = _rate_from_prefix(t) if sample_rate_hz is None else float(sample_rate_hz)
    sos = highpass_sos(cutoff_hz, fs)
    if sos is None:
        return float('nan')
    zi = _signal().sosfilt_zi(sos) * u[0]
    h, _ = _signal().sosfilt(sos, u, zi=zi)
    return float(np.sqrt(np.mean(h * h)))


# --------------------------------------------------------------------------------------
# streaming accumulator (the batch function is built on it)
# --------------------------------------------------------------------------------------
class MetricsAccumulator:
    """Streaming, constant-memory computation of :class:`TrackingMetricsResult`.

    Feed the data chunk by chunk with :meth:`add`; :meth:`result` gives the same numbers
    as :func:`tracking_metrics` on the concatenated data (to rounding of the running
    sums). Memory is bounded: besides a handful of running sums it keeps at most the first
    ``RATE_ESTIMATE_INTERVALS + 1`` command samples, until the sample rate for the
    high-pass filter is known, then only the filter state.

    Parameters
    ----------
    settle_time : float, optional
        Settling window [s]: ``mean_abs_error_settled`` uses samples with
        ``t >= t_0 + settle_time``. Default 0.
    hf_cutoff_hz : float, optional
        Corner of the chattering high-pass [Hz]. Default 10.
    sample_rate_hz : float, optional
        Sample rate of the command [Hz] for the high-pass; default: estimated from the
        first ``RATE_ESTIMATE_INTERVALS`` intervals (see module docstring).

    Raises
    ------
    ValueError
        Bad settle time, cutoff or sample rate.
    """

    def __init__(self, settle_time: float = 0.0, hf_cutoff_hz: float = 10.0,
                 sample_rate_hz: Optional[float] = None):
        self.settle_time = _check_settle(settle_time)
        self.hf_cutoff_hz = _check_cutoff(hf_cutoff_hz)
        if sample_rate_hz is not None:
            fs = float(sample_rate_hz)
            if not math.isfinite(fs) or fs <= 0.0:
                raise ValueError('sample_rate_hz must be finite and > 0 [Hz], '
                                 f'got {sample_rate_hz!r}')
            self._fixed_rate: Optional[float] = fs
        else:
            self._fixed_rate = None
        self._n = 0
        self._t0 = float('nan')
        self._t_last = float('nan')
        self._sum_abs = 0.0
        self._sum_sq = 0.0
        self._max_abs = float('nan')
        self._sum_abs_settled = 0.0
        self._n_settled = 0
        # command (None until known whether commands come)
        self._has_cmd: Optional[bool] = None
        self._u_last = float('nan')
        self._tv = 0.0
        self._hf_sum_sq = 0.0
        self._sos: Optional[np.ndarray] = None
        self._zi: Optional[np.ndarray] = None
        self._hf_state = 'pending'   # 'pending' (buffering), 'running', 'undefined'
        self._buf_t: list = []
        self._buf_u: list = []
        # limited
        self._has_lim: Optional[bool] = None
        self._n_lim = 0

    @property
    def samples(self) -> int:
        """Number of samples added so far [-]."""
        return self._n

    def add(self, t, reference, measured, command=None, limited=None) -> 'MetricsAccumulator':
        """Add one chunk of samples.

        Parameters
        ----------
        t : array_like, shape (m,)
            Sample times [s], non-decreasing within the chunk and not before the last
            sample of the previous chunk.
        reference : array_like, shape (m,)
            Reference force ``r`` [N].
        measured : array_like, shape (m,)
            Measured force ``y`` [N].
        command : array_like, shape (m,), optional
            Valve command ``u`` [V]; give it in every chunk or in none.
        limited : array_like of bool, shape (m,), optional
            Whether the command was limited; in every chunk or in none.

        Returns
        -------
        MetricsAccumulator
            ``self``, so ``MetricsAccumulator().add(...).result()`` works.

        Raises
        ------
        ValueError
            Mismatched lengths, non-monotone or non-finite input, a chunk starting before
            the previous one ended, ``command``/``limited`` given in some chunks only.
        """
        t = _check_time(t)
        m = t.size
        r = _as_1d('reference', reference, m)
        y = _as_1d('measured', measured, m)
        u = None if command is None else _as_1d('command', command, m)
        lim = None if limited is None else _as_1d('limited', limited, m, dtype=bool)
        if m == 0:
            return self
        if self._n > 0 and t[0] < self._t_last:
            raise ValueError(
                f't must be non-decreasing (monotone) across chunks: chunk starts at {t[0]!r} '
                f'before the previous chunk ended at {self._t_last!r}')
        for name, given, attr in (('command', u is not None, '_has_cmd'),
                                  ('limited', lim is not None, '_has_lim')):
            prev = getattr(self, attr)
            if prev is None:
                setattr(self, attr, given)
            elif prev != given:
                raise ValueError(f'{name} must be given in every chunk or in none')

        if self._n == 0:
            self._t0 = float(t[0])
        ae = np.abs(y - r)
        self._sum_abs += float(np.sum(ae))
        self._sum_sq += float(np.dot(ae, ae))
        mx = float(np.max(ae))
        self._max_abs = mx if self._n == 0 else max(self._max_abs, mx)
        settled = t >= self._t0 + self.settle_time
        self._sum_abs_settled += float(np.sum(ae[settled]))
        self._n_settled += int(np.count_nonzero(settled))
        if lim is not None:
            self._n_lim += int(np.count_nonzero(lim))
        if u is not None:
            self._add_command(t, u)
        self._n += m
        self._t_last = float(t[-1])
        return self

    def _add_command(self, t: np.ndarray, u: np.ndarray) -> None:
        if self._n > 0:
            self._tv += abs(float(u[0]) - self._u_last)
        self._tv += float(np.sum(np.abs(np.diff(u))))
        self._u_last = float(u[-1])
        if self._hf_state == 'running':
            self._filter(u)
        elif self._hf_state == 'pending':
            if self._fixed_rate is not None and self._n == 0:
                self._start_filter(self._fixed_rate, u[0])
                self._filter(u)
                return
            self._buf_t.extend(t.tolist())
            self._buf_u.extend(u.tolist())
            if len(self._buf_t) > RATE_ESTIMATE_INTERVALS:
                self._flush_buffer()

    def _start_filter(self, fs: float, u0: float) -> None:
        self._sos = highpass_sos(self.hf_cutoff_hz, fs)
        if self._sos is None:
            self._hf_state = 'undefined'
            return
        self._zi = _signal().sosfilt_zi(self._sos) * u0
        self._hf_state = 'running'

    def _filter(self, u: np.ndarray) -> None:
        h, self._zi = _signal().sosfilt(self._sos, u, zi=self._zi)
        self._hf_sum_sq += float(np.dot(h, h))

    def _flush_buffer(self) -> None:
        """Fix the sample rate from the buffered prefix and filter the buffer."""
        tb = np.asarray(self._buf_t, dtype=float)
        ub = np.asarray(self._buf_u, dtype=float)
        self._buf_t, self._buf_u = [], []
        fs = _rate_from_prefix(tb) if self._fixed_rate is None else self._fixed_rate
        self._start_filter(fs, ub[0])
        if self._hf_state == 'running':
            self._filter(ub)

    def result(self) -> TrackingMetricsResult:
        """Metrics of everything added so far.

        Returns
        -------
        TrackingMetricsResult
            :meth:`TrackingMetricsResult.empty` when nothing was added. The accumulator
            stays usable: more chunks may be added afterwards.
        """
        n = self._n
        if n == 0:
            return TrackingMetricsResult.empty()
        nan = float('nan')
        dur = self._t_last - self._t0
        if self._has_cmd:
            tv = self._tv / dur if dur > 0.0 else nan
            hf_sum = self._hf_sum_sq
            state = self._hf_state
            if state == 'pending':
                # rate from the (short) buffered prefix, filtered on a copy of the state
                tb = np.asarray(self._buf_t, dtype=float)
                ub = np.asarray(self._buf_u, dtype=float)
                fs = _rate_from_prefix(tb) if self._fixed_rate is None else self._fixed_rate
                sos = highpass_sos(self.hf_cutoff_hz, fs)
                if sos is None:
                    hf = nan
                else:
                    h, _ = _signal().sosfilt(sos, ub, zi=_signal().sosfilt_zi(sos) * ub[0])
                    hf = math.sqrt(float(np.dot(h, h)) / n)
            elif state == 'running':
                hf = math.sqrt(hf_sum / n)
            else:
                hf = nan
        else:
            tv = nan
            hf = nan
        return TrackingMetricsResult(
            duration_s=float(dur),
            samples=int(n),
            mean_abs_error=self._sum_abs / n,
            mean_abs_error_settled=(self._sum_abs_settled / self._n_settled
                                    if self._n_settled else nan),
            rms_error=math.sqrt(self._sum_sq / n),
            max_abs_error=float(self._max_abs),
            chattering_tv=float(tv),
            chattering_hf_rms=float(hf),
            saturation_fraction=(self._n_lim / n if self._has_lim else nan),
        )


def tracking_metrics(t, reference, measured, command=None, limited=None, *,
                     settle_time: float = 0.0, hf_cutoff_hz: float = 10.0,
                     sample_rate_hz: Optional[float] = None) -> TrackingMetricsResult:
    """Tracking-quality metrics of one run (batch).

    See the module docstring for the definitions (PAPER_NOTES section 4 reading of the
    paper's "average control error" and "chattering extent"):
    ``mean|e|``, ``mean|e|`` after ``t_0 + settle_time``, ``rms(e)``, ``max|e|`` with
    ``e = y - r``; ``TV(u)/T``; RMS of ``u`` above ``hf_cutoff_hz``; ``mean(limited)``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times [s], non-decreasing.
    reference : array_like, shape (n,)
        Reference force ``r`` [N] (the setpoint as the controller saw it, see
        :func:`hold_setpoint`).
    measured : array_like, shape (n,)
        Measured force ``y`` [N].
    command : array_like, shape (n,), optional
        Valve command ``u`` [V]; without it the chattering figures are NaN.
    limited : array_like of bool, shape (n,), optional
        True where the command was limited; without it ``saturation_fraction`` is NaN.
    settle_time : float, optional
        Settling window [s] excluded from ``mean_abs_error_settled``. Default 0.
    hf_cutoff_hz : float, optional
        High-pass corner for ``chattering_hf_rms`` [Hz]. Default 10.
    sample_rate_hz : float, optional
        Command sample rate for the high-pass [Hz]; default from the median interval.

    Returns
    -------
    TrackingMetricsResult
        The figures; ``TrackingMetricsResult.empty()`` for zero samples.

    Raises
    ------
    ValueError
        Mismatched lengths, non-monotone or non-finite time, non-finite data, bad
        settle time or cutoff; the message names the offending argument.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(0, 1, 1e-3)
    >>> m = tracking_metrics(t, np.full_like(t, 60.0), np.full_like(t, 58.0))
    >>> round(m.mean_abs_error, 9), round(m.rms_error, 9)
    (2.0, 2.0)
    """
    acc = MetricsAccumulator(settle_time=settle_time, hf_cutoff_hz=hf_cutoff_hz,
                             sample_rate_hz=sample_rate_hz)
    t = _check_time(t)
    if command is not None and sample_rate_hz is None and t.size > 1:
        # fix the rate from the same prefix the accumulator would use
        fs = _rate_from_prefix(t)
        acc._fixed_rate = fs if math.isfinite(fs) else None
        if acc._fixed_rate is None:
            acc._hf_state = 'undefined'
    return acc.add(t, reference, measured, command, limited).result()


# --------------------------------------------------------------------------------------
# sliding window
# --------------------------------------------------------------------------------------
class WindowedMetrics:
    """Metrics over a sliding time window (for the metrics node).

    Samples live in preallocated numpy ring buffers (grown by doubling when a window holds
    more samples than the capacity). :meth:`compute` evaluates :func:`tracking_metrics`
    over the samples with ``t >= t_latest - window_s``.

    Parameters
    ----------
    window_s : float
        Window length [s], > 0.
    settle_time : float, optional
        Passed to :func:`tracking_metrics` [s] (relative to the window's first sample).
    hf_cutoff_hz : float, optional
        High-pass corner for the chattering RMS [Hz]. Default 10.
    capacity : int, optional
        Initial ring-buffer size [samples]. Default 4096.

    Raises
    ------
    ValueError
        Non-positive window, bad capacity, cutoff or settle time.
    """

    def __init__(self, window_s: float, *, settle_time: float = 0.0,
                 hf_cutoff_hz: float = 10.0, capacity: int = 4096):
        w = float(window_s)
        if not math.isfinite(w) or w <= 0.0:
            raise ValueError(f'window_s must be finite and > 0 [s], got {window_s!r}')
        if int(capacity) < 2:
            raise ValueError(f'capacity must be >= 2 samples, got {capacity!r}')
        self.window_s = w
        self.settle_time = _check_settle(settle_time)
        self.hf_cutoff_hz = _check_cutoff(hf_cutoff_hz)
        cap = int(capacity)
        self._t = np.empty(cap)
        self._r = np.empty(cap)
        self._y = np.empty(cap)
        self._u = np.empty(cap)
        self._lim = np.zeros(cap, dtype=np.int8)   # -1 unknown, 0 false, 1 true
        self._start = 0
        self._count = 0

    def __len__(self) -> int:
        """Return the number of samples currently held (before window trimming at compute)."""
        return self._count

    @property
    def capacity(self) -> int:
        """Current ring-buffer size [samples]."""
        return self._t.size

    def clear(self) -> None:
        """Drop every sample."""
        self._start = 0
        self._count = 0

    def _grow(self) -> None:
        cap = self._t.size
        idx = (self._start + np.arange(self._count)) % cap
        for name in ('_t', '_r', '_y', '_u', '_lim'):
            old = getattr(self, name)
            new = np.empty(2 * cap, dtype=old.dtype)
            new[:self._count] = old[idx]
            setattr(self, name, new)
        self._start = 0

    def _trim(self, t_latest: float) -> None:
        """Drop samples older than ``t_latest - window_s``."""
        if self._count == 0:
            return
        cap = self._t.size
        idx = (self._start + np.arange(self._count)) % cap
        keep_from = int(np.searchsorted(self._t[idx], t_latest - self.window_s, side='left'))
        self._start = (self._start + keep_from) % cap
        self._count -= keep_from

    def add(self, t, r, y, u=None, limited=None) -> None:
        """Add one sample (scalars) or several (equal-length arrays).

        Parameters
        ----------
        t : float or array_like
            Sample time(s) [s], not before the latest sample held.
        r : float or array_like
            Reference force [N].
        y : float or array_like
            Measured force [N].
        u : float or array_like, optional
            Valve command [V]; NaN/None where unknown (chattering is NaN for a window
            with any unknown command).
        limited : bool or array_like, optional
            Whether the command was limited; None where unknown.

        Raises
        ------
        ValueError
            Mismatched lengths, non-finite or non-monotone time, time going backwards,
            non-finite force.
        """
        if (isinstance(t, (float, int)) and isinstance(r, (float, int))
                and isinstance(y, (float, int))):
            self._add_scalar(float(t), float(r), float(y), u, limited)
            return
        t = _check_time(t)
        m = t.size
        r = _as_1d('r', r, m)
        y = _as_1d('y', y, m)
        if u is None:
            u = np.full(m, np.nan)
        else:
            u = np.asarray(u, dtype=float).reshape(-1)
            if u.size != m:
                raise ValueError(f'u has {u.size} samples but t has {m}: lengths must match')
        if limited is None:
            lim = np.full(m, -1, dtype=np.int8)
        else:
            lim = np.asarray(limited, dtype=bool).reshape(-1).astype(np.int8)
            if lim.size != m:
                raise ValueError(f'limited has {lim.size} samples but t has {m}: '
                                 'lengths must match')
        if m == 0:
            return
        if self._count:
            last = self._t[(self._start + self._count - 1) % self._t.size]
            if t[0] < last:
                raise ValueError(f't must be non-decreasing (monotone): sample at {t[0]!r} '
                                 f'is before the latest sample at {last!r}')
        self._trim(float(t[-1]))
        # a chunk longer than the window: only its tail matters
        if m > 1:
            k = int(np.searchsorted(t, t[-1] - self.window_s, side='left'))
            t, r, y, u, lim = t[k:], r[k:], y[k:], u[k:], lim[k:]
            m = t.size
        while self._count + m > self._t.size:
            self._grow()
        cap = self._t.size
        idx = (self._start + self._count + np.arange(m)) % cap
        self._t[idx] = t
        self._r[idx] = r
        self._y[idx] = y
        self._u[idx] = u
        self._lim[idx] = lim
        self._count += m

    def _add_scalar(self, t: float, r: float, y: float, u, limited) -> None:
        """Fast path of :meth:`add` for one sample of Python scalars (same checks)."""
        for name, v in (('t', t), ('r', r), ('y', y)):
            if not math.isfinite(v):
                raise ValueError(f'{name} contains 1 non-finite value(s) (NaN or inf)')
        cap = self._t.size
        if self._count:
            last = float(self._t[(self._start + self._count - 1) % cap])
            if t < last:
                raise ValueError(f't must be non-decreasing (monotone): sample at {t!r} '
                                 f'is before the latest sample at {last!r}')
            # drop samples older than the window (usually 0 or 1 per sample)
            t_min = t - self.window_s
            while self._count and self._t[self._start] < t_min:
                self._start = (self._start + 1) % cap
                self._count -= 1
        if self._count + 1 > cap:
            self._grow()
            cap = self._t.size
        i = (self._start + self._count) % cap
        self._t[i] = t
        self._r[i] = r
        self._y[i] = y
        self._u[i] = float('nan') if u is None else float(u)
        self._lim[i] = -1 if limited is None else int(bool(limited))
        self._count += 1

    def arrays(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Return copies of the held samples in time order: ``t, r, y, u, limited_code``.

        ``limited_code`` is -1 (unknown), 0 or 1.
        """
        idx = (self._start + np.arange(self._count)) % self._t.size
        return (self._t[idx], self._r[idx], self._y[idx], self._u[idx], self._lim[idx])

    def compute(self) -> TrackingMetricsResult:
        """Metrics over the current window.

        Returns
        -------
        TrackingMetricsResult
            Over samples with ``t >= t_latest - window_s``; ``empty()`` with no samples.
        """
        if self._count == 0:
            return TrackingMetricsResult.empty()
        t, r, y, u, lim = self.arrays()
        cmd = u if np.all(np.isfinite(u)) else None
        limited = lim.astype(bool) if np.all(lim >= 0) else None
        return tracking_metrics(t, r, y, cmd, limited, settle_time=self.settle_time,
                                hf_cutoff_hz=self.hf_cutoff_hz)


# --------------------------------------------------------------------------------------
# alignment
# --------------------------------------------------------------------------------------
def align_by_time(t_a, a, t_b, b):
    """Hold signal ``a`` (zero-order) onto the time stamps of signal ``b``.

    For each ``t_b[i]`` the value of ``a`` is its latest sample with ``t_a[j] <= t_b[i]``
    (e.g. ``a`` = the setpoints' arc length, ``b`` = force). Samples of ``b`` before the first
    sample of ``a`` have no reference and are dropped. The setpoint force as the controller
    carries it between messages, with its derivatives, is :func:`hold_setpoint`.

    Parameters
    ----------
    t_a : array_like, shape (na,)
        Time stamps of ``a`` [s], non-decreasing (equal stamps: the later sample wins).
    a : array_like, shape (na,) or (na, k)
        Held signal (e.g. setpoint force [N], or several setpoint fields as columns).
    t_b : array_like, shape (nb,)
        Time stamps of ``b`` [s], non-decreasing.
    b : array_like, shape (nb,) or (nb, k2)
        Target-grid signal (e.g. measured force [N]).

    Returns
    -------
    t : numpy.ndarray, shape (m,)
        The kept stamps of ``b`` [s] (``t_b[i] >= t_a[0]``).
    a_on_b : numpy.ndarray, shape (m,) or (m, k)
        ``a`` held onto ``t``.
    b_kept : numpy.ndarray, shape (m,) or (m, k2)
        The kept samples of ``b``.

    Raises
    ------
    ValueError
        Mismatched lengths or non-monotone / non-finite time stamps.

    Examples
    --------
    >>> t, r, y = align_by_time([0.0, 1.0], [10.0, 20.0], [-0.5, 0.0, 0.5, 1.0], [1, 2, 3, 4])
    >>> t.tolist(), r.tolist(), y.tolist()
    ([0.0, 0.5, 1.0], [10.0, 10.0, 20.0], [2.0, 3.0, 4.0])
    """
    t_a = _check_time(t_a, 't_a')
    t_b = _check_time(t_b, 't_b')
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim == 0:
        a = a.reshape(1)
    if b.ndim == 0:
        b = b.reshape(1)
    if a.shape[0] != t_a.size:
        raise ValueError(f'a has {a.shape[0]} samples but t_a has {t_a.size}: lengths must match')
    if b.shape[0] != t_b.size:
        raise ValueError(f'b has {b.shape[0]} samples but t_b has {t_b.size}: lengths must match')
    if t_a.size == 0:
        return t_b[:0], a[:0].reshape((0,) + a.shape[1:]), b[:0]
    j = np.searchsorted(t_a, t_b, side='right') - 1
    keep = j >= 0
    return t_b[keep], a[j[keep]], b[keep]


def _per_setpoint(name: str, x, n: int, non_finite: str) -> np.ndarray:
    """One value per setpoint as a float array; with ``'raise'`` non-finite values refused."""
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(f'{name} must be one-dimensional, got shape {arr.shape}')
    if arr.shape[0] != n:
        raise ValueError(f'{name} has {arr.shape[0]} samples but t_setpoint has {n}: lengths '
                         'must match')
    if non_finite == 'raise' and not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise ValueError(f'{name} contains {bad} non-finite value(s) (NaN or inf); '
                         "non_finite='refuse' gives those setpoints no reference")
    return arr


def hold_setpoint(t_setpoint, force, rate, accel, t_b, b, *, hold_max=SETPOINT_HOLD_MAX,
                  non_finite='raise'):
    """Hold setpoints onto the stamps of ``b`` with their derivatives, as the controller does.

    For each ``t_b[i]`` the latest setpoint ``j`` with ``t_setpoint[j] <= t_b[i]`` (as
    :func:`align_by_time`) is carried forward by its age ``a = t_b[i] - t_setpoint[j]``, clipped
    to ``[0, hold_max]``, with its rate and acceleration (second-order hold):
    ``r = F_j + F'_j a + F''_j a^2 / 2``, sample by sample what
    :func:`flap_force_control.supervisor.held_setpoint` gives the controller between setpoint
    messages. ``hold_max = 0`` is exactly the zero-order hold of :func:`align_by_time`.

    Parameters
    ----------
    t_setpoint : array_like, shape (m,)
        Setpoint stamps [s], non-decreasing (equal stamps: the later setpoint wins).
    force : array_like, shape (m,)
        Setpoint force ``F`` [N]. A non-finite force passes through as the reference of the
        samples it is held onto (as in :func:`align_by_time`), for the caller to drop and count.
    rate : array_like, shape (m,)
        Its rate ``F'`` [N/s] (``ForceSetpoint.force_rate``).
    accel : array_like, shape (m,)
        Its acceleration ``F''`` [N/s^2] (``ForceSetpoint.force_accel``).
    t_b : array_like, shape (n,)
        Stamps the setpoints are held onto [s], non-decreasing (e.g. the force samples').
    b : array_like, shape (n,) or (n, k)
        Signal on ``t_b`` (e.g. measured force [N]), returned for the kept stamps.
    hold_max : float, optional
        Longest age a setpoint is carried forward [s], >= 0; default :data:`SETPOINT_HOLD_MAX`,
        the controller's ``setpoint_hold_max``. Older than that, the setpoint stays at its value
        at ``hold_max`` (as in the controller); 0: zero-order hold.
    non_finite : {'raise', 'refuse'}, optional
        A non-finite ``rate`` or ``accel``: ``'raise'`` (default) raises ValueError;
        ``'refuse'`` gives the samples held from that setpoint a NaN reference, as the controller
        refuses a setpoint with a non-finite field (fault ``non_finite_setpoint``, valve in its
        safe state: there is no reference to track). With ``hold_max = 0`` the derivatives are not
        used, and under ``'refuse'`` do not matter (the zero-order figures, exactly).

    Returns
    -------
    t : numpy.ndarray, shape (n_kept,)
        The kept stamps of ``b`` [s] (``t_b[i] >= t_setpoint[0]``).
    reference : numpy.ndarray, shape (n_kept,)
        The held setpoint at ``t`` [N].
    b_kept : numpy.ndarray, shape (n_kept,) or (n_kept, k)
        The kept samples of ``b``.

    Raises
    ------
    ValueError
        Mismatched lengths, non-monotone or non-finite stamps, a non-finite rate or acceleration
        (``non_finite='raise'``), a negative or non-finite ``hold_max``, an unknown ``non_finite``.

    Examples
    --------
    A 100 N/s ramp published every 5 ms, held onto 1 ms stamps:

    >>> t, r, _ = hold_setpoint([0.0, 0.005], [10.0, 10.5], [100.0, 100.0], [0.0, 0.0],
    ...                         [0.0, 0.002, 0.004, 0.005, 0.007], [0, 1, 2, 3, 4])
    >>> np.round(r, 6).tolist()
    [10.0, 10.2, 10.4, 10.5, 10.7]
    >>> hold_setpoint([0.0, 0.005], [10.0, 10.5], [100.0, 100.0], [0.0, 0.0],
    ...               [0.0, 0.002, 0.004, 0.005, 0.007], [0, 1, 2, 3, 4], hold_max=0.0)[1].tolist()
    [10.0, 10.0, 10.0, 10.5, 10.5]
    """
    if non_finite not in NON_FINITE_CHOICES:
        raise ValueError(f"non_finite must be 'raise' or 'refuse', got {non_finite!r}")
    try:
        hm = float(hold_max)
    except (TypeError, ValueError):
        raise ValueError(f'hold_max must be a number [s], got {hold_max!r}') from None
    if not math.isfinite(hm) or hm < 0.0:
        raise ValueError(f'hold_max must be finite and >= 0 [s], got {hold_max!r}')
    t_a = _check_time(t_setpoint, 't_setpoint')
    f = _per_setpoint('force', force, t_a.size, 'refuse')   # a NaN force passes through
    df = _per_setpoint('rate', rate, t_a.size, non_finite)
    ddf = _per_setpoint('accel', accel, t_a.size, non_finite)
    bad = ~(np.isfinite(df) & np.isfinite(ddf))
    if bad.any():   # non_finite == 'refuse'
        f, df, ddf = f.copy(), df.copy(), ddf.copy()
        if hm > 0.0:
            f[bad] = np.nan
        df[bad] = ddf[bad] = 0.0
    # the held setpoint's stamp rides along as a column: the age of each sample
    t, held, b_kept = align_by_time(t_a, np.column_stack((f, df, ddf, t_a)), t_b, b)
    age = np.clip(t - held[:, 3], 0.0, hm)
    # the same operations, in the same order, as supervisor.held_setpoint (equal to the bit)
    r = held[:, 0] + held[:, 1] * age + 0.5 * held[:, 2] * age * age
    return t, r, b_kept


# --------------------------------------------------------------------------------------
# process error (against the unshaped process target along a path)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ProcessErrorResult:
    """Force against the unshaped process target.

    Attributes
    ----------
    rms : float
        Root-mean-square process error [N].
    max : float
        Largest absolute process error [N].
    mean_abs : float
        Mean absolute process error [N].
    samples : int
        Number of samples [-] (0: every figure NaN).
    """

    rms: float
    max: float
    mean_abs: float
    samples: int

    def to_dict(self) -> dict:
        """Plain ``dict`` (NaN for no samples), e.g. ``summary.json``'s ``process_error``."""
        return asdict(self)


def process_error(target, measured) -> ProcessErrorResult:
    """Process-error figures of samples ``y_k`` against process targets ``P_k``.

    Parameters
    ----------
    target : array_like, shape (n,)
        Unshaped process target at each sample [N].
    measured : array_like, shape (n,)
        Measured force [N].

    Returns
    -------
    ProcessErrorResult

    Raises
    ------
    ValueError
        Mismatched lengths or non-finite values.
    """
    y = _as_1d('measured', measured)
    p = _as_1d('target', target, y.size)
    if y.size == 0:
        nan = float('nan')
        return ProcessErrorResult(nan, nan, nan, 0)
    e = y - p
    return ProcessErrorResult(float(np.sqrt(np.mean(e * e))), float(np.max(np.abs(e))),
                              float(np.mean(np.abs(e))), int(y.size))


def process_error_from_arc_length(t_setpoint, arc_length_mm, t_force, force,
                                  target_of_s) -> ProcessErrorResult:
    """Process error of a recorded run from the setpoints' arc length.

    The arc length of the latest setpoint before each force sample (:func:`align_by_time`)
    gives the process target there, ``target_of_s(s)``.

    Parameters
    ----------
    t_setpoint : array_like, shape (m,)
        Setpoint stamps [s], non-decreasing.
    arc_length_mm : array_like, shape (m,)
        Their arc length along the path [mm].
    t_force : array_like, shape (n,)
        Force stamps [s], non-decreasing.
    force : array_like, shape (n,)
        Measured force [N].
    target_of_s : callable
        Unshaped process target at arc lengths [m] -> [N] (vectorised), e.g.
        :meth:`flap_force_control.setpoint.PathSetpoint.target_force`.

    Returns
    -------
    ProcessErrorResult
        Over the force samples from the first setpoint on.
    """
    _, s_mm, y = align_by_time(t_setpoint, arc_length_mm, t_force, force)
    return process_error(np.asarray(target_of_s(np.asarray(s_mm) * 1e-3), dtype=float), y)
