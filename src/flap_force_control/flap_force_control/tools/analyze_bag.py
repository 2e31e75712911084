"""``analyze_bag``: force-tracking metrics, segments, plots and a report from rosbag2 bags.

Usage::

    ros2 run flap_force_control analyze_bag BAG [BAG ...] [--json FILE] [--plots DIR]
        [--report FILE] [--settle-time S] [--hf-cutoff HZ] [--namespace NS]
        [--setpoint-hold-max S]

Each BAG is a rosbag2 directory (mcap or sqlite3, written by the ``recorder`` node or
``ros2 bag record``) or a bare ``.mcap``/``.db3`` file. Message definitions are taken
from the bag itself, so ``flap_force_msgs`` need not be installed.

What is computed (definitions in :mod:`flap_force_control.metrics`):

* tracking errors on the time base of ``force`` (``header.stamp``) against the setpoint as the
  controller carries it (:func:`metrics.hold_setpoint`): the latest ``force_setpoint`` at each
  force stamp, carried forward with its ``force_rate`` and ``force_accel`` for at most
  ``--setpoint-hold-max`` (default 0.02 s, the controller's ``setpoint_hold_max``; 0: held
  zero-order until the next setpoint, the former measure, which on a fast ramp adds up to
  rate x setpoint period to the error); force samples before the first setpoint are not counted,
  nor those held from a setpoint with a non-finite field (the controller refuses it; counted in
  ``skipped_non_finite``);
* chattering and saturation on the time base of ``valve_command`` (its own stamps:
  voltage and ``limited``); without ``valve_command`` the command of ``controller_state``
  is used (``limited`` = command differs from command_raw);
* segments: a new segment starts where the setpoint jumps (``|dF - F' dt - F'' dt^2/2|`` above
  ``--step-threshold``, kind ``step``) or where path mode starts, ends or restarts
  (``arc_length`` leaves or returns to 0 or decreases; kind ``path`` / ``hold``); each
  segment gets the same metrics, with the settling window counted from its start.

Everything streams (:class:`metrics.MetricsAccumulator`, chunked alignment), so a long
bag need not fit in memory; plots keep at most ``--max-plot-points`` per series.

Only the message definitions of the topics used are parsed, so channels rosbags cannot
parse (service events of ``ros2 bag record --all``, types without a definition) do not stop
the analysis; they are listed in ``skipped_topics`` (table and JSON) with the reason. Force
samples whose ``header.frame_id`` differs from ``--force-frame`` (default: the first sample's
frame) are skipped and counted (``skipped_wrong_frame``, ``other_frames``).

Exit status: 0 on success, 2 on bad input (not a bag, corrupt or truncated bag, bag
without the needed topics) with one line on stderr naming the problem and, for a cut
storage file, the command that recovers it.
"""

from __future__ import annotations

import argparse
import base64
import html
import io
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np

from flap_force_common.config import ConfigMixin
from flap_force_control.bagio import (
    CONTRACT_TYPES,
    BagError,
    find_topic,
    is_service_event,
    make_typestore,
    open_reader,
    recovery_hint,
)
from flap_force_control.metrics import (
    SETPOINT_HOLD_MAX,
    MetricsAccumulator,
    TrackingMetricsResult,
    align_by_time,
    combine_metrics,
    hold_setpoint,
)

__all__ = ['AnalysisOptions', 'BagAnalysis', 'analyze_bag', 'main']

REQUIRED = ('force', 'force_setpoint')
METRIC_KEYS = ('duration_s', 'samples', 'mean_abs_error', 'mean_abs_error_settled', 'rms_error',
               'max_abs_error', 'chattering_tv', 'chattering_hf_rms', 'saturation_fraction')
CHUNK = 4096


