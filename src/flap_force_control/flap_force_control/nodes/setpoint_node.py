"""``setpoint_generator`` node: the desired polishing force, published as ``force_setpoint``.

Only the ROS side: it declares the parameters (:data:`SPECS`), turns their values into the runner's
objects with :func:`~flap_force_control.setpoint_runner.build`, steps the ROS-free
:class:`~flap_force_control.setpoint_runner.SetpointRunner` on a timer, converts ``joint_states``
to a position [m] and the setpoint to a ``ForceSetpoint`` message, and reports on ``/diagnostics``.
The clock, the path progress, the end of the path and the reference filter live in
:mod:`flap_force_control.setpoint_runner`; profiles, strategies, limits and the path geometry in
:mod:`flap_force_control.setpoint` and :mod:`flap_force_control.path`.

``/diagnostics`` (about 1 Hz, and at once on a refused path, on path completion and on faults)
carries ``mode``, ``progress`` (arc length / path length, in [0, 1]; 0 outside path mode),
``path_complete`` (``'true'`` once a full pass of the path is done since the last restart),
``passes``, and the limit activity since the previous report (``force_limited``, ``rate_limited``,
``accel_limited``).
"""
from __future__ import annotations

import math
import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import JointState

from flap_force_common import ros as rc
from flap_force_control.path import MM
from flap_force_control.setpoint_runner import (  # noqa: F401  (re-exported: param_docs, tests)
    SPECS,
    SPECS_BY_NAME,
    Build,
    GeneratorConfig,
    LimitActivity,
    SetpointRunner,
    build,
    sample_path_file,
)
from flap_force_msgs.msg import ForceSetpoint


