"""``metrics`` node: windowed force-tracking quality, published as TrackingMetrics and /diagnostics.

A thin wrapper over :class:`flap_force_control.metrics.WindowedMetrics`, the same code the offline
tools (``reproduce_paper``, ``analyze_bag``) use, so live and offline figures agree.

Samples come from ``controller_state`` (reference, measured force, command before and after
limiting, one sample per control period) when ``source`` is ``controller_state`` (default). With
``source`` = ``force`` the window holds the ``force`` samples, and at each publication
``force_setpoint`` is held onto their stamps with :func:`~flap_force_control.metrics.hold_setpoint`,
the function ``analyze_bag`` uses, over every setpoint received so far: each setpoint carried
forward with its ``force_rate`` and ``force_accel`` for at most ``setpoint_hold_max`` (default the
controller's, 0.02 s), as the controller carries it between messages (0: held zero-order until the
next one, the former measure, which on a fast ramp adds up to rate x setpoint period to the error).
A setpoint with a non-finite field gives the force samples it holds onto no reference (the
controller refuses it): they are left out. Chattering and saturation come from ``valve_command`` on
its own stamps (a second window of the same length, combined with
:func:`~flap_force_control.metrics.combine_metrics` exactly as ``analyze_bag`` does). Aligning at
publication rather than on arrival keeps the live figures those of the offline analysis when
setpoints arrive late or out of turn (a reliable sample repaired after the writer's heartbeat, or an
executor that hands over a burst of force samples first). Use this with a controller that publishes
no state, or to compare with a recorded bag.
"""
from __future__ import annotations

import collections
import math
import sys
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy

from flap_force_common import ros as rc
from flap_force_common.config import ConfigMixin
from flap_force_common.params import ParamSpec, config_from_values
from flap_force_control.metrics import (
    WindowedMetrics,
    combine_metrics,
    hold_setpoint,
    tracking_metrics,
)
from flap_force_control.supervisor import LoopConfig
from flap_force_msgs.msg import ControllerState, ForceSetpoint, TrackingMetrics, ValveCommand


def check_thresholds(values) -> str | None:
    """Cross-field rule: the ERROR threshold of the mean error must not be below the WARN one."""
    if values['mean_abs_error_error'] < values['mean_abs_error_warn']:
        return (f"mean_abs_error_error ({values['mean_abs_error_error']} N) must be >= "
                f"mean_abs_error_warn ({values['mean_abs_error_warn']} N)")
    return None


@dataclass(frozen=True)
class MetricsNodeConfig(ConfigMixin):
    """Settings of the metrics node (the home of its parameter defaults; SI units).

    ``window`` and ``publish_period`` [s], ``hf_cutoff`` [Hz], ``mean_abs_error_warn`` and
    ``mean_abs_error_error`` [N], ``chattering_tv_warn`` [V/s], ``saturation_warn`` [-] (share of
    limited commands), ``min_samples`` [-], ``setpoint_hold_max`` [s] (default the controller's
    ``LoopConfig.setpoint_hold_max``); see :data:`SPECS` for each one's meaning and range.
    """

    source: str = 'controller_state'
    window: float = 2.0                  # [s]
    publish_period: float = 0.5          # [s]
    hf_cutoff: float = 10.0              # [Hz]
    mean_abs_error_warn: float = 2.0     # [N]
    mean_abs_error_error: float = 10.0   # [N]
    chattering_tv_warn: float = 500.0    # [V/s]
    saturation_warn: float = 0.2         # [-]
    min_samples: int = 10                # [-]
    setpoint_hold_max: float = LoopConfig.setpoint_hold_max   # [s]

    _prefix_reason = False

    def validate(self) -> str | None:
        """Return None when usable, else the reason why not."""
        return check_thresholds(self.to_dict())


def _spec(name, description, unit='', lo=None, hi=None, **kw):
    return ParamSpec(name, None, description, unit, lo, hi, **kw).with_default_from(
        MetricsNodeConfig())


SPECS = [
    _spec('source', 'Where samples come from: controller_state (one per '
          'control period) or force (force stamps with the setpoint held by stamp; chattering '
          'from valve_command on its own stamps, as analyze_bag).', choices=(
              'controller_state', 'force'), read_only=True),
    _spec('window', 'Length of the sliding window.', 's', 0.05, 600.0),
    _spec('publish_period', 'Period of the metrics and /diagnostics output.', 's', 0.01, 60.0),
    _spec('hf_cutoff', 'Corner of the high-pass filter for the chattering RMS.', 'Hz', 0.1, 1000.0),
    _spec('mean_abs_error_warn', 'Mean |e| over the window above which /diagnostics warns.',
          'N', 0.0, 1000.0),
    _spec('mean_abs_error_error', 'Mean |e| over the window above which /diagnostics reports '
          'ERROR.', 'N', 0.0, 1000.0),
    _spec('chattering_tv_warn', 'Valve-command total variation per second above which '
          '/diagnostics warns.', 'V/s', 0.0, 1e6),
    _spec('saturation_warn', 'Share of limited commands above which /diagnostics warns.', '-',
          0.0, 1.0),
    _spec('min_samples', 'Fewest samples in the window for a published figure.', '-', 2, 10**7),
    _spec('setpoint_hold_max', 'Source force: longest time a setpoint is carried forward onto the '
          'force stamps with its rate and acceleration, as the controller carries it (set it to '
          "the controller's setpoint_hold_max; 0: held zero-order until the next setpoint).", 's',
          0.0, 1.0),
]
SPECS_BY_NAME = {s.name: s for s in SPECS}