@dataclass(frozen=True)
class AnalysisOptions(ConfigMixin):
    """Options of :func:`analyze_bag`.

    Attributes
    ----------
    settle_time : float
        Settling window [s] excluded from ``mean_abs_error_settled`` (run and segments).
    hf_cutoff_hz : float
        High-pass corner of the chattering RMS [Hz].
    namespace : str
        Namespace of the contract topics ('' = root; a unique ``*/force`` is found anyway).
    step_threshold : float
        Setpoint jump that starts a new segment [N].
    max_plot_points : int
        Samples kept per plotted series [-].
    time_source : {'header', 'receive'}
        Time base: the messages' ``header.stamp`` (default) or the bag's receive time
        stamps (for publishers that leave the header stamp unset).
    start, end : float, optional
        Analyse only samples with ``start <= t <= end`` [s], ``t`` counted from the first
        force sample (the time axis of the table and plots); None: from the start / to the end.
    force_frame : str, optional
        ``header.frame_id`` the force samples must have; samples in another frame are
        skipped and counted (``skipped_wrong_frame``), not mixed in. None: the frame of the
        first force sample.
    setpoint_hold_max : float
        Longest time a setpoint is carried forward onto the force stamps with its rate and
        acceleration [s] (:func:`metrics.hold_setpoint`); default the controller's
        ``setpoint_hold_max``. 0: zero-order hold until the next setpoint.
    """

    settle_time: float = 0.5
    hf_cutoff_hz: float = 10.0
    namespace: str = ''
    step_threshold: float = 1.0
    max_plot_points: int = 20000
    time_source: str = 'header'
    start: Optional[float] = None
    end: Optional[float] = None
    force_frame: Optional[str] = None
    setpoint_hold_max: float = SETPOINT_HOLD_MAX

    _prefix_reason = False

    def validate(self) -> Optional[str]:
        """None when valid, else the reason."""
        if not (math.isfinite(self.settle_time) and self.settle_time >= 0):
            return f'settle_time must be >= 0 [s], got {self.settle_time}'
        if not (math.isfinite(self.hf_cutoff_hz) and self.hf_cutoff_hz > 0):
            return f'hf_cutoff_hz must be > 0 [Hz], got {self.hf_cutoff_hz}'
        if not (math.isfinite(self.step_threshold) and self.step_threshold > 0):
            return f'step_threshold must be > 0 [N], got {self.step_threshold}'
        if self.time_source not in ('header', 'receive'):
            return f"time_source must be 'header' or 'receive', got {self.time_source!r}"
        if not (math.isfinite(self.setpoint_hold_max) and self.setpoint_hold_max >= 0):
            return f'setpoint_hold_max must be >= 0 [s], got {self.setpoint_hold_max}'
        if self.max_plot_points < 10:
            return f'max_plot_points must be >= 10, got {self.max_plot_points}'
        for name in ('start', 'end'):
            v = getattr(self, name)
            if v is not None and not math.isfinite(v):
                return f'{name} must be a finite time [s], got {v}'
        if self.start is not None and self.end is not None and self.end <= self.start:
            return f'end ({self.end} s) must be after start ({self.start} s)'
        return None

    def in_range(self, t: np.ndarray) -> np.ndarray:
        """Mask of the times ``t`` [s, from the first force sample] inside [start, end]."""
        keep = np.ones(t.shape, bool)
        if self.start is not None:
            keep &= t >= self.start
        if self.end is not None:
            keep &= t <= self.end
        return keep



@dataclass
class Segment:
    """One setpoint segment (times relative to the first force stamp [s])."""

    index: int
    kind: str                 # 'start', 'step', 'path', 'hold'
    t_start: float
    reference: float          # setpoint at the segment start [N]
    arc_length_start: float   # [mm]
    arc_length_end: float = float('nan')
    t_end: float = float('nan')
    errors: Optional[MetricsAccumulator] = None
    command: Optional[MetricsAccumulator] = None


