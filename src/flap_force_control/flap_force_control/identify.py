"""Plant identification from a recorded bag: fit the pneumatics of one cell (ROS-free).

The commissioning loop of a cell: record a run with the ``setpoint_generator`` in
``excitation`` mode, fit the plant model to it here, check the fit on a second bag, then tune
the gains on the fitted plant. The ``identify_plant`` command (:mod:`.tools.identify_plant`)
is a thin wrapper around this module.

Method (output error, one replay per evaluation):

1. :func:`load_bag` reads ``valve_command`` and ``force`` (needed), ``chamber_pressure`` and
   ``cylinder_state`` (used when present) with :func:`flap_force_control.bagio.open_reader`;
   where the bag holds ``valve_applied`` (what plant_sim and the daq_bridge applied to the
   valve, stamped when it began to act) that is the input instead of ``valve_command``: it
   carries the valve side's true timing, without the transport and scheduling jitter between the
   controller's stamp and the moment the valve side took the command. With it,
   :func:`prepare` replays exactly: each period is one interval of the valve side
   (plant_sim's tick, the bridge's exchange), as irregular as it ran, holding the voltage
   applied at its start, and the model is compared with the force read at its end. Without
   it, the command goes on a uniform grid of the control period (zero-order hold at a timing
   ``lead`` chosen from the data). A ``safe_state`` command or a gap longer than the valve
   watchdog's ``command_timeout`` is the valve's safe state ``u_min``.
2. :func:`simulate` replays that command through
   :meth:`flap_force_sim.plant.PneumaticPlant.run_intervals` (exact) or ``run_profile``
   (grid) (numba backend, one compiled call per window, ``dt_sim`` 0.5 ms) in windows of
   :data:`WINDOW` s, each started from the recorded state (static equilibrium at the measured
   force; the measured chamber pressure, slide position and speed where the bag has them, the
   position only where its resolution resolves the contact force to :data:`POSITION_FORCE_STEP`;
   the spool at its first-order lag behind the commands held before; the LuGre bristles carrying
   the friction that closes the slide's force balance, inertia and viscous part included),
   where the force is quietest near each multiple of the window (:func:`window_starts`: a
   restart mid-transient misjudges the friction state, and the error holds until the next
   window). A free run over the whole bag drifts, windows bound what an error in the
   recorded state or timing can accumulate (on the grid, before the exact replay, the true
   plant replayed live bags at about 1 N in a free run, 0.2-0.6 N in 0.5 s windows; exactly,
   0.12 N, the sensor noise being 0.1 N). Samples inside
   a gap of the force or command stream longer than :data:`GAP` periods (the loop or the
   valve side stalled: the recorded clock no longer tells what the plant integrated) and
   :data:`GAP_SETTLE` s after it are left out, and a window starts after each gap. On the
   grid the command's timing against the force samples (``lead``, :func:`prepare`) is chosen
   from the data (:func:`best_lead`).
3. :func:`identify` fits, with :func:`scipy.optimize.least_squares` (trust region reflective,
   bounds from physics, forward-difference Jacobian), the parameters of :data:`FIT_PARAMS` the
   bag can tell: positive ones in log coordinates (``theta = ln p``), the others scaled by a
   typical size (``theta = p / scale``). Residuals, all in newtons: force ``F_model + bias -
   F_meas``; with ``chamber_pressure`` the piston-force equivalent ``S_q (P_model - P_meas)``.
   With ``cylinder_state`` the contact law (``contact.E_bundle``, ``surface_position``) is
   first fitted to the static map ``x = x_s + ((F - bias)/C_z)^(2/3)`` of the recorded
   position (:func:`_fit_contact`); the replay then refines ``E_bundle`` (the wheel's
   mass-on-contact mode, near 40 Hz, shows in the force) and ``surface_position`` is fitted
   to the map again with the fitted bias. A weak prior
   ``lambda (theta - theta_0)`` (moving a parameter by a factor e costs as much as a 2 mN
   RMS change of every sample) keeps what the data cannot tell at its starting value. The
   fit starts twice, from the start model and with 3x its leakage (leakage and dead band
   trade off into a local minimum from some starts), and keeps the better optimum.
   The loss is soft-L1 (:data:`ROBUST_SCALE`): a stall the gap detection misses does not
   dominate the fit.
4. Uncertainty: ``cov = kappa s^2 (J^T J + Lambda)^-1`` in theta coordinates at the optimum,
   ``s^2`` the residual variance and ``kappa`` the residuals' integrated autocorrelation time
   in samples (output-error residuals are not white; without it the covariance would claim
   far too much); correlations from ``cov``. Verdict per parameter (:func:`verdict`):
   ``pinned``, ``poorly determined`` or ``not identifiable``, with the excitation that would
   help.

Bags the fit cannot use are refused with :class:`IdentificationError`, whose message says
what to record: missing topics, too short (< :data:`MIN_DURATION`), or without excitation
(the command or the force hardly moves).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence

import numpy as np

from flap_force_sim.contact import ContactModel
from flap_force_sim.params import PlantParams
from flap_force_sim.plant import PneumaticPlant, valve_area_command

__all__ = ['IdentificationError', 'Recording', 'Prepared', 'FitParam', 'FIT_PARAMS',
           'FitResult', 'load_bag', 'prepare', 'check_recording', 'simulate', 'rms_error',
           'identify', 'verdict', 'best_lead', 'window_starts', 'APPLIED_LEADS',
           'record_closed_loop', 'write_bag', 'unit_of', 'MIN_DURATION', 'RECORD_HINT']

#: Shortest usable recording [s].
MIN_DURATION = 8.0
#: What to record, quoted by every refusal.
RECORD_HINT = ('record 30 s with the setpoint_generator in excitation mode (mode excitation, '
               'excitation.duration 30) and the recorder, topics force and valve_command (plus '
               'chamber_pressure and cylinder_state where the cell has them)')
#: Smallest standard deviation of the valve command that counts as excitation [V].
MIN_COMMAND_STD = 0.02
#: Smallest force span (5th to 95th percentile) that counts as excitation [N].
MIN_FORCE_SPAN = 5.0
#: Integration sub-step of the replay [s] (numba ``run_profile``: > 1000x real time).
DT_SIM = 5e-4
#: Force above which a sample counts as in contact [N].
CONTACT_FORCE = 2.0
#: Prior strength: a change of one theta unit costs this RMS force change on every sample [N].
PRIOR_RMS = 2e-3
#: Replay window of the fit and of the reported errors [s] (:func:`simulate`).
WINDOW = 0.5
#: Replay window of the fit's first stage [s] (short: robust against a poor start model).
FIRST_WINDOW = 0.5
#: A gap between force samples or commands longer than this many control periods breaks the
#: replay (:func:`prepare`) [-].
GAP = 5.0
#: Shortest replay window [control periods].
MIN_WINDOW = 10
#: Samples this long after a gap are not used [s] (the replay restarts there).
GAP_SETTLE = 0.02
#: Zero-order-hold timings tried [control periods] (:func:`prepare`'s ``lead``).
LEADS = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0)
#: The timings tried when the input is ``valve_applied``: its stamps are the valve side's own, so
#: only the half period between a stamp and the interval's midpoint is left open (a longer,
#: unphysical delay would be traded against the valve lag: on a live validation bag the fit
#: chose 1.0 from the full list, where the true model replayed best at 0.0-0.5).
APPLIED_LEADS = (0.0, 0.25, 0.5)
#: Residual size beyond which the fit's soft-L1 loss grows linearly [N] (a stall of the
#: recorded loop that the gap detection misses does not dominate the fit).
ROBUST_SCALE = 1.0
#: Factor on the start model's leakage of the fit's second start [-].
LEAK_RESTART = 3.0
#: Forward-difference step in theta coordinates [-].
JAC_STEP = 1e-3


class IdentificationError(ValueError):
    """A bag or option the identification cannot use; ``str(err)`` is one line with the fix."""


# ------------------------------------------------------------------------------------ data
@dataclass
class Recording:
    """Topics of one bag, times in seconds from the first force sample.

    Attributes
    ----------
    path : str
    force_t, force : ndarray
        Force samples (``force.wrench.force.z``) [s], [N].
    command_t, command, safe : ndarray
        Valve commands: stamp [s], voltage [V], ``safe_state`` flag.
    pressure_t, pressure : ndarray or None
        Chamber pressure, absolute [s], [Pa] (None without ``chamber_pressure``).
    position_t, position, velocity : ndarray or None
        Slide position and velocity from ``cylinder_state`` [s], [m], [m/s].
    command_source : str
        Topic the commands come from: ``'valve_applied'`` (the valve side's record of what it
        applied and when) or ``'valve_command'`` (the controller's commands).
    """

    path: str
    force_t: np.ndarray
    force: np.ndarray
    command_t: np.ndarray
    command: np.ndarray
    safe: np.ndarray
    pressure_t: Optional[np.ndarray] = None
    pressure: Optional[np.ndarray] = None
    position_t: Optional[np.ndarray] = None
    position: Optional[np.ndarray] = None
    velocity: Optional[np.ndarray] = None
    command_source: str = 'valve_command'

    @property
    def has_pressure(self) -> bool:
        """True when the bag holds chamber-pressure samples."""
        return self.pressure is not None and self.pressure.size > 1

    @property
    def has_position(self) -> bool:
        """True when the bag holds slide-position samples."""
        return self.position is not None and self.position.size > 1


def _stamp(msg) -> int:
    """Header stamp in integer nanoseconds (a float of epoch seconds keeps only ~0.2 us)."""
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def load_bag(path, namespace: str = '', use_applied: bool = True) -> Recording:
    """Read the topics the identification uses from one bag.

    Parameters
    ----------
    path : path-like
        Bag directory or ``.mcap``/``.db3`` file.
    namespace : str
        Namespace of the contract topics.
    use_applied : bool
        Take the commands from ``valve_applied`` where the bag has it (default); False: always
        from ``valve_command``.

    Returns
    -------
    Recording

    Raises
    ------
    IdentificationError
        Not a readable bag, or ``force`` / ``valve_command`` missing or empty (the message
        lists the bag's topics and what to record).
    """
    from .bagio import BagError, find_topic, open_reader

    path = Path(path)
    try:
        reader = open_reader(path)
    except BagError as err:
        raise IdentificationError(' '.join(str(err).split())) from None
    try:
        names = {k: find_topic(reader, k, namespace)
                 for k in ('force', 'valve_command', 'valve_applied', 'chamber_pressure',
                           'cylinder_state')}
        missing = [k for k in ('force', 'valve_command') if names[k] is None]
        if missing:
            have = ', '.join(sorted(reader.topics)) or '(none)'
            raise IdentificationError(
                f'{path}: bag lacks the needed topic(s) {", ".join(missing)} (has: {have}); '
                f'{RECORD_HINT}')
        data: Dict[str, list] = {k: [] for k in names}
        conns = [c for c in reader.connections if c.topic in set(names.values())]
        by_topic = {v: k for k, v in names.items() if v}
        try:
            for conn, _, raw in reader.messages(connections=conns):
                k = by_topic[conn.topic]
                msg = reader.deserialize(raw, conn.msgtype)
                t = _stamp(msg)
                if k == 'force':
                    data[k].append((t, float(msg.wrench.force.z)))
                elif k in ('valve_command', 'valve_applied'):
                    data[k].append((t, float(msg.voltage), bool(msg.safe_state)))
                elif k == 'chamber_pressure':
                    data[k].append((t, float(msg.fluid_pressure)))
                elif len(msg.position):
                    v = float(msg.velocity[0]) if len(msg.velocity) else math.nan
                    data[k].append((t, float(msg.position[0]), v))
        except IdentificationError:
            raise
        except Exception as err:  # undecodable or cut bag: one line
            reason = ' '.join(str(err).split())[:200] or type(err).__name__
            raise IdentificationError(f'{path}: cannot read bag: {reason}') from None
    finally:
        reader.close()
    for k in ('force', 'valve_command'):
        if len(data[k]) < 2:
            raise IdentificationError(f'{path}: topic {names[k]} has {len(data[k])} message(s); '
                                      f'{RECORD_HINT}')

    t0 = min(x[0] for x in data['force'])

    def arr(k):
        # times in seconds from the first force sample, taken from the integer stamps
        rows = sorted(data[k])
        if not rows:
            return None
        a = np.array([r[1:] for r in rows], dtype=float).reshape(len(rows), -1)
        t = np.array([r[0] - t0 for r in rows], dtype=np.int64) * 1e-9
        return np.column_stack([t, a])

    source = ('valve_applied' if use_applied and len(data['valve_applied']) >= 2
              else 'valve_command')
    f, c, p, s = arr('force'), arr(source), arr('chamber_pressure'), arr('cylinder_state')
    rec = Recording(str(path), f[:, 0], f[:, 1], c[:, 0], c[:, 1], c[:, 2] > 0.5,
                    command_source=source)
    if p is not None and len(p) > 1:
        rec.pressure_t, rec.pressure = p[:, 0], p[:, 1]
    if s is not None and len(s) > 1:
        rec.position_t, rec.position, rec.velocity = s[:, 0], s[:, 1], s[:, 2]
    return rec


@dataclass
class Prepared:
    """A recording on the replay's grid.

    Attributes
    ----------
    rec : Recording
    t0 : float
        Grid start in recording time [s].
    dt : float
        Control period of the grid [s].
    u : ndarray, shape (K,)
        Valve voltage held over each period [V].
    ts : ndarray, shape (m,)
        Model sample instants from the grid start [s] (``k / sensor_rate``).
    force : ndarray, shape (m,)
        Measured force at ``ts`` (linear interpolation) [N].
    pressure : ndarray or None
        Measured chamber pressure at ``ts`` [Pa].
    position : ndarray or None
        Measured slide position at ``ts`` [m].
    contact : ndarray of bool or None
        Samples where the position residual applies (measured force > ``CONTACT_FORCE``).
    f0, p0, x0, v0 : float
        Measured force [N], pressure [Pa], position [m], velocity [m/s] at the grid start
        (NaN where not recorded).
    lead : float
        Zero-order-hold timing used [control periods] (:func:`prepare`).
    options : dict
        The other keyword arguments :func:`prepare` was called with.
    velocity : ndarray or None
        Measured slide velocity at ``ts`` [m/s].
    breaks : ndarray of int
        Grid periods where a timing gap ends (a replay window starts there).
    valid : ndarray of bool
        Samples the residuals and errors use: not within a timing gap of force or command
        (longer than :data:`GAP` control periods: the valve side or the loop stalled, the
        recorded clock no longer tells what the plant integrated) nor :data:`GAP_SETTLE` s
        after one.
    h : ndarray or None
        Exact replay (:func:`prepare` with ``exact``): the length of each period [s], the
        valve side's own intervals from its ``valve_applied`` stamps, with one model sample
        at each period's end (``ts = cumsum(h)``, ``force`` the sample stamped there). None:
        the uniform grid of ``dt``.
    memo : dict
        What is worked out once per recording: :func:`window_starts` per window length and
        :attr:`position_step`.
    """

    rec: Recording
    t0: float
    dt: float
    u: np.ndarray
    ts: np.ndarray
    force: np.ndarray
    pressure: Optional[np.ndarray]
    position: Optional[np.ndarray]
    contact: Optional[np.ndarray]
    f0: float
    p0: float
    x0: float
    v0: float
    lead: float = 0.5
    options: dict = field(default_factory=dict)
    velocity: Optional[np.ndarray] = None
    breaks: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    valid: Optional[np.ndarray] = None
    h: Optional[np.ndarray] = None
    memo: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        if self.valid is None:
            self.valid = np.ones(self.ts.size, dtype=bool)

    @property
    def exact(self) -> bool:
        """True when the periods are the valve side's own intervals (``h``), not a grid."""
        return self.h is not None

    @property
    def position_step(self) -> float:
        """Resolution of the recorded slide position [m] (0 without one, or a continuous one).

        The 5th percentile of the nonzero steps between samples: a DAQ's quantisation step
        (12 um through the bridge's 16-bit input), about 0 for plant_sim's floats.
        """
        if 'position_step' not in self.memo:
            x = self.rec.position
            steps = np.abs(np.diff(x)) if x is not None and x.size > 1 else np.zeros(0)
            steps = steps[steps > 0]
            self.memo['position_step'] = (float(np.percentile(steps, 5.0))
                                                  if steps.size else 0.0)
        return self.memo['position_step']

    def period_start(self, k: int) -> float:
        """Start of period ``k`` from the grid start [s]."""
        if self.h is None:
            return k * self.dt
        return float(self.ts[k - 1]) if k > 0 else 0.0

    @property
    def duration(self) -> float:
        """Length of the replay [s]."""
        return self.u.size * self.dt


def prepare(rec: Recording, sensor_rate: float = 1000.0, start: float | None = None,
            end: float | None = None, command_timeout: float = 0.1,
            u_safe: float = 0.0, lead: float = 0.5, exact: bool | None = None) -> Prepared:
    """Put a recording on the replay grid.

    Two ways. The uniform grid (``exact`` false): periods of the median command interval, the
    command held by a zero-order hold at ``lead``, the force interpolated to the model's
    sensor instants. The exact replay (``exact``, the default where the input is
    ``valve_applied``): the valve side read the force and then held one voltage until its
    next tick or exchange, and both stamps say when; so the periods are the intervals
    between those stamps (the union of the force and ``valve_applied`` stamps, as irregular
    as the valve side ran), each holding the voltage applied at its start, and the model is
    compared with the force sample stamped at each period's end. No grid rounds the valve
    side's jitter into the replay; ``lead`` and ``sensor_rate`` are not used.

    Parameters
    ----------
    rec : Recording
    sensor_rate : float
        The model's sample rate [Hz] (the grid's period is the median command interval).
    start, end : float, optional
        Span to use [s from the first force sample] (default: where both topics overlap).
    command_timeout : float
        Valve watchdog of the valve side [s]: a longer gap between commands is the safe state.
    u_safe : float
        Voltage of the valve's safe state [V].
    lead : float
        Timing of the zero-order hold, in control periods [-]: the period that begins at
        ``g`` holds the latest command stamped before ``g + lead dt`` (0.5: the command
        nearest the period's middle; about 1 for a valve side that applies a command at its
        next tick; :func:`identify` picks it from the data).
    exact : bool, optional
        The exact replay; default: where ``rec.command_source`` is ``valve_applied``.

    Returns
    -------
    Prepared

    Raises
    ------
    IdentificationError
        The span is empty or shorter than :data:`MIN_DURATION`.
    """
    ct, cu = rec.command_t, np.where(rec.safe, u_safe, rec.command)
    dt = round(float(np.median(np.diff(ct))), 7)   # 1 ms, not 0.99999999999989 ms
    if not (dt > 0 and math.isfinite(dt)):
        raise IdentificationError(f'{rec.path}: valve_command stamps do not advance')
    if exact is None:
        exact = rec.command_source == 'valve_applied'
    opts = dict(sensor_rate=sensor_rate, start=start, end=end, command_timeout=command_timeout,
                u_safe=u_safe, exact=bool(exact))
    if exact:
        return _prepare_exact(rec, dt, ct, cu, opts)
    a, b = _span(rec, ct, dt, start, end)
    K = int(math.floor((b - a) / dt + 1e-9))
    if K * dt < MIN_DURATION:
        raise IdentificationError(
            f'{rec.path}: too short: {max(K * dt, 0.0):.1f} s of force and valve_command '
            f'together, at least {MIN_DURATION:g} s needed; {RECORD_HINT}')
    grid = a + np.arange(K) * dt
    idx = np.searchsorted(ct, grid + lead * dt, side='right') - 1
    u = cu[np.maximum(idx, 0)]
    age = grid + lead * dt - ct[np.maximum(idx, 0)]
    u = np.where((idx < 0) | (age > command_timeout), u_safe, u)
    m = int(math.floor(K * dt * sensor_rate + 1e-6))
    ts = np.arange(1, m + 1) / sensor_rate
    ts = ts[ts <= K * dt + 1e-9]
    force = np.interp(a + ts, rec.force_t, rec.force)
    n0 = max(1, int(np.searchsorted(rec.force_t, a + 0.005)))
    f0 = float(np.median(rec.force[max(0, n0 - 5):n0 + 1]))
    pressure, position, contact, p0, x0, v0, velocity = _sensors_at(rec, a, ts, force)
    # timing gaps: periods the recorded clock cannot be replayed through
    valid, breaks = _gaps(rec, ct, dt, a, ts, K * dt, K, lambda g1: int(math.ceil(g1 / dt)))
    return Prepared(rec, a, dt, u, ts, force, pressure, position, contact, f0, p0, x0, v0,
                    lead, opts, velocity, breaks, valid)


def _span(rec: Recording, ct: np.ndarray, dt: float, start, end):
    """Where force and command overlap, within ``[start, end]`` [s of the recording]."""
    ft = rec.force_t
    a = max(ct[0], ft[0]) if start is None else max(start, ct[0], ft[0])
    b = min(ct[-1] + dt, ft[-1]) if end is None else min(end, ct[-1] + dt, ft[-1])
    return a, b


def _sensors_at(rec: Recording, a: float, ts: np.ndarray, force: np.ndarray):
    """Interpolate the other recorded sensors to ``a + ts`` and read them at ``a``.

    Returns ``(pressure, position, contact, p0, x0, v0, velocity)``: arrays (None where not
    recorded), the contact mask (force > :data:`CONTACT_FORCE`, with a position) and the values
    at the start (NaN where not recorded).
    """
    pressure = position = contact = velocity = None
    p0 = x0 = v0 = math.nan
    if rec.has_pressure:
        pressure = np.interp(a + ts, rec.pressure_t, rec.pressure)
        p0 = float(np.interp(a, rec.pressure_t, rec.pressure))
    if rec.has_position:
        vel = np.nan_to_num(rec.velocity)
        position = np.interp(a + ts, rec.position_t, rec.position)
        x0 = float(np.interp(a, rec.position_t, rec.position))
        v0 = float(np.interp(a, rec.position_t, vel))
        velocity = np.interp(a + ts, rec.position_t, vel)
        contact = force > CONTACT_FORCE
    return pressure, position, contact, p0, x0, v0, velocity


def _gaps(rec: Recording, ct: np.ndarray, dt: float, a: float, ts: np.ndarray, span: float,
          K: int, period_of: Callable[[float], int]):
    """Find the samples and window breaks around the timing gaps of force and command.

    A gap longer than :data:`GAP` periods within the first ``span`` s invalidates the samples in
    it and :data:`GAP_SETTLE` s after it; a window starts at the period ``period_of(g1)`` (of
    ``K``) where it ends (``g1`` [s from ``a``]). Returns ``(valid, breaks)``.
    """
    valid = np.ones(ts.size, dtype=bool)
    breaks = []
    for st in (rec.force_t, ct):
        g = np.diff(st)
        for i in np.flatnonzero(g > GAP * dt):
            g0, g1 = st[i] - a, st[i + 1] - a
            if g1 <= 0 or g0 >= span:
                continue
            valid &= ~((ts > g0) & (ts <= g1 + GAP_SETTLE))
            k = period_of(g1)
            if 0 < k < K:
                breaks.append(k)
    return valid, np.array(sorted(set(breaks)), dtype=int)


def _prepare_exact(rec: Recording, dt: float, ct: np.ndarray, cu: np.ndarray,
                   opts: dict) -> Prepared:
    """Cut the recording at the valve side's own stamps (the exact replay of :func:`prepare`)."""
    command_timeout, u_safe = opts['command_timeout'], opts['u_safe']
    ft = rec.force_t
    a, b = _span(rec, ct, dt, opts['start'], opts['end'])
    # period boundaries: every force and applied stamp in [a, b] (the two coincide where
    # nothing was dropped: the valve side stamps what it applied with the sample it read)
    tol = 1e-6
    B = np.concatenate([ft, ct])
    B = np.sort(B[(B >= a - tol) & (B <= b + tol)])
    if B.size:
        B = B[np.concatenate([[True], np.diff(B) > tol])]
    if B.size < 2 or B[-1] - B[0] < MIN_DURATION:
        span = float(B[-1] - B[0]) if B.size >= 2 else 0.0
        raise IdentificationError(
            f'{rec.path}: too short: {max(span, 0.0):.1f} s of force and valve_command '
            f'together, at least {MIN_DURATION:g} s needed; {RECORD_HINT}')
    a = float(B[0])
    h = np.diff(B)
    K = h.size
    idx = np.searchsorted(ct, B[:-1] + tol, side='right') - 1
    u = cu[np.maximum(idx, 0)]
    age = B[:-1] - ct[np.maximum(idx, 0)]
    u = np.where((idx < 0) | (age > command_timeout), u_safe, u)
    ts = B[1:] - a
    # the force sample stamped at each period's end (boundaries without one: dropped by the
    # recorder, interpolated for the window starts and left out of the residuals)
    j = np.clip(np.searchsorted(ft, B[1:] - tol), 0, ft.size - 1)
    have = np.abs(ft[j] - B[1:]) <= tol
    force = np.where(have, rec.force[j], np.interp(B[1:], ft, rec.force))
    f0 = float(rec.force[min(int(np.searchsorted(ft, a - tol)), ft.size - 1)])
    pressure, position, contact, p0, x0, v0, velocity = _sensors_at(rec, a, ts, force)
    # the period that starts at a gap's end g1
    valid, breaks = _gaps(rec, ct, dt, a, ts, float(ts[-1]), K,
                          lambda g1: int(np.searchsorted(ts, g1 - tol)) + 1)
    return Prepared(rec, a, dt, u, ts, force, pressure, position, contact, f0, p0, x0, v0,
                    0.0, opts, velocity, breaks, valid & have, h)


def check_recording(d: Prepared) -> None:
    """Refuse a recording without excitation.

    Raises
    ------
    IdentificationError
        The valve command or the force hardly changes, or the wheel is never in contact.
    """
    p = d.rec.path
    su = float(np.std(d.u))
    lo, hi = np.percentile(d.force, [5.0, 95.0])
    if su < MIN_COMMAND_STD:
        raise IdentificationError(
            f'{p}: no excitation: the valve command hardly changes (std {su:.3g} V, at least '
            f'{MIN_COMMAND_STD:g} V needed); {RECORD_HINT}')
    if hi < CONTACT_FORCE:
        raise IdentificationError(
            f'{p}: the wheel is not in contact (95th percentile of the force {hi:.3g} N); '
            f'{RECORD_HINT}')
    if hi - lo < MIN_FORCE_SPAN:
        raise IdentificationError(
            f'{p}: no excitation: the force spans only {hi - lo:.3g} N (5th to 95th '
            f'percentile; at least {MIN_FORCE_SPAN:g} N needed); {RECORD_HINT}')


# ------------------------------------------------------------------------------ parameters
@dataclass(frozen=True)
class FitParam:
    """One parameter the fit may move.

    Attributes
    ----------
    name : str
        ``PlantParams`` field, ``contact.E_bundle``, or ``friction_static`` (fitted as its
        excess over ``friction_coulomb``).
    unit : str
    log : bool
        Fit ``ln p`` (positive parameters) instead of ``p / scale``.
    lo, hi : float
        Physical bounds [unit].
    scale : float
        Typical size of a linear parameter [unit].
    needs : str
        ``''``, ``'pressure'`` or ``'position'``: only fitted when the bag has that topic.
    pinned_at, poor_at : float
        Uncertainty thresholds of the verdict: relative for log parameters, absolute [unit]
        for linear ones.
    helps : str
        What excitation would pin it down.
    default : bool
        Fitted unless ``names`` says otherwise (the others on request only).
    """

    name: str
    unit: str
    log: bool
    lo: float
    hi: float
    scale: float = 1.0
    needs: str = ''
    pinned_at: float = 0.1
    poor_at: float = 0.5
    helps: str = ''
    default: bool = True


#: Candidate parameters, in the order of the report.
FIT_PARAMS = (
    FitParam('valve_area_max', 'm^2', True, 1e-8, 1e-4,
             helps='fast, large force changes that open the valve wide (raise excitation.amplitude '
                   'or excitation.f_hi)'),
    FitParam('valve_tau', 's', True, 2e-4, 0.05,
             helps='content near and above 5 Hz (raise excitation.f_hi)'),
    FitParam('u_deadband_low', 'V', False, 3.0, 5.0, scale=0.1, pinned_at=0.02, poor_at=0.1,
             helps='falling force steps and long holds at several levels (prbs, lower '
                   'excitation.f_lo)'),
    FitParam('u_deadband_high', 'V', False, 5.0, 7.0, scale=0.1, pinned_at=0.02, poor_at=0.1,
             helps='rising force steps and long holds at several levels (prbs, lower '
                   'excitation.f_lo)'),
    FitParam('dead_volume', 'm^3', True, 1e-7, 1e-3, default=False,
             helps='slide travel: in contact the chamber volume hardly changes, so a bag tells '
                   'only valve area / volume and leakage / volume; give the measured dead and '
                   'tube volume in --base, or record an approach from a gap'),
    FitParam('leak_coefficient', 'kg/(s Pa)', True, 1e-14, 1e-8,
             helps='long holds at high force (lower excitation.f_lo, longer duration)'),
    FitParam('friction_coulomb', 'N', True, 0.01, 200.0,
             helps='force reversals at low slide speed, and chamber_pressure recorded (friction '
                   'is the gap between piston force and contact force)'),
    FitParam('friction_static', 'N', True, 1e-3, 200.0,
             helps='many reversals from rest (prbs with short holds) and chamber_pressure '
                   'recorded', default=False),
    FitParam('viscous', 'N s/m', True, 0.1, 1e4,
             helps='fast slide motion: larger, faster force changes', default=False),
    FitParam('contact.E_bundle', 'Pa', True, 1e5, 1e10,
             helps='cylinder_state (slide position) recorded over a wide force range (raise '
                   'excitation.amplitude)'),
    FitParam('surface_position', 'm', False, 0.0, 1.0, scale=1e-3, needs='position',
             pinned_at=1e-5, poor_at=1e-4, helps='cylinder_state recorded at low force'),
    FitParam('sensor_bias', 'N', False, -200.0, 200.0, scale=1.0, pinned_at=0.2, poor_at=1.0,
             helps='chamber_pressure recorded, or a moment with the wheel off the part'),
    FitParam('p_supply', 'Pa', False, 1.5e5, 2.0e6, scale=1e5, needs='pressure', pinned_at=1e4,
             poor_at=5e4, helps='chamber_pressure recorded with the valve wide open (fast rises to '
                                'high force)'),
)
_BY_NAME = {p.name: p for p in FIT_PARAMS}


def _get(params: PlantParams, name: str) -> float:
    if name == 'contact.E_bundle':
        return float(params.contact.E_bundle)
    return float(getattr(params, name))


def _apply(base: PlantParams, values: Dict[str, float]) -> PlantParams:
    """Return ``base`` with the fitted values (names of :data:`FIT_PARAMS`) set; validated."""
    changes = {k: v for k, v in values.items() if k != 'contact.E_bundle'}
    if 'contact.E_bundle' in values:
        changes['contact'] = dataclasses.replace(base.contact, E_bundle=values['contact.E_bundle'])
    if 'friction_coulomb' in changes and 'friction_static' not in changes:
        # breakaway friction scales with the Coulomb friction (the ratio of the start model)
        changes['friction_static'] = (changes['friction_coulomb'] * base.friction_static
                                      / base.friction_coulomb)
    return dataclasses.replace(base, **changes)


# ------------------------------------------------------------------------------ the model
def _model(params: PlantParams) -> PlantParams:
    """Return the replay's copy of ``params``: noise-free, no bias (the residual adds it)."""
    return dataclasses.replace(params, sensor_noise_rms=0.0, pressure_noise_rms=0.0,
                               sensor_bias=0.0)


def _state_at(plant: PneumaticPlant, params: PlantParams, d: Prepared, j: int,
              t0: float) -> None:
    """Reset ``plant`` at time ``t0`` to the recorded state at model sample ``j`` (-1: start).

    Static equilibrium at the measured force; then the measured chamber pressure, slide
    position and velocity where the bag has them, the spool at the steady state of the held
    command and, with pressure and force known, the friction state that balances them.
    """
    if j < 0:
        F0, P0, x0, v0 = d.f0, d.p0, d.x0, d.v0
    else:
        F0 = float(d.force[j])
        P0 = float(d.pressure[j]) if d.pressure is not None else math.nan
        x0 = float(d.position[j]) if d.position is not None else math.nan
        v0 = float(d.velocity[j]) if d.velocity is not None else math.nan
    F0 -= params.sensor_bias
    done = False
    if F0 > 0.5:
        try:
            plant.reset(force=F0, t0=t0)
            done = True
        except ValueError:
            pass
    coarse = done and math.isfinite(x0) and _position_too_coarse(plant, params, d, F0)
    if coarse:
        # a position quantised coarser than the force tells the contact (and its
        # finite-difference speed): the contact law's position at the measured force instead
        x0 = v0 = math.nan
    if not done:
        gap = 0.0
        if math.isfinite(x0):
            gap = min(max(params.surface_position - x0, 0.0), params.surface_position)
        plant.reset(gap=gap, t0=t0)
    X = plant.state
    if done or j >= 0:  # mid-run: the spool lags the commands held before (first order)
        if d.h is None:
            k = min(max(int(round(t0 / d.dt)), 0), d.u.size - 1)
        else:   # sample j ends period j, so the window's first period is j + 1
            k = min(j + 1, d.u.size - 1)
        n = min(k, int(10.0 * params.valve_tau / d.dt) + 1)
        S = np.asarray(valve_area_command(d.u[k - n:k + 1], params), dtype=float)
        h = np.full(n, d.dt) if d.h is None else d.h[k - n:k]
        Sv = float(S[0])
        for x, hx in zip(S[1:-1], h[1:], strict=False):
            a = math.exp(-float(hx) / params.valve_tau)
            Sv = a * Sv + (1.0 - a) * float(x)
        X[0, 0] = Sv
    if math.isfinite(P0):
        X[0, 1] = min(max(P0, params.p_atm), params.p_supply)
        if done and params.bristle_stiffness > 0:
            # the friction that closes the force balance of the slide (piston, contact,
            # gravity, return spring, inertia), less its viscous part, as a bristle deflection
            x = min(max(x0, 0.0), params.stroke) if math.isfinite(x0) else X[0, 2]
            acc = 0.0 if coarse else _acceleration(d, j)
            Ff = (params.piston_area * (X[0, 1] - params.p_atm) - F0
                  + params.mass * (params.gravity * math.cos(params.tilt_angle) - acc)
                  - (params.return_spring_preload + params.return_spring_rate * x))
            v = v0 if math.isfinite(v0) else 0.0
            s0, s1 = params.bristle_stiffness, params.bristle_damping
            e = math.exp(-(v / params.stribeck_velocity) ** 2)
            g = params.friction_coulomb + (params.friction_static - params.friction_coulomb) * e
            # s0 z + s1 e dz/dt = Ff - s2 v, with dz/dt = v - s0 |v| z / g (LuGre)
            den = 1.0 - s1 * e * abs(v) / g
            z = (Ff - params.viscous * v - s1 * e * v) / (s0 * den) if den > 0.1 else (
                math.copysign(g, v) / s0)
            z = min(max(z, -g / s0), g / s0)   # the bristles hold at most g(v)
            X[0, 4] = z
    if math.isfinite(x0) and done:
        X[0, 2] = min(max(x0, 0.0), params.stroke)
    if math.isfinite(v0):
        X[0, 3] = v0
    plant.state = X


#: A recorded position whose resolution times the contact stiffness exceeds this does not start
#: a window in contact [N] (:func:`_position_too_coarse`).
POSITION_FORCE_STEP = 0.5


def _position_too_coarse(plant: PneumaticPlant, params: PlantParams, d: Prepared,
                         F0: float) -> bool:
    """Tell whether the recorded position is too coarse to start a window in contact at ``F0``.

    True when one step of it moves the contact force more than :data:`POSITION_FORCE_STEP`
    (the contact law's stiffness ``dF/dd`` at ``F0``).
    """
    step = d.position_step
    if step <= 0.0:
        return False
    m = plant.contact_models[0]
    R = params.curvature_radius
    lo, hi = max(0.9 * F0, 1e-3), 1.1 * F0 + 0.1
    dd = float(m.deformation(hi, R)) - float(m.deformation(lo, R))
    return dd > 0 and step * (hi - lo) / dd > POSITION_FORCE_STEP


def _acceleration(d: Prepared, j: int) -> float:
    """Slide acceleration at model sample ``j`` (-1: the start) from the recorded velocity.

    A central difference over about 2 ms [m/s^2]; 0 without ``cylinder_state``.
    """
    if d.velocity is None or d.ts.size < 3:
        return 0.0
    i = max(j, 0)
    w = max(1, int(round(0.002 / max(d.dt, 1e-6))))
    lo, hi = max(i - w, 0), min(i + w, d.ts.size - 1)
    if hi <= lo or d.ts[hi] <= d.ts[lo]:
        return 0.0
    return float((d.velocity[hi] - d.velocity[lo]) / (d.ts[hi] - d.ts[lo]))


#: A window starts where the force is quietest within this fraction of the window around each
#: multiple of it [-] (:func:`window_starts`).
START_SEARCH = 0.2
#: Half-span of the force difference that measures how quiet a sample is [s].
QUIET_SPAN = 0.005


def window_starts(d: Prepared, window: float) -> List[int]:
    """Periods where the replay windows of :func:`simulate` begin.

    One window per ``window`` seconds (0: one free run), each restarted from the recorded
    state. The state is known best where the slide is at rest, least during a transient
    (the friction's bristle state, the acceleration): so each start is the period, within
    :data:`START_SEARCH` windows of the nominal multiple, where the measured force changes
    least over +-:data:`QUIET_SPAN` s. A window also starts after each timing gap
    (``d.breaks``); none is shorter than :data:`MIN_WINDOW` periods.
    """
    key = round(float(window), 9)
    if key in d.memo:
        return d.memo[key]
    K = d.u.size
    ks = {0}
    if window > 0:
        begin = np.arange(K) * d.dt if d.h is None else np.concatenate([[0.0], d.ts[:-1]])
        span = max(1, int(round(QUIET_SPAN / max(d.dt, 1e-6))))
        f = d.force
        quiet = np.full(f.size, np.inf)
        if f.size > 2 * span:
            quiet[span:-span] = np.abs(f[2 * span:] - f[:-2 * span])
        for tn in np.arange(window, begin[-1], window):
            lo, hi = np.searchsorted(begin, [tn - START_SEARCH * window,
                                              tn + START_SEARCH * window])
            if hi <= lo:
                continue
            cand = np.arange(lo, hi)
            # period k begins at the sample that ends period k - 1
            j = np.clip(np.searchsorted(d.ts, begin[cand] - 1e-9), 0, f.size - 1)
            ks.add(int(cand[int(np.argmin(quiet[j]))]))
    starts: List[int] = []
    for k in sorted(ks | set(int(b) for b in d.breaks if 0 < b < K)):
        if not starts or (k - starts[-1] >= MIN_WINDOW and K - k >= MIN_WINDOW):
            starts.append(k)   # no window shorter than MIN_WINDOW periods
    d.memo[key] = starts
    return starts


def simulate(params: PlantParams, d: Prepared, window: float = 0.0):
    """Replay the recorded command through the model from the recorded state.

    Parameters
    ----------
    params : PlantParams
        Model parameters (noise switched off here; ``sensor_bias`` added to the force).
    d : Prepared
    window : float
        0: one free run over the whole recording from its initial state. > 0: the recording
        is cut into windows of this length [s], each replayed from the recorded state at its
        start (what the model predicts ``window`` seconds ahead; bounds the drift an open-loop
        replay of a closed-loop record accumulates from timing jitter).

    Returns
    -------
    (force, pressure) : tuple of ndarray, shape (m,)
        Modelled sensor force [N] and chamber pressure [Pa] at ``d.ts``.

    Raises
    ------
    FloatingPointError
        The model diverged for these parameters.
    """
    p = _model(params)
    plant = PneumaticPlant(p, seed=0, dt_sim=DT_SIM, backend='numba')
    K = d.u.size
    starts = window_starts(d, window)
    Fs, Ps = [], []
    for i, k0 in enumerate(starts):
        k1 = starts[i + 1] if i + 1 < len(starts) else K
        t0 = d.period_start(k0)
        j = -1 if k0 == 0 else min(int(np.searchsorted(d.ts, t0 - 1e-9)), d.ts.size - 1)
        _state_at(plant, params, d, j, t0)
        if d.h is None:
            out = plant.run_profile(d.u[k0:k1], d.dt)
        else:
            out = plant.run_intervals(d.u[k0:k1], d.h[k0:k1])
        Fs.append(out.force[:, 0])
        Ps.append(out.pressure[:, 0])
    m = d.ts.size
    F = np.concatenate(Fs)[:m] + params.sensor_bias
    P = np.concatenate(Ps)[:m]
    if F.size < m:  # fewer samples than the grid (rounding at the very end): pad
        F = np.concatenate([F, np.full(m - F.size, F[-1])])
        P = np.concatenate([P, np.full(m - P.size, P[-1])])
    return F, P


def rms_error(params: PlantParams, d: Prepared, window: float = WINDOW) -> float:
    """RMS of modelled minus measured force [N] (inf if the model diverges).

    ``window`` as for :func:`simulate`.
    """
    try:
        F, _ = simulate(params, d, window)
    except FloatingPointError:
        return math.inf
    v = d.valid
    return float(np.sqrt(np.mean((F[v] - d.force[v]) ** 2)))


# ------------------------------------------------------------------------------ the fit
@dataclass
class FitResult:
    """Outcome of :func:`identify`.

    Attributes
    ----------
    params : PlantParams
        The fitted plant.
    start : PlantParams
        Where the fit started (the nominal model).
    names : list of str
        Fitted parameters (names of :data:`FIT_PARAMS`).
    values, uncertainty : dict
        Fitted value and one-sigma uncertainty per name [SI unit of the parameter].
    correlation : ndarray, shape (n, n)
        Correlation matrix of the fitted parameters (order of ``names``).
    verdicts : dict
        Per name: ``{'verdict', 'relative_uncertainty' or 'uncertainty', 'correlated_with',
        'help'}``.
    rms_error : float
        Force RMS error of the fitted model on the training recording [N].
    nominal_rms_error : float
        Same for the starting model [N].
    kappa : float
        Integrated autocorrelation time of the residuals [samples] (covariance inflation).
    nfev : int
        Model replays the fit took.
    wall_time : float
        Wall time of the fit [s].
    message : str
        The optimiser's termination message.
    fixed : dict
        Parameters not fitted and why (e.g. ``p_supply``: no chamber_pressure in the bag).
    train : Prepared or None
        The training recording as fitted (with the chosen zero-order-hold ``lead``).
    window : float
        Replay window of the fit and of ``rms_error`` [s].
    free_run_rms_error : float
        Force RMS error of one free run over the whole training recording [N].
    """

    params: PlantParams
    start: PlantParams
    names: List[str]
    values: Dict[str, float]
    uncertainty: Dict[str, float]
    correlation: np.ndarray
    verdicts: Dict[str, dict]
    rms_error: float
    nominal_rms_error: float
    kappa: float
    nfev: int
    wall_time: float
    message: str
    fixed: Dict[str, str] = field(default_factory=dict)
    train: Optional[Prepared] = None
    window: float = WINDOW
    free_run_rms_error: float = math.nan


def _autocorr_time(r: np.ndarray, max_lag: int = 2000) -> float:
    """Integrated autocorrelation time ``1 + 2 sum rho_k`` up to the first negative ``rho_k``."""
    r = np.asarray(r, dtype=float) - np.mean(r)
    n = r.size
    if n < 4 or not np.any(r):
        return 1.0
    f = np.fft.rfft(r, 2 * n)
    ac = np.fft.irfft(f * np.conj(f))[:min(max_lag, n - 1)]
    ac = ac / ac[0]
    neg = np.flatnonzero(ac < 0)
    stop = int(neg[0]) if neg.size else ac.size
    return float(max(1.0, 1.0 + 2.0 * np.sum(ac[1:stop])))


#: Parameters fitted from the slide position's static map instead of the replay.
CONTACT_PARAMS = ('surface_position',)
#: Smallest force of the samples the contact map uses [N].
CONTACT_FIT_FORCE = 5.0


def _fit_contact(d: Prepared, params: PlantParams, names: Sequence[str]):
    """Fit the contact law to the recorded slide position: ``x = x_s + ((F - b) / C_z)^(2/3)``.

    ``F`` the measured force, ``b`` the fitted sensor bias, samples above
    :data:`CONTACT_FIT_FORCE`. The contact stiffness hardly shows in the force replay (the
    slide barely moves in contact), so it is taken from this static map; the uncertainty is
    ``kappa s^2 (J^T J)^-1`` as for the replay.

    Returns
    -------
    (PlantParams, values, uncertainties, verdicts)
        ``verdicts['_corr']`` holds the correlation matrix of ``names``.
    """
    from scipy.optimize import least_squares

    use = d.force - params.sensor_bias > CONTACT_FIT_FORCE
    if int(np.sum(use)) < 100:
        raise IdentificationError(f'{d.rec.path}: fewer than 100 samples above '
                                  f'{CONTACT_FIT_FORCE:g} N for the contact map; {RECORD_HINT}')
    F = d.force[use] - params.sensor_bias
    x = d.position[use]
    fps = [_BY_NAME[n] for n in names]

    def apply(th):
        vals = {fp.name: (math.exp(t) if fp.log else t * fp.scale) for fp, t in zip(fps, th,
                                                                                    strict=True)}
        return _apply(params, vals), vals

    def resid(th):
        p, _ = apply(th)
        Cz = float(ContactModel(p.contact).force_coefficient(p.curvature_radius))
        return (x - p.surface_position - (F / Cz) ** (2.0 / 3.0)) / 1e-6   # [um]

    th0 = np.array([math.log(_get(params, fp.name)) if fp.log else _get(params, fp.name)
                    / fp.scale for fp in fps])
    lo = np.array([math.log(fp.lo) if fp.log else fp.lo / fp.scale for fp in fps])
    hi = np.array([math.log(fp.hi) if fp.log else fp.hi / fp.scale for fp in fps])
    sol = least_squares(resid, np.clip(th0, lo, hi), bounds=(lo, hi), x_scale=1.0)
    p, vals = apply(sol.x)
    r = sol.fun
    s2 = float(np.sum(r ** 2) / max(r.size - len(fps), 1))
    J = sol.jac
    cov = _autocorr_time(r) * s2 * np.linalg.pinv(J.T @ J)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(invalid='ignore', divide='ignore'):
        corr = np.nan_to_num(cov / np.outer(sd, sd))
    unc, verd = {}, {}
    for i, fp in enumerate(fps):
        unc[fp.name] = float(vals[fp.name] * sd[i] if fp.log else fp.scale * sd[i])
        strong = [(names[j], corr[i, j]) for j in range(len(fps))
                  if j != i and abs(corr[i, j]) > 0.9]
        verd[fp.name] = verdict(fp, vals[fp.name], unc[fp.name], sd[i], strong)
    verd['_corr'] = corr
    return p, {k: float(v) for k, v in vals.items()}, unc, verd


def verdict(fp: FitParam, value: float, sigma: float, theta_sigma: float,
            corr_with: Sequence[tuple]) -> dict:
    """Give the identifiability verdict of one parameter.

    Parameters
    ----------
    fp : FitParam
    value : float
        Fitted value [unit].
    sigma : float
        One-sigma uncertainty [unit].
    theta_sigma : float
        Uncertainty in fit coordinates (relative for log parameters) [-].
    corr_with : sequence of (name, rho)
        Other parameters it is strongly correlated with (|rho| > 0.9).

    Returns
    -------
    dict
        ``verdict`` (``pinned`` / ``poorly determined`` / ``not identifiable``), the
        uncertainty measure, ``correlated_with`` and ``help`` (empty when pinned).
    """
    x = theta_sigma if fp.log else sigma
    out: dict = {}
    if fp.log:
        out['relative_uncertainty'] = float(theta_sigma)
    if x <= fp.pinned_at:
        v = 'pinned'
    elif x <= fp.poor_at:
        v = 'poorly determined'
    else:
        v = 'not identifiable'
    out['verdict'] = v
    out['correlated_with'] = {n: round(float(r), 3) for n, r in corr_with}
    helps = fp.helps if v != 'pinned' else ''
    if v != 'pinned' and corr_with:
        helps += ('; it trades off against ' + ', '.join(n for n, _ in corr_with)
                  + ' in this bag')
    out['help'] = helps
    return out


def best_lead(d: Prepared, params: PlantParams, window: float = WINDOW,
              leads: Sequence[float] = LEADS) -> Prepared:
    """Re-grid ``d`` with the zero-order-hold timing (``lead``) that ``params`` fits best.

    The command's timing against the force samples depends on the valve side (plant_sim
    applies a command at its next tick, a DAQ module at its next exchange); a wrong period
    costs newtons in an open-loop replay of a closed-loop record.
    """
    best, best_rms = d, rms_error(params, d, window)
    for lead in leads:
        if lead == d.lead:
            continue
        c = prepare(d.rec, lead=lead, **d.options)
        r = rms_error(params, c, window)
        if r < best_rms:
            best, best_rms = c, r
    return best


def identify(train: Prepared, start: PlantParams | None = None,
             names: Sequence[str] | None = None, max_nfev: int = 60,
             progress: Callable[[int, float], None] | None = None,
             window: float = WINDOW, leads: Sequence[float] | None = LEADS) -> FitResult:
    """Fit the plant model to one prepared recording.

    Parameters
    ----------
    train : Prepared
        The training recording (:func:`prepare`, checked with :func:`check_recording`).
    start : PlantParams, optional
        Starting (nominal) model, e.g. the cell's known geometry; default ``PlantParams()``.
    names : sequence of str, optional
        Parameters to fit (default: every one of :data:`FIT_PARAMS` the bag's topics allow).
    max_nfev : int
        Largest number of optimiser iterations (each costs ``n + 1`` replays).
    progress : callable, optional
        Called as ``progress(replays, rms_error)`` after each residual evaluation.
    window : float
        Replay window [s] (:func:`simulate`); 0 fits one free run.
    leads : sequence of float, optional
        Zero-order-hold timings to choose from (:func:`best_lead`) with the fitted model; when
        another one fits better the fit is repeated with it. None keeps ``train.lead``. With
        ``valve_applied`` as the input only those also in :data:`APPLIED_LEADS`.

    Returns
    -------
    FitResult

    Raises
    ------
    IdentificationError
        An unknown parameter name, or the starting model diverges on this recording.
    """
    from scipy.optimize import least_squares

    t_start = time.perf_counter()
    start = PlantParams() if start is None else start
    check_recording(train)
    fixed: Dict[str, str] = {}
    if names is None:
        names = []
        for fp in FIT_PARAMS:
            if not fp.default:
                fixed[fp.name] = 'not fitted by default (name it to fit it)'
            elif fp.needs == 'pressure' and train.pressure is None:
                fixed[fp.name] = 'not fitted: the bag has no chamber_pressure'
            elif fp.needs == 'position' and train.position is None:
                fixed[fp.name] = 'not fitted: the bag has no cylinder_state (slide position)'
            else:
                names.append(fp.name)
    names = list(names)
    for n in names:
        if n not in _BY_NAME:
            raise IdentificationError(f'unknown parameter {n!r} (known: '
                                      f'{", ".join(_BY_NAME)})')
    contact_names = [n for n in names if n in CONTACT_PARAMS]
    names = [n for n in names if n not in CONTACT_PARAMS]
    if contact_names:
        if train.position is None:
            raise IdentificationError(f'{train.rec.path}: {", ".join(contact_names)} need '
                                      'cylinder_state (the slide position) in the bag')
        # the contact law from the position's static map first: the replay depends on it (the
        # wheel's mass-on-contact mode is near 40 Hz) and starts from the recorded position
        pre = contact_names + (['contact.E_bundle'] if 'contact.E_bundle' in names else [])
        start = _fit_contact(train, start, pre)[0]
    fps = [_BY_NAME[n] for n in names]
    has_static = 'friction_static' in names

    def value_of(p: PlantParams, fp: FitParam) -> float:
        if fp.name == 'friction_static':
            return max(p.friction_static - p.friction_coulomb, 1e-3)
        return _get(p, fp.name)

    def to_theta(p: PlantParams) -> np.ndarray:
        out = []
        for fp in fps:
            v = min(max(value_of(p, fp), fp.lo), fp.hi)
            out.append(math.log(v) if fp.log else v / fp.scale)
        return np.array(out)

    lo = np.array([math.log(fp.lo) if fp.log else fp.lo / fp.scale for fp in fps])
    hi = np.array([math.log(fp.hi) if fp.log else fp.hi / fp.scale for fp in fps])

    def from_theta(th) -> Dict[str, float]:
        vals = {}
        for fp, x in zip(fps, th, strict=True):
            vals[fp.name] = math.exp(x) if fp.log else x * fp.scale
        if has_static:
            fc = vals.get('friction_coulomb', start.friction_coulomb)
            vals['friction_static'] = fc + vals['friction_static']
        return vals

    def params_at(th) -> PlantParams:
        return _apply(start, from_theta(th))

    th0 = to_theta(start)
    m = int(np.sum(train.valid))
    lam = math.sqrt(m) * PRIOR_RMS
    Sq = start.piston_area
    cache: Dict[bytes, np.ndarray] = {}
    count = [0]

    def data_residual(th) -> np.ndarray:
        key = np.asarray(th, float).tobytes()
        if key in cache:
            return cache[key]
        p = params_at(th)
        try:
            F, P = simulate(p, train, win[0])
            v = train.valid
            parts = [F[v] - train.force[v]]
            if train.pressure is not None:
                parts.append(Sq * (P[v] - train.pressure[v]))
            r = np.concatenate(parts)
            if not np.all(np.isfinite(r)):
                raise FloatingPointError('non-finite model output')
        except (FloatingPointError, ValueError):
            r = None
        if r is None:
            r = np.full(m * (2 if train.pressure is not None else 1), 1e3)
        count[0] += 1
        if progress is not None:
            progress(count[0], float(np.sqrt(np.mean(r[:m] ** 2))))
        if len(cache) > 64:
            cache.clear()
        cache[key] = r
        return r

    def residual(th):
        return np.concatenate([data_residual(th), lam * (np.asarray(th) - th0)])

    def jac(th):
        r0 = data_residual(th)
        J = np.empty((r0.size + len(th), len(th)))
        for i in range(len(th)):
            h = JAC_STEP if th[i] + JAC_STEP <= hi[i] else -JAC_STEP
            t1 = np.array(th, dtype=float)
            t1[i] += h
            J[:r0.size, i] = (data_residual(t1) - r0) / h
        J[r0.size:] = lam * np.eye(len(th))
        return J

    win = [window]
    nominal = rms_error(start, train, window)
    if not math.isfinite(nominal):
        raise IdentificationError(f'{train.rec.path}: the starting model diverges on this '
                                  'recording; check the start parameters (--base)')
    def solve(x0):
        return least_squares(residual, np.clip(x0, lo, hi), jac=jac, bounds=(lo, hi),
                             method='trf', tr_solver='lsmr', x_scale=1.0, max_nfev=max_nfev,
                             loss='soft_l1', f_scale=ROBUST_SCALE,
                             xtol=1e-8,
                             ftol=1e-8, gtol=1e-8)

    # stage 1 in short windows (robust start), stage 2 in the reporting window (the slow
    # balance of leakage and dead band shows over seconds)
    win = [min(window, FIRST_WINDOW) if window > 0 else FIRST_WINDOW]
    sol = solve(th0)
    if leads and train.rec.command_source == 'valve_applied':
        leads = [x for x in leads if x in APPLIED_LEADS]
    if train.exact:
        leads = None   # the valve side's own stamps: no hold timing left to choose
    if leads:
        again = best_lead(train, params_at(sol.x), win[0], leads)
        if again.lead != train.lead:
            train = again
            cache.clear()
            sol = solve(sol.x)
    if 'leak_coefficient' in names:
        # leakage and the dead band's edges trade off from the default start (a local minimum
        # with the leakage at its bound, seen on simulated cells): a second start at 3x the
        # leakage, the better fit is kept
        alt = np.array(th0, dtype=float)
        alt[names.index('leak_coefficient')] += math.log(LEAK_RESTART)
        sol2 = solve(alt)
        if sol2.cost < sol.cost:
            sol = sol2
    if win[0] != window:
        win[0] = window
        cache.clear()
        sol = solve(sol.x)
    th = sol.x
    fitted = params_at(th)
    rd = data_residual(th)
    J = jac(th)
    n = len(th)
    dof = max(rd.size - n, 1)
    s2 = float(np.sum(rd ** 2) / dof)
    kappa = _autocorr_time(rd[:m])
    info = J.T @ J
    cov_th = kappa * s2 * np.linalg.pinv(info, rcond=1e-12)
    sd_th = np.sqrt(np.maximum(np.diag(cov_th), 0.0))
    with np.errstate(invalid='ignore', divide='ignore'):
        corr = cov_th / np.outer(sd_th, sd_th)
    corr = np.nan_to_num(corr)
    vals = from_theta(th)
    values: Dict[str, float] = {}
    unc: Dict[str, float] = {}
    verdicts: Dict[str, dict] = {}
    for i, fp in enumerate(fps):
        v = vals[fp.name]
        if fp.name == 'friction_static':
            # value = F_c + excess; the excess is log-fitted
            ex = math.exp(th[i])
            var = (ex * sd_th[i]) ** 2
            if 'friction_coulomb' in names:
                j = names.index('friction_coulomb')
                fc = vals['friction_coulomb']
                var += (fc * sd_th[j]) ** 2 + 2 * fc * ex * cov_th[i, j]
            sig = math.sqrt(max(var, 0.0))
            rel = sig / v if v > 0 else math.inf
        elif fp.log:
            sig = v * sd_th[i]
            rel = sd_th[i]
        else:
            sig = fp.scale * sd_th[i]
            rel = sd_th[i]
        values[fp.name] = float(v)
        unc[fp.name] = float(sig)
        strong = [(names[j], corr[i, j]) for j in range(n) if j != i and abs(corr[i, j]) > 0.9]
        verdicts[fp.name] = verdict(fp, v, sig, rel, strong)
    if contact_names:
        fitted, cvals, cunc, cverd = _fit_contact(train, fitted, contact_names)
        ccorr = cverd.pop('_corr')
        names = names + contact_names
        values.update(cvals)
        unc.update(cunc)
        verdicts.update(cverd)
        big = np.zeros((len(names), len(names)))
        big[:n, :n] = corr
        big[n:, n:] = ccorr
        corr = big
    return FitResult(
        params=fitted, start=start, names=names, values=values, uncertainty=unc,
        correlation=corr, verdicts=verdicts,
        rms_error=float(np.sqrt(np.mean(rd[:m] ** 2))), nominal_rms_error=nominal,
        kappa=kappa, nfev=count[0], wall_time=time.perf_counter() - t_start,
        message=str(sol.message), fixed=fixed, train=train, window=window,
        free_run_rms_error=rms_error(fitted, train, 0.0))


# ------------------------------------------------------------------------------ dry runs
def record_closed_loop(params: PlantParams, profile, duration: float, seed: int = 0,
                       controller: str = 'pid', tick_jitter: float = 0.0) -> Recording:
    """Record a simulated cell: ``controller`` on ``params`` tracking ``profile`` at 1 kHz.

    The commissioning loop without a cell (tests, benchmarks, trying the procedure): force,
    valve command, chamber pressure and slide position and velocity, as the nodes record
    them. The controller is built for the nominal plant (it does not know ``params``).

    Parameters
    ----------
    params : PlantParams
        The simulated cell.
    profile : object with ``evaluate(t) -> (F, dF, ddF)``
        Force reference, e.g. :class:`~flap_force_control.excitation.ExcitationProfile` [N].
    duration : float
        Length of the record [s].
    seed : int
        Sensor-noise seed.
    controller : str
        Control law (:func:`flap_force_control.controllers.make_controller`), default gains.
    tick_jitter : float
        0: a regular 1 kHz loop, the sensors sampled on their clock. > 0: the valve side's
        ticks jitter as plant_sim's do on a busy machine: each lasts ``1 ms + tick_jitter N(0,
        1)`` (at least 0.1 ms) [s], the sensors are read at each tick (``plant.sample``) and the
        command then computed is held until the next; the stamps are the ticks' (what
        ``valve_applied`` records).

    Returns
    -------
    Recording
    """
    from .controllers import make_controller, make_rate_filter
    from .harness import nominal_model

    dt = 1e-3
    plant = PneumaticPlant(params, seed=seed, dt_sim=1e-4)
    plant.reset(gap=0.0)
    ctrl = make_controller(controller, None, nominal_model())
    filt = make_rate_filter(None)
    K = int(round(duration / dt))
    if tick_jitter > 0:
        h = np.maximum(dt + tick_jitter * np.random.default_rng(seed + 1).standard_normal(K),
                       1e-4)
        t = np.concatenate([[0.0], np.cumsum(h)[:-1]])
    else:
        h, t = np.full(K, dt), np.arange(K) * dt
    r, dr, ddr = profile.evaluate(t)
    rows = np.empty((K, 5))
    u = np.empty(K)
    for k in range(K):
        m = plant.measure() if tick_jitter <= 0 or k == 0 else plant.sample()
        y = float(m.force[0])
        rows[k] = (m.time if tick_jitter <= 0 else t[k], y, m.pressure[0], m.position[0],
                   m.velocity[0])
        out = ctrl.update(y, filt.update(y, dt), float(r[k]), float(dr[k]), float(ddr[k]), dt)
        u[k] = float(out.command)
        plant.step(u[k], float(h[k]))
    ts = rows[:, 0]
    return Recording('simulated', ts, rows[:, 1], t, u, np.zeros(K, bool), ts.copy(),
                     rows[:, 2], ts.copy(), rows[:, 3], rows[:, 4])


def write_bag(path, rec: Recording, topics: Sequence[str] = ('force', 'valve_command',
                                                             'chamber_pressure',
                                                             'cylinder_state'),
              latency: float = 3e-4, jitter: float = 0.0, seed: int = 0) -> None:
    """Write a recording as a rosbag2 bag (mcap) with the contract's topics and types.

    Parameters
    ----------
    path : path-like
        Bag directory to create.
    rec : Recording
    topics : sequence of str
        Which topics to write: ``force``, ``valve_command``, ``chamber_pressure``,
        ``cylinder_state`` and ``valve_applied`` (the commands at their true timing
        ``rec.command_t``, as the valve side records what it applied).
    latency : float
        Added to the ``valve_command`` stamps, as a controller stamps a command after its
        sample [s].
    jitter : float
        Spread of the ``valve_command`` stamps against the true timing: each is moved by a
        uniform random amount in ``[-jitter/2, jitter/2]`` [s] (the transport and scheduling
        jitter between the controller's stamp and the valve side's tick).
    seed : int
        Seed of that jitter.
    """
    from .bagio import CONTRACT_TYPES, BagWriter, make_typestore

    ts = make_typestore()
    T = ts.types
    H, Time = T['std_msgs/msg/Header'], T['builtin_interfaces/msg/Time']
    V3 = T['geometry_msgs/msg/Vector3']
    w = BagWriter(Path(path), ts)
    for name in topics:
        w.add_topic('/' + name, CONTRACT_TYPES[name])
    t0 = 1_700_000_000 * 10**9

    def hdr(t):
        ns = t0 + int(round(t * 1e9))
        return ns, H(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id='tool_contact')

    def ser(m):
        return ts.serialize_cdr(m, m.__msgtype__)

    for k in range(rec.force.size):
        ns, h = hdr(rec.force_t[k])
        if 'force' in topics:
            w.write('/force', ns, ser(T['geometry_msgs/msg/WrenchStamped'](
                header=h, wrench=T['geometry_msgs/msg/Wrench'](
                    force=V3(x=0.0, y=0.0, z=float(rec.force[k])),
                    torque=V3(x=0.0, y=0.0, z=0.0)))))
        if 'chamber_pressure' in topics and rec.has_pressure:
            w.write('/chamber_pressure', ns, ser(T['sensor_msgs/msg/FluidPressure'](
                header=h, fluid_pressure=float(rec.pressure[k]), variance=0.0)))
        if 'cylinder_state' in topics and rec.has_position:
            w.write('/cylinder_state', ns, ser(T['sensor_msgs/msg/JointState'](
                header=h, name=['spindle_slide'], position=np.array([rec.position[k]]),
                velocity=np.array([rec.velocity[k]]), effort=np.zeros(0))))
    shift = np.random.default_rng(seed).uniform(-0.5, 0.5, rec.command.size) * jitter
    for name, stamps in (('valve_command', rec.command_t + latency + shift),
                         ('valve_applied', rec.command_t)):
        if name not in topics:
            continue
        for k in range(rec.command.size):
            ns, h = hdr(stamps[k])
            w.write('/' + name, ns, ser(T['flap_force_msgs/msg/ValveCommand'](
                header=h, voltage=float(rec.command[k]), limited=False,
                safe_state=bool(rec.safe[k]), fault='')))
    w.close()


def unit_of(name: str) -> str:
    """SI unit of a fitted parameter."""
    return _BY_NAME[name].unit