#: Setpoints: reliable and transient local like their publisher, but every one kept (depth 1 would
#: drop one of two that arrive before the callback runs, and the hold by stamp would use an older
#: one).
SETPOINT_INPUT_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=200,
                                reliability=QoSReliabilityPolicy.RELIABLE,
                                durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)

#: Setpoints older than the window plus this margin are dropped (source ``force``), except the
#: latest one at or before the window's first force sample, which holds onto it [s].
SETPOINT_KEEP_MARGIN = 1.0

#: Inputs: best effort like the sensor streams (matches their publishers), but a deep queue, because
#: the metrics want every sample and may fall behind for a moment while computing a window.
INPUT_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=1000,
                       reliability=QoSReliabilityPolicy.BEST_EFFORT,
                       durability=QoSDurabilityPolicy.VOLATILE)


class MetricsNode(Node):
    """Sliding-window tracking metrics of the force loop."""

    def __init__(self, **kwargs):
        super().__init__('metrics', **kwargs)
        self.values = rc.declare(self, SPECS)
        # ValueError: refused
        self.config = config_from_values(MetricsNodeConfig, self.values, SPECS)
        self.window = self._make_window(self.values)
        # source force: the valve commands on their own stamps (chattering, saturation)
        self.command_window = self._make_window(self.values)
        self._last_command_t = -math.inf
        self.safe_state_events = 0
        self._in_safe_state = False
        self._last_sample_t = -math.inf
        # (stamp [s], force [N], rate [N/s], accel [N/s^2]) of the setpoints (source force)
        self._sp_hist = collections.deque()
        self.last_result = None
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)

        self.pub = self.create_publisher(TrackingMetrics, 'metrics', rc.METRICS_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', rc.DIAGNOSTICS_QOS)
        if self.values['source'] == 'controller_state':
            self.create_subscription(ControllerState, 'controller_state', self._on_state,
                                     INPUT_QOS)
        else:
            self.create_subscription(WrenchStamped, 'force', self._on_force, INPUT_QOS)
            self.create_subscription(ForceSetpoint, 'force_setpoint', self._on_setpoint,
                                     SETPOINT_INPUT_QOS)
            self.create_subscription(ValveCommand, 'valve_command', self._on_command, INPUT_QOS)
        self.timer = self.create_timer(self.values['publish_period'], self._publish)

    # parameters ------------------------------------------------------------------------------
    def _make_window(self, values) -> WindowedMetrics:
        return WindowedMetrics(values['window'], hf_cutoff_hz=values['hf_cutoff'])

    def _on_set(self, params):
        changed, reason = rc.changed_values(SPECS_BY_NAME, params)
        if reason:
            return rc.result(reason)
        candidate = {**self.values, **changed}
        try:
            config_from_values(MetricsNodeConfig, candidate, SPECS)
            self._make_window(candidate)
        except ValueError as exc:
            reason = str(exc)
        return rc.result(reason)

    def _post_set(self, params):
        changed, _ = rc.changed_values(SPECS_BY_NAME, params)
        old = dict(self.values)
        self.values.update(changed)
        self.config = config_from_values(MetricsNodeConfig, self.values, SPECS)
        if (self.values['window'], self.values['hf_cutoff']) != (old['window'], old['hf_cutoff']):
            self.window = self._make_window(self.values)
            self.command_window = self._make_window(self.values)
        if self.values['publish_period'] != old['publish_period']:
            self.timer.cancel()
            self.destroy_timer(self.timer)
            self.timer = self.create_timer(self.values['publish_period'], self._publish)

    # inputs ----------------------------------------------------------------------------------
    def _add(self, t, r, y, u, limited, safe):
        if safe and not self._in_safe_state:
            self.safe_state_events += 1
        self._in_safe_state = safe
        if t <= self._last_sample_t or not all(math.isfinite(v) for v in (t, r, y)):
            # repeated, out-of-order or faulty sample: the controller's diagnostics report faults
            return
        self._last_sample_t = t
        self.window.add(t, r, y, u if math.isfinite(u) else None, limited)

    def _on_state(self, msg: ControllerState):
        self._add(rc.stamp_to_sec(msg.header.stamp), msg.reference, msg.measured, msg.command,
                  msg.command != msg.command_raw, msg.safe_state)

    def _on_setpoint(self, msg: ForceSetpoint):
        t = rc.stamp_to_sec(msg.header.stamp)
        if not math.isfinite(t):
            return
        self._sp_hist.append((t, msg.force, msg.force_rate, msg.force_accel))
        keep_after = t - self.values['window'] - SETPOINT_KEEP_MARGIN
        while len(self._sp_hist) >= 2 and self._sp_hist[1][0] <= keep_after:
            self._sp_hist.popleft()

    def _on_command(self, msg: ValveCommand):
        t = rc.stamp_to_sec(msg.header.stamp)
        if t > self._last_command_t and math.isfinite(msg.voltage):
            self._last_command_t = t
            self.command_window.add(t, 0.0, 0.0, msg.voltage, msg.limited)
        if msg.safe_state and not self._in_safe_state:
            self.safe_state_events += 1
        self._in_safe_state = msg.safe_state

    def _on_force(self, msg: WrenchStamped):
        t = rc.stamp_to_sec(msg.header.stamp)
        y = msg.wrench.force.z
        if t > self._last_sample_t and math.isfinite(t) and math.isfinite(y):
            self._last_sample_t = t
            self.window.add(t, 0.0, y)   # the reference is held onto it when a window is computed

    # output ----------------------------------------------------------------------------------
    def _result(self):
        """Compute the window's metrics, or None below ``min_samples``.

        With ``source`` = ``force`` the setpoints are held onto the force stamps now (with their
        derivatives, for at most ``setpoint_hold_max``; samples held from a setpoint with a
        non-finite field have no reference and are left out), and chattering and saturation come
        from the command window (its own stamps), as offline.
        """
        if self.values['source'] != 'force':
            if len(self.window) < self.values['min_samples']:
                return None
            return self.window.compute()
        if len(self.window) < self.values['min_samples'] or not self._sp_hist:
            return None
        t, _, y, _, _ = self.window.arrays()
        sp = np.array(self._sp_hist)
        if np.any(np.diff(sp[:, 0]) < 0):   # several setpoint publishers: order by stamp
            sp = sp[np.argsort(sp[:, 0], kind='stable')]
        tk, r, yk = hold_setpoint(sp[:, 0], sp[:, 1], sp[:, 2], sp[:, 3], t, y,
                                  hold_max=self.values['setpoint_hold_max'], non_finite='refuse')
        ok = np.isfinite(r)
        if not ok.all():   # a refused setpoint (non-finite field): no reference, as the controller
            tk, r, yk = tk[ok], r[ok], yk[ok]
        if tk.size < self.values['min_samples']:
            return None
        res = tracking_metrics(tk, r, yk, settle_time=self.window.settle_time,
                               hf_cutoff_hz=self.window.hf_cutoff_hz)
        return combine_metrics(res, self.command_window.compute()
                               if len(self.command_window) else None)

    def _publish(self):
        res = self._result()
        self.last_result = res
        values = {'samples': 0 if res is None else res.samples,
                  'safe_state_events': self.safe_state_events, 'source': self.values['source']}
        if res is None:
            level, message = rc.STALE, 'waiting for samples'
        else:
            msg = TrackingMetrics()
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.window = self.values['window']
            msg.samples = res.samples
            msg.mean_abs_error = res.mean_abs_error
            msg.rms_error = res.rms_error
            msg.max_abs_error = res.max_abs_error
            msg.chattering_tv = res.chattering_tv
            msg.chattering_hf_rms = res.chattering_hf_rms
            msg.saturation_fraction = res.saturation_fraction
            self.pub.publish(msg)
            values.update(res.to_dict())
            level, message = self._grade(res)
        self.diag_pub.publish(rc.diagnostic_array(self, [
            rc.status(f'{self.get_name()}: force tracking', level, message,
                      hardware_id=self.get_namespace(), values=values)]))

    def _grade(self, res):
        v = self.values
        problems = []
        level = rc.OK
        if res.mean_abs_error > v['mean_abs_error_error']:
            level = rc.ERROR
            problems.append(f'mean |e| {res.mean_abs_error:.2f} N > {v["mean_abs_error_error"]} N')
        elif res.mean_abs_error > v['mean_abs_error_warn']:
            level = rc.WARN
            problems.append(f'mean |e| {res.mean_abs_error:.2f} N > {v["mean_abs_error_warn"]} N')
        if math.isfinite(res.chattering_tv) and res.chattering_tv > v['chattering_tv_warn']:
            level = max(level, rc.WARN)
            problems.append(f'chattering {res.chattering_tv:.0f} V/s > '
                            f'{v["chattering_tv_warn"]} V/s')
        if (math.isfinite(res.saturation_fraction)
                and res.saturation_fraction > v['saturation_warn']):
            level = max(level, rc.WARN)
            problems.append(f'saturated {100 * res.saturation_fraction:.0f} % of the window')
        if not problems:
            return level, f'mean |e| {res.mean_abs_error:.3f} N over {v["window"]} s'
        return level, '; '.join(problems)


def main(args=None):
    sys.exit(rc.main_with_executor('metrics', lambda: MetricsNode(), args=args, specs=SPECS,
                                   description=__doc__))


if __name__ == '__main__':
    main()