@dataclass
class BagAnalysis:
    """Result of one bag: metrics, segments, decimated series for plots."""

    path: str
    metrics: TrackingMetricsResult
    segments: List[Segment]
    controller: str
    topics: Dict[str, str]
    skipped_out_of_order: int
    skipped_non_finite: int = 0
    series: Dict[str, np.ndarray] = field(default_factory=dict)
    skipped_topics: List[dict] = field(default_factory=list)
    force_frame: str = ''
    skipped_wrong_frame: int = 0
    other_frames: Dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready summary (NaN -> null)."""
        d = {'path': self.path}
        d.update(_clean(self.metrics.to_dict()))
        d['controller'] = self.controller
        d['topics'] = dict(self.topics)
        d['skipped_out_of_order'] = self.skipped_out_of_order
        d['skipped_non_finite'] = self.skipped_non_finite
        d['force_frame'] = self.force_frame
        d['skipped_wrong_frame'] = self.skipped_wrong_frame
        d['other_frames'] = dict(self.other_frames)
        d['skipped_topics'] = [dict(t) for t in self.skipped_topics]
        d['segments'] = [_segment_dict(s) for s in self.segments]
        return d


def _clean(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, float) and not math.isfinite(v):
            out[k] = None
        else:
            out[k] = v
    return out


def _segment_dict(s: Segment) -> dict:
    res = combine_metrics(s.errors.result(),
                          s.command.result() if s.command and s.command.samples else None)
    d = {'index': s.index, 'kind': s.kind, 't_start': s.t_start, 't_end': s.t_end,
         'reference': s.reference, 'arc_length_start': s.arc_length_start,
         'arc_length_end': s.arc_length_end}
    d.update(res.to_dict())
    return _clean(d)


# ----------------------------------------------------------------------------- streams
def _stamp_ns(msg) -> int:
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


class _Stream:
    """Records of one topic in bag order as (stamp_ns, values...) with its own reader."""

    def __init__(self, path: Path, typestore, time_source: str, topic: str, extract: Callable):
        self.path = path
        self.time_source = time_source
        self.topic = topic
        self.reader = open_reader(path, typestore)
        self.conns = [c for c in self.reader.connections if c.topic == topic]
        self.count = sum(c.msgcount for c in self.conns)
        self._extract = extract
        self._it = self._gen()
        self._peek = None
        self.skipped = 0

    def _gen(self):
        last = None
        try:
            header = self.time_source == 'header'
            for conn, t_recv, raw in self.reader.messages(connections=self.conns):
                msg = self.reader.deserialize(raw, conn.msgtype)
                rec = (_stamp_ns(msg) if header else int(t_recv),) + self._extract(msg)
                if last is not None and rec[0] < last:
                    self.skipped += 1     # stamp went backwards: not usable for a ZOH
                    continue
                last = rec[0]
                yield rec
        except BagError:
            raise
        except Exception as err:
            reason = ' '.join(str(err).split())[:300] or type(err).__name__
            hint = recovery_hint(self.path)
            raise BagError(f'{self.path}: corrupt or truncated bag while reading {self.topic}: '
                           f'{reason}' + (f'; {hint}' if hint else '')) from err

    def peek(self):
        if self._peek is None:
            self._peek = next(self._it, None)
        return self._peek

    def next(self):
        rec = self.peek()
        self._peek = None
        return rec

    def take_until(self, stamp_ns: int) -> list:
        """All further records with stamp <= stamp_ns."""
        out = []
        while True:
            rec = self.peek()
            if rec is None or rec[0] > stamp_ns:
                return out
            out.append(self.next())

    def chunks(self, n: int = CHUNK) -> Iterator[list]:
        buf = []
        while True:
            rec = self.next()
            if rec is None:
                break
            buf.append(rec)
            if len(buf) >= n:
                yield buf
                buf = []
        if buf:
            yield buf

    def close(self):
        try:
            self.reader.close()
        except Exception:
            pass


#: An interval between recorded setpoints longer than this many times the shortest one is a gap
#: in the record; along a path a force jump across a gap is not a step.
GAP_FACTOR = 1.5


class _SetpointTrack:
    """Setpoint records in a stream with segment detection.

    Held onto stamps: the force with its derivatives (:func:`metrics.hold_setpoint`), the segment
    id zero-order.
    """

    def __init__(self, stream: _Stream, t0_ns: int, step_threshold: float, opts: AnalysisOptions):
        self.stream = stream
        self.t0_ns = t0_ns
        self.thr = step_threshold
        self.opts = opts
        self.segments: List[Segment] = []
        # last (stamp, force, rate, accel, seg)
        self.carry: Optional[Tuple[int, float, float, float, int]] = None
        self._prev = None  # (stamp, force, rate, arc, accel)
        self._dt_min = math.inf   # shortest interval between setpoints seen [s]

    def _segment_of(self, rec) -> int:
        ns, force, rate, arc, accel = rec
        t = (ns - self.t0_ns) * 1e-9
        kind = None
        if self._prev is None:
            kind = 'start'
        else:
            pns, pf, prate, parc, paccel = self._prev
            dt = (ns - pns) * 1e-9
            if dt > 0.0:
                self._dt_min = min(self._dt_min, dt)   # the stream's period (gaps only add)
            predicted = pf + prate * dt + 0.5 * paccel * dt * dt
            if (parc == 0.0) != (arc == 0.0) or arc < parc:
                kind = 'path' if arc != 0.0 else 'hold'
            elif arc > parc and parc != 0.0 and dt > GAP_FACTOR * self._dt_min:
                # on along the path after a gap in the record: the force moved with the path,
                # however far it is from the prediction over the gap (a recorder starved of CPU
                # drops setpoints: one missing at the leading edge's 1000 N/s and 16000 N/s^2
                # is 1.8 N off the second-order prediction, gaps of 150 ms are tens of N)
                pass
            elif abs(force - predicted) > self.thr:
                kind = 'step'
        self._prev = rec
        if kind is not None:
            if self.segments:
                last = self.segments[-1]
                last.t_end = t
            self.segments.append(Segment(
                index=len(self.segments), kind=kind, t_start=t, reference=force,
                arc_length_start=arc,
                errors=MetricsAccumulator(settle_time=self.opts.settle_time,
                                          hf_cutoff_hz=self.opts.hf_cutoff_hz),
                command=MetricsAccumulator(hf_cutoff_hz=self.opts.hf_cutoff_hz)))
        self.segments[-1].arc_length_end = arc
        return len(self.segments) - 1

    def hold_onto(self, t_ns: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Hold the reference and the segment id onto sorted stamps; return the keep mask too.

        The reference is the setpoint force carried forward with its rate and acceleration for
        at most ``setpoint_hold_max`` (NaN where held from a setpoint with a non-finite field),
        the segment id is held zero-order.
        """
        recs = self.stream.take_until(int(t_ns[-1]))
        rows = [(r[0], r[1], r[2], r[4], self._segment_of(r)) for r in recs]
        if self.carry is not None:
            rows.insert(0, self.carry)
        if not rows:
            return np.zeros(0, bool), np.zeros(0), np.zeros(0, int)
        self.carry = rows[-1]
        ts = np.array([(r[0] - self.t0_ns) * 1e-9 for r in rows])
        vals = np.array([r[1:] for r in rows], float)
        tb = (t_ns - self.t0_ns) * 1e-9
        _, ref, _ = hold_setpoint(ts, vals[:, 0], vals[:, 1], vals[:, 2], tb, tb,
                                  hold_max=self.opts.setpoint_hold_max, non_finite='refuse')
        _, seg, _ = align_by_time(ts, vals[:, 3], tb, tb)
        keep = tb >= ts[0]
        return keep, ref, seg.astype(int)