# ------------------------------------------------------------------------------------------------
# node
# ------------------------------------------------------------------------------------------------
class SetpointGenerator(Node):
    """Publishes ``force_setpoint`` at ``rate`` from a profile or along a CNC path.

    Topics: publishes ``force_setpoint`` (ForceSetpoint, SETPOINT_QOS) and ``/diagnostics``;
    subscribes ``joint_states`` (JointState, CNC X/Y/Z in m, used with
    ``progress_source = joint_states``). Parameters: :data:`SPECS`. Keyword arguments go to
    ``rclpy.node.Node`` (``context``, ``parameter_overrides``, ...).

    Raises
    ------
    ValueError
        At start-up, for a refused parameter value or a malformed path file.
    """

    def __init__(self, **kwargs):
        super().__init__('setpoint_generator', **kwargs)
        self.values = rc.declare(self, SPECS)
        self.build = build(self.values)  # ValueError (PathFileError names file:line) -> exit 2
        self.runner = SetpointRunner(self.build.config, self.build.profiles,
                                     self.build.path_setpoint)
        self.runner.restart(self._now())
        self._pending = None
        self.refused = ''          # reason of the last refused runtime change
        self._warned_feasibility = None  # (path setpoint, feed override) last warned about
        self.joint_warning = ''    # what is wrong with joint_states, if anything
        self.joint_messages = 0
        self.published = 0
        self.fault = ''
        self._reported_complete = False
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)

        self.pub = self.create_publisher(ForceSetpoint, 'force_setpoint', rc.SETPOINT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', rc.DIAGNOSTICS_QOS)
        self.create_subscription(JointState, 'joint_states', self._on_joints, 10)
        self._waiting_for_subscribers = self.values['wait_for_subscribers'] > 0
        self.timer = self.create_timer(1.0 / self.values['rate'], self._tick)
        self.diag_timer = self.create_timer(self.values['diagnostics_period'], self._diagnostics)
        self.get_logger().info(
            f'mode {self.values["mode"]}, path {self.build.path_file} '
            f'({self.build.path.length / MM:.2f} mm), strategy {self.values["strategy"]}, '
            f'{self.values["rate"]:g} Hz')

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # parameters --------------------------------------------------------------------------------
    def _on_set(self, params):
        changed, reason = rc.changed_values(SPECS_BY_NAME, params)
        if reason:
            return rc.result(reason)
        candidate = {**self.values, **changed}
        try:
            new = build(candidate, self.build)
        except ValueError as exc:
            reason = str(exc)
            self.refused = reason
            self.get_logger().warning(f'parameter change refused: {reason}')
            self._diagnostics(extra_message=f'refused: {reason}')
            return rc.result(reason)
        self._pending = (candidate, new)
        return rc.result(None)

    def _post_set(self, params):
        changed, _ = rc.changed_values(SPECS_BY_NAME, params)
        if not changed or self._pending is None:
            return
        candidate, new = self._pending
        self._pending = None
        keys = set(changed)
        self.values = candidate
        self.build = new
        restart_at = self._now() if 'mode' in keys else None
        restart_path = bool(keys & {'path_file', 'progress_source'})
        self.runner.reconfigure(new.config, new.profiles, new.path_setpoint, restart_at=restart_at,
                                restart_path=restart_path)
        if restart_at is not None or restart_path:
            self._reported_complete = False
        if keys & {'joint_x', 'joint_y', 'joint_z'}:
            self.joint_warning = ''

    # inputs ------------------------------------------------------------------------------------
    def _on_joints(self, msg: JointState):
        self.joint_messages += 1
        names = [self.values['joint_x'], self.values['joint_y'], self.values['joint_z']]
        try:
            idx = [msg.name.index(n) for n in names]
            xyz = [msg.position[i] for i in idx]
        except (ValueError, IndexError):
            warning = (f'joint_states lacks a position for {", ".join(names)} '
                       f'(has {", ".join(msg.name) or "no names"})')
            if warning != self.joint_warning:
                self.joint_warning = warning
                if self.values['progress_source'] == 'joint_states':
                    self._diagnostics()
            return
        if not all(math.isfinite(p) for p in xyz):
            self.joint_warning = 'joint_states position not finite'
            return
        self.joint_warning = ''
        self.runner.set_position(np.subtract(xyz, self.values['joint_origin']))

    # output ------------------------------------------------------------------------------------
    def _tick(self):
        now = self.get_clock().now()
        if self._waiting_for_subscribers:
            if self.pub.get_subscription_count() < self.values['wait_for_subscribers']:
                self.runner.restart(now.nanoseconds * 1e-9)   # hold the profile at its start
            else:
                self._waiting_for_subscribers = False
                self.get_logger().info(
                    f'{self.pub.get_subscription_count()} subscriber(s) matched: profile starts')
        try:
            sample, _ = self.runner.step(now.nanoseconds * 1e-9)
            values = (float(sample.force), float(sample.force_rate), float(sample.force_accel))
            if not all(math.isfinite(x) for x in values):
                raise ValueError(f'non-finite setpoint {values}')
        except (ValueError, FloatingPointError) as exc:
            if not self.fault:
                self.fault = str(exc)
                self._diagnostics()
            return  # keep the last published setpoint (transient local) rather than a bad one
        self.fault = ''
        msg = ForceSetpoint()
        msg.header.stamp = now.to_msg()
        msg.header.frame_id = self.values['frame_id']
        msg.force, msg.force_rate, msg.force_accel = values
        msg.arc_length = float(sample.arc_length_mm)
        msg.curvature_radius = float(sample.curvature_radius_mm)
        self.pub.publish(msg)
        self.published += 1
        if self.runner.path_complete and not self._reported_complete:
            self._reported_complete = True
            self._diagnostics()

    def _diagnostics(self, extra_message: str = ''):
        r, v = self.runner, self.values
        act, r.activity = r.activity, LimitActivity()
        in_path = v['mode'] == 'path'
        level, notes = rc.OK, []
        if self.fault:
            level = rc.ERROR
            notes.append(f'fault: {self.fault}')
        joint_mode = in_path and v['progress_source'] == 'joint_states'
        if joint_mode:
            if self.joint_warning:
                level = max(level, rc.WARN)
                notes.append(self.joint_warning)
            elif r.position is None:
                level = max(level, rc.WARN)
                notes.append('waiting for joint_states')
            elif math.isfinite(r.path_distance) and r.path_distance > v['max_path_distance']:
                level = max(level, rc.WARN)
                notes.append(f'CNC position {r.path_distance / MM:.2f} mm off the path')
        if extra_message:
            level = max(level, rc.WARN)
            notes.append(extra_message)
        feas = r.ps.feasibility(float(v['feed_override'])) if in_path else {}
        if feas and not feas['path_feasible']:
            # the path asks more than the actuator gives: say so, and what would do
            level = max(level, rc.WARN)
            notes.append(f'path asks more than the actuator gives (shaped force up to '
                         f'{feas["shaping_max_deviation"]:.1f} N off the target at '
                         f'{feas["shaping_deviation_at_mm"]:.1f} mm): feed_override_needed '
                         f'{feas["feed_override_needed"]:.3g}')
            key = (id(r.ps), float(v['feed_override']))
            if key != self._warned_feasibility:
                self._warned_feasibility = key
                self.get_logger().warning(notes[-1])
        limited = [n for n, on in (('force', act.force), ('rate', act.rate), ('accel', act.accel))
                   if on]
        last = r.last
        if in_path:
            head = (f'path {100 * r.progress:.1f} %' + (' complete' if r.path_complete else '')
                    + f', pass {r.passes}')
        else:
            head = f'{v["mode"]} profile'
        if last is not None:
            head += f', {float(last.force):.2f} N'
        if limited:
            head += ' (' + ', '.join(limited) + ' limited)'
        message = '; '.join([head] + notes)
        values = {
            'mode': v['mode'],
            'progress_source': v['progress_source'],
            'strategy': v['strategy'],
            'at_end': v['at_end'],
            'progress': r.progress,
            'path_complete': 'true' if r.path_complete else 'false',
            'passes': r.passes if in_path else 0,
            'arc_length_mm': r.s / MM if in_path else 0.0,
            'path_length_mm': r.path.length / MM,
            'path_file': self.build.path_file,
            'force': math.nan if last is None else float(last.force),
            'force_rate': math.nan if last is None else float(last.force_rate),
            'force_accel': math.nan if last is None else float(last.force_accel),
            'force_limited': 'true' if act.force else 'false',
            'rate_limited': 'true' if act.rate else 'false',
            'accel_limited': 'true' if act.accel else 'false',
            'published': self.published,
            'joint_states_received': self.joint_messages,
            'path_distance_mm': r.path_distance / MM,
            'last_refused': self.refused,
            'shaping': v['shaping'],
            'path_feasible': ('true' if feas.get('path_feasible') else 'false') if feas else '',
            'feed_override_needed': feas.get('feed_override_needed', math.nan),
            'shaping_max_deviation': feas.get('shaping_max_deviation', math.nan),
        }
        self.diag_pub.publish(rc.diagnostic_array(self, [
            rc.status(f'{self.get_name()}: setpoint', level, message,
                      hardware_id=self.get_namespace(), values=values)]))


def main(args=None):
    """Run the console script ``setpoint_generator``.

    Exit 0, or 2 when the start-up parameters are refused.
    """
    sys.exit(rc.main_with_executor('setpoint_generator', lambda: SetpointGenerator(), args=args,
                                   specs=SPECS, description=__doc__))


if __name__ == '__main__':
    main()