def _decimator(count: int, max_points: int) -> int:
    return max(1, int(math.ceil(count / max_points))) if count else 1


# ----------------------------------------------------------------------------- analysis
def _missing_topics_error(path: Path, missing: Sequence[str], reader) -> BagError:
    have = ', '.join(sorted(reader.topics)) or '(none)'
    return BagError(f'{path}: bag lacks the needed topic(s) {", ".join(missing)}; '
                    f'topics in the bag: {have}')


def _skip_reason(probe, topic: str, msgtype: str) -> str:
    """Why a channel the analysis does not use is skipped (no definition is parsed)."""
    from rosbags.interfaces import MessageDefinitionFormat

    conns = [c for c in probe.connections if c.topic == topic]
    if is_service_event(topic, msgtype or ''):
        return 'service event channel, not used by the analysis (its definition is not parsed)'
    if conns and all(c.msgdef.format == MessageDefinitionFormat.NONE for c in conns):
        store = probe.default_typestore
        if store is None or msgtype not in store.fielddefs:
            return 'not used by the analysis; no message definition in the bag and unknown type'
    return 'not used by the analysis'


def analyze_bag(path, options: AnalysisOptions = AnalysisOptions(), typestore=None) -> BagAnalysis:
    """Analyse one bag.

    Parameters
    ----------
    path : path-like
        Bag directory or ``.mcap``/``.db3`` file.
    options : AnalysisOptions
        Settling window [s], high-pass cutoff [Hz], namespace, segment threshold [N].
    typestore : rosbags Typestore, optional
        Fallback types for bags without embedded definitions.

    Returns
    -------
    BagAnalysis

    Raises
    ------
    BagError
        Not a bag, corrupt/truncated, missing, empty or undecodable ``force``/``force_setpoint``.

    Notes
    -----
    Only the definitions of the topics used are parsed. The other channels, and optional
    topics that cannot be decoded or have another type, are listed in ``skipped_topics``
    with the reason.
    """
    path = Path(path)
    if typestore is None:
        try:
            typestore = make_typestore()
        except BagError:
            typestore = None
    probe = open_reader(path, typestore)
    try:
        names = {k: find_topic(probe, k, options.namespace)
                 for k in ('force', 'force_setpoint', 'valve_command', 'controller_state')}
        missing = [k for k in REQUIRED if names[k] is None]
        for k in missing:
            several = sorted(t for t in probe.topics if t.endswith('/' + k))
            if len(several) > 1:
                raise BagError(f'{path}: several topics match {k}: {", ".join(several)}; '
                               'choose one with --namespace')
        if missing:
            raise _missing_topics_error(path, missing, probe)
        types = {c.topic: c.msgtype for c in probe.connections}
        skipped: Dict[str, str] = {}
        for k, v in names.items():
            if v and types.get(v) != CONTRACT_TYPES[k]:
                if k in REQUIRED:
                    raise BagError(f'{path}: topic {v} has type {types.get(v)}, '
                                   f'expected {CONTRACT_TYPES[k]}')
                skipped[v] = (f'optional topic of type {types.get(v)}, expected '
                              f'{CONTRACT_TYPES[k]}')
                names[k] = None          # optional topic of another type: ignore it
        for k, v in names.items():
            problem = probe.decode_problem(types[v]) if v else None
            if problem is None:
                continue
            if k in REQUIRED:
                raise BagError(f'{path}: cannot decode topic {v} ({types[v]}): {problem}')
            skipped[v] = f'cannot decode: {problem}'
            names[k] = None
        used = {v for v in names.values() if v}
        msgcounts = {t: sum(c.msgcount for c in probe.connections if c.topic == t)
                     for t in probe.topics}
        skipped_topics = [
            {'topic': t, 'type': probe.topics[t].msgtype or '', 'messages': msgcounts[t],
             'reason': skipped.get(t) or _skip_reason(probe, t, probe.topics[t].msgtype)}
            for t in sorted(probe.topics) if t not in used]
        counts = {k: sum(c.msgcount for c in probe.connections if c.topic == v)
                  for k, v in names.items() if v}
        for k in REQUIRED:
            if counts[k] == 0:
                raise BagError(f'{path}: topic {names[k]} has no messages')
    finally:
        probe.close()

    opts = options
    force_s = _Stream(path, typestore, opts.time_source, names['force'],
                      lambda m: (float(m.wrench.force.z), str(m.header.frame_id)))
    first = force_s.peek()
    if first is None:
        raise BagError(f'{path}: topic {names["force"]} has no messages')
    t0 = first[0]
    frame = opts.force_frame if opts.force_frame is not None else first[2]
    other_frames: Dict[str, int] = {}
    streams = [force_s]
    try:
        sp_s = _Stream(path, typestore, opts.time_source, names['force_setpoint'],
                       lambda m: (float(m.force), float(m.force_rate),
                                  float(m.arc_length), float(m.force_accel)))
        streams.append(sp_s)
        track = _SetpointTrack(sp_s, t0, opts.step_threshold, opts)
        acc = MetricsAccumulator(settle_time=opts.settle_time, hf_cutoff_hz=opts.hf_cutoff_hz)
        stride = _decimator(force_s.count, opts.max_plot_points)
        ser_t, ser_y, ser_r = [], [], []
        k_global = 0
        t_last = float('nan')
        non_finite = 0
        for chunk in force_s.chunks():
            if any(c[2] != frame for c in chunk):     # another frame: counted, not mixed in
                for c in chunk:
                    if c[2] != frame:
                        other_frames[c[2]] = other_frames.get(c[2], 0) + 1
                chunk = [c for c in chunk if c[2] == frame]
                if not chunk:
                    continue
            t_ns = np.array([c[0] for c in chunk], dtype=np.int64)
            y = np.array([c[1] for c in chunk])
            ok = np.isfinite(y)
            if not ok.all():
                non_finite += int(np.count_nonzero(~ok))
                t_ns, y = t_ns[ok], y[ok]
                if t_ns.size == 0:
                    continue
            keep, r, seg = track.hold_onto(t_ns)
            if not keep.any():
                continue
            if opts.start is not None or opts.end is not None:
                window = opts.in_range((t_ns[keep] - t0) * 1e-9)
                r, seg = r[window], seg[window]
                keep[np.flatnonzero(keep)[~window]] = False
                if not keep.any():
                    continue
            t = (t_ns[keep] - t0) * 1e-9
            y = y[keep]
            r_ok = np.isfinite(r)
            if not r_ok.all():
                non_finite += int(np.count_nonzero(~r_ok))
                t, y, r, seg = t[r_ok], y[r_ok], r[r_ok], seg[r_ok]
                if t.size == 0:
                    continue
            acc.add(t, r, y)
            t_last = float(t[-1])
            for sid in np.unique(seg):
                sel = seg == sid
                track.segments[sid].errors.add(t[sel], r[sel], y[sel])
            idx = np.arange(k_global, k_global + t.size)
            pick = idx % stride == 0
            ser_t.append(t[pick])
            ser_y.append(y[pick])
            ser_r.append(r[pick])
            k_global += t.size
        if acc.samples == 0 and other_frames:
            raise BagError(f'{path}: no {names["force"]} sample in frame {frame!r} (other '
                           'frames: ' + ', '.join(f'{f!r}: {n}' for f, n in
                                                   sorted(other_frames.items())) + ')')
        if acc.samples == 0:
            raise BagError(f'{path}: no {names["force"]} sample at or after the first '
                           f'{names["force_setpoint"]} stamp')
        skipped = force_s.skipped + sp_s.skipped

        # command: valve_command, else controller_state
        cmd_acc = None
        ser_cmd_t, ser_cmd_u = [], []
        cmd_topic = names['valve_command'] or names['controller_state']
        if cmd_topic:
            if cmd_topic == names['valve_command']:
                ext = lambda m: (float(m.voltage), bool(m.limited))  # noqa: E731
            else:
                ext = lambda m: (float(m.command),  # noqa: E731
                                 bool(m.command != m.command_raw))
            cmd_s = _Stream(path, typestore, opts.time_source, cmd_topic, ext)
            streams.append(cmd_s)
            sp2 = _Stream(path, typestore, opts.time_source, names['force_setpoint'],
                          lambda m: (float(m.force), float(m.force_rate),
                                     float(m.arc_length), float(m.force_accel)))
            streams.append(sp2)
            track2 = _SetpointTrack(sp2, t0, opts.step_threshold, opts)
            cmd_acc = MetricsAccumulator(hf_cutoff_hz=opts.hf_cutoff_hz)
            cstride = _decimator(cmd_s.count, opts.max_plot_points)
            kc = 0
            for chunk in cmd_s.chunks():
                t_ns = np.array([c[0] for c in chunk], dtype=np.int64)
                u = np.array([c[1] for c in chunk])
                lim = np.array([c[2] for c in chunk], bool)
                tc = (t_ns - t0) * 1e-9
                z = np.zeros_like(tc)
                u_ok = np.isfinite(u) & opts.in_range(tc)
                if not u_ok.all():
                    non_finite += int(np.count_nonzero(~np.isfinite(u)))
                    tc, u, lim, t_ns, z = tc[u_ok], u[u_ok], lim[u_ok], t_ns[u_ok], z[u_ok]
                    if tc.size == 0:
                        continue
                cmd_acc.add(tc, z, z, u, lim)
                keep, _, seg = track2.hold_onto(t_ns)
                for sid in np.unique(seg):
                    if sid >= len(track.segments):   # setpoints after the last force sample
                        continue
                    sel = np.flatnonzero(keep)[seg == sid]
                    track.segments[sid].command.add(tc[sel], z[sel], z[sel], u[sel], lim[sel])
                idx = np.arange(kc, kc + tc.size)
                pick = idx % cstride == 0
                ser_cmd_t.append(tc[pick])
                ser_cmd_u.append(u[pick])
                kc += tc.size

        # controller_state series for plots
        controller = ''
        ser_cs = {'cs_t': [], 'cs_s': [], 'cs_f': [], 'cs_g': []}
        if names['controller_state']:
            cs = _Stream(path, typestore, opts.time_source, names['controller_state'],
                         lambda m: (float(m.sliding_variable), float(m.f_hat),
                                    float(m.g_hat), m.controller))
            streams.append(cs)
            sstride = _decimator(cs.count, opts.max_plot_points)
            kk = 0
            for chunk in cs.chunks():
                for c in chunk:
                    if kk % sstride == 0:
                        ser_cs['cs_t'].append((c[0] - t0) * 1e-9)
                        ser_cs['cs_s'].append(c[1])
                        ser_cs['cs_f'].append(c[2])
                        ser_cs['cs_g'].append(c[3])
                    kk += 1
                controller = chunk[-1][4] or controller
    finally:
        for s in streams:
            s.close()

    if track.segments:
        track.segments[-1].t_end = t_last
    segments = [s for s in track.segments if s.errors.samples]
    for i, s in enumerate(segments):
        s.index = i
    cmd_res = cmd_acc.result() if cmd_acc is not None and cmd_acc.samples else None
    series = {
        't': _cat(ser_t), 'force': _cat(ser_y), 'reference': _cat(ser_r),
        'cmd_t': _cat(ser_cmd_t), 'command': _cat(ser_cmd_u),
    }
    series.update({k: np.asarray(v, float) for k, v in ser_cs.items()})
    used = {k: v for k, v in names.items() if v}
    return BagAnalysis(path=str(path), metrics=combine_metrics(acc.result(), cmd_res),
                       segments=segments,
                       controller=controller, topics={v: types.get(v, '') for v in used.values()},
                       skipped_out_of_order=skipped, skipped_non_finite=non_finite,
                       series=series, skipped_topics=skipped_topics, force_frame=frame,
                       skipped_wrong_frame=int(sum(other_frames.values())),
                       other_frames=other_frames)


def _cat(parts) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0)


# ----------------------------------------------------------------------------- output
def _fmt(v, digits=3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return '-'
    if isinstance(v, int):
        return str(v)
    return f'{v:.{digits}f}'


TABLE_COLS = [('bag', 'path'), ('ctrl', 'controller'), ('T [s]', 'duration_s'), ('n', 'samples'),
              ('mean|e| [N]', 'mean_abs_error'), ('settled [N]', 'mean_abs_error_settled'),
              ('rms [N]', 'rms_error'), ('max [N]', 'max_abs_error'),
              ('TV [V/s]', 'chattering_tv'), ('HF [V]', 'chattering_hf_rms'),
              ('sat [-]', 'saturation_fraction')]
SEG_COLS = [('seg', 'index'), ('kind', 'kind'), ('t0 [s]', 't_start'), ('t1 [s]', 't_end'),
            ('ref [N]', 'reference'), ('mean|e| [N]', 'mean_abs_error'),
            ('settled [N]', 'mean_abs_error_settled'), ('rms [N]', 'rms_error'),
            ('max [N]', 'max_abs_error'), ('TV [V/s]', 'chattering_tv')]


def _rows(dicts, cols):
    return [[_fmt(d.get(k)) if not isinstance(d.get(k), str) else d.get(k) for _, k in cols]
            for d in dicts]


def format_table(results: Sequence[BagAnalysis]) -> str:
    """Plain-text table of the runs and their segments."""
    def table(head, rows):
        w = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h)
             for i, h in enumerate(head)]
        line = '  '.join(h.ljust(w[i]) for i, h in enumerate(head))
        out = [line, '  '.join('-' * x for x in w)]
        out += ['  '.join(r[i].rjust(w[i]) if i > 1 else r[i].ljust(w[i]) for i in range(len(head)))
                for r in rows]
        return '\n'.join(out)

    dicts = [r.to_dict() for r in results]
    text = [table([h for h, _ in TABLE_COLS], _rows(dicts, TABLE_COLS))]
    for d in dicts:
        if d['skipped_wrong_frame']:
            text.append(f"\n{d['path']}: {d['skipped_wrong_frame']} force sample(s) skipped, "
                        f"not in frame {d['force_frame']!r}: "
                        + ', '.join(f'{f!r}: {n}' for f, n in sorted(d['other_frames'].items())))
        if d['skipped_topics']:
            text.append(f"\nskipped channels of {d['path']}:")
            text.append(table(['topic', 'type', 'n', 'reason'],
                              [[t['topic'], t['type'], str(t['messages']), t['reason']]
                               for t in d['skipped_topics']]))
        if d['segments']:
            text.append(f"\nsegments of {d['path']}:")
            text.append(table([h for h, _ in SEG_COLS], _rows(d['segments'], SEG_COLS)))
    return '\n'.join(text)


def make_figures(results: Sequence[BagAnalysis]) -> Dict[str, bytes]:
    """PNG images (name -> bytes): bags side by side, one column each."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    n = len(results)
    out: Dict[str, bytes] = {}

    def fig_for(name, rows=1):
        fig, axes = plt.subplots(rows, n, figsize=(4.5 * n + 1, 3.0 * rows + 0.6), squeeze=False,
                                 sharex='col')
        return fig, axes

    def save(name, fig):
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format='png', dpi=90)
        plt.close(fig)
        out[name] = buf.getvalue()

    def title(ax, r):
        ax.set_title(f'{Path(r.path).name}' + (f' ({r.controller})' if r.controller else ''),
                     fontsize=9)

    def empty(ax, what):
        ax.text(0.5, 0.5, f'no {what}', ha='center', va='center', transform=ax.transAxes)

    fig, axes = fig_for('reference_force')
    for j, r in enumerate(results):
        ax = axes[0, j]
        s = r.series
        ax.plot(s['t'], s['reference'], 'k--', lw=1, label='reference')
        ax.plot(s['t'], s['force'], lw=0.8, label='force')
        ax.set_xlabel('t [s]')
        ax.set_ylabel('force [N]')
        title(ax, r)
        ax.legend(fontsize=7)
    save('reference_force', fig)

    fig, axes = fig_for('error')
    for j, r in enumerate(results):
        ax = axes[0, j]
        s = r.series
        ax.plot(s['t'], s['force'] - s['reference'], lw=0.8)
        ax.axhline(0, color='k', lw=0.5)
        ax.set_xlabel('t [s]')
        ax.set_ylabel('e = F - r [N]')
        title(ax, r)
    save('error', fig)

    fig, axes = fig_for('valve_command')
    for j, r in enumerate(results):
        ax = axes[0, j]
        s = r.series
        if s['command'].size:
            ax.plot(s['cmd_t'], s['command'], lw=0.6)
        else:
            empty(ax, 'valve command')
        ax.set_xlabel('t [s]')
        ax.set_ylabel('u [V]')
        title(ax, r)
    save('valve_command', fig)

    fig, axes = fig_for('sliding_variable')
    for j, r in enumerate(results):
        ax = axes[0, j]
        s = r.series
        if s['cs_s'].size and np.isfinite(s['cs_s']).any():
            ax.plot(s['cs_t'], s['cs_s'], lw=0.6)
        else:
            empty(ax, 'sliding variable')
        ax.set_xlabel('t [s]')
        ax.set_ylabel('s [N/s]')
        title(ax, r)
    save('sliding_variable', fig)

    fig, axes = fig_for('fuzzy_estimates', rows=2)
    for j, r in enumerate(results):
        s = r.series
        for i, (key, lab) in enumerate((('cs_f', 'f_hat [N/s^2]'), ('cs_g', 'g_hat [N/(s^2 V)]'))):
            ax = axes[i, j]
            if s[key].size and np.isfinite(s[key]).any():
                ax.plot(s['cs_t'], s[key], lw=0.6)
            else:
                empty(ax, lab.split()[0])
            ax.set_ylabel(lab)
            if i == 0:
                title(ax, r)
        axes[1, j].set_xlabel('t [s]')
    save('fuzzy_estimates', fig)
    return out


def html_head(title: str) -> str:
    """Return the opening of a self-contained HTML report page (charset, title, style)."""
    return ('<!DOCTYPE html><html><head><meta charset="utf-8">'
            f'<title>{html.escape(title)}</title>'
            '<style>body{font-family:sans-serif;margin:1em}table{border-collapse:collapse;'
            'margin:.5em 0}td,th{border:1px solid #bbb;padding:2px 6px;font-size:12px}'
            'img{max-width:100%}</style></head><body>')


def html_images(images: Dict[str, bytes]) -> List[str]:
    """Return one heading and one inline (base64) PNG per figure, in order."""
    return [f'<h2>{html.escape(name.replace("_", " "))}</h2>'
            f'<img alt="{html.escape(name)}" src="data:image/png;base64,'
            f'{base64.b64encode(png).decode("ascii")}">' for name, png in images.items()]


def make_report(results: Sequence[BagAnalysis], images: Dict[str, bytes]) -> str:
    """One self-contained HTML page: the tables and the images (base64)."""
    def table(cols, dicts):
        head = ''.join(f'<th>{html.escape(h)}</th>' for h, _ in cols)
        body = ''.join('<tr>' + ''.join(f'<td>{html.escape(c)}</td>' for c in row) + '</tr>'
                       for row in _rows(dicts, cols))
        return f'<table><tr>{head}</tr>{body}</table>'

    dicts = [r.to_dict() for r in results]
    parts = [html_head('flap-force bag report'),
             '<h1>Force tracking report</h1>', table(TABLE_COLS, dicts),
             '<p>mean|e|: mean absolute tracking error over the run (transient included); '
             'settled: after the settling window; TV: total variation of the valve command per '
             'second; HF: RMS of the command above the high-pass cutoff; sat: share of limited '
             'commands.</p>']
    for d in dicts:
        if d['segments']:
            parts.append(f'<h2>Segments of {html.escape(d["path"])}</h2>')
            parts.append(table(SEG_COLS, d['segments']))
    parts += html_images(images)
    parts.append('</body></html>')
    return '\n'.join(parts)


# ----------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='analyze_bag',
        description='Force-tracking metrics, segments, plots and report from rosbag2 bags '
                    '(mcap or sqlite3).')
    p.add_argument('bags', nargs='+', help='bag directories or .mcap/.db3 files')
    p.add_argument('--json', metavar='FILE', help='write the results as JSON')
    p.add_argument('--plots', metavar='DIR', help='write PNG plots into DIR')
    p.add_argument('--report', metavar='FILE', help='write one self-contained HTML report')
    p.add_argument('--settle-time', type=float, default=0.5,
                   help='settling window excluded from the settled error [s] (default 0.5)')
    p.add_argument('--hf-cutoff', type=float, default=10.0,
                   help='high-pass corner of the chattering RMS [Hz] (default 10)')
    p.add_argument('--namespace', default='', help='namespace of the contract topics')
    p.add_argument('--step-threshold', type=float, default=1.0,
                   help='setpoint jump that starts a new segment [N] (default 1)')
    p.add_argument('--max-plot-points', type=int, default=20000,
                   help='samples kept per plotted series (default 20000)')
    p.add_argument('--time-source', choices=('header', 'receive'), default='header',
                   help="time base: messages' header.stamp (default) or the bag's receive time")
    p.add_argument('--start', type=float, default=None,
                   help='analyse from this time on [s, from the first force sample]')
    p.add_argument('--end', type=float, default=None,
                   help='analyse up to this time [s, from the first force sample]')
    p.add_argument('--setpoint-hold-max', type=float, default=SETPOINT_HOLD_MAX, metavar='S',
                   help='longest time a setpoint is carried forward onto the force stamps with '
                        "its rate and acceleration [s] (default {:g}, the controller's "
                        'setpoint_hold_max; 0: zero-order hold)'.format(SETPOINT_HOLD_MAX))
    p.add_argument('--force-frame', default=None, metavar='FRAME',
                   help='header.frame_id of the force samples; samples in another frame are '
                        'skipped and counted (default: the frame of the first force sample)')
    p.add_argument('-q', '--quiet', action='store_true', help='do not print the table')
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point; returns the exit status (0 ok, 2 bad input)."""
    args = build_parser().parse_args(argv)
    try:
        opts = AnalysisOptions(settle_time=args.settle_time, hf_cutoff_hz=args.hf_cutoff,
                               namespace=args.namespace, step_threshold=args.step_threshold,
                               max_plot_points=args.max_plot_points,
                               time_source=args.time_source, start=args.start, end=args.end,
                               force_frame=args.force_frame,
                               setpoint_hold_max=args.setpoint_hold_max)
    except ValueError as err:
        print(f'analyze_bag: {err}', file=sys.stderr)
        return 2
    results = []
    try:
        for b in args.bags:
            results.append(analyze_bag(b, opts))
    except BagError as err:
        print(f'analyze_bag: {" ".join(str(err).split())}', file=sys.stderr)
        return 2
    except Exception as err:  # a bag that decodes into nonsense: still one line, status 2
        reason = ' '.join(str(err).split()) or type(err).__name__
        print(f'analyze_bag: {b}: cannot analyse bag: {reason}', file=sys.stderr)
        return 2
    try:
        if not args.quiet:
            print(format_table(results))
        if args.json:
            Path(args.json).write_text(json.dumps({'bags': [r.to_dict() for r in results]},
                                                  indent=2, allow_nan=False) + '\n')
        images = make_figures(results) if (args.plots or args.report) else {}
        if args.plots:
            d = Path(args.plots)
            d.mkdir(parents=True, exist_ok=True)
            for name, png in images.items():
                (d / f'{name}.png').write_bytes(png)
        if args.report:
            Path(args.report).write_text(make_report(results, images), encoding='utf-8')
    except OSError as err:
        print(f'analyze_bag: cannot write output: {err}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
