"""``controller`` node: the polishing-force loop (AFSMC, PID, SMC sgn, SMC sat) with its safety layer.

A thin wrapper: the control laws live in :mod:`flap_force_control.controllers`, the fault detection,
stamp checks and soft-touch sequencing in :mod:`flap_force_control.supervisor`, the timing
statistics in :mod:`flap_force_control.latency`; this node converts messages to numbers, runs the
loop and publishes the result. ``trigger`` ``'sample'`` (default): the loop runs in the ``force``
callback on each accepted sample, ``dt`` from the samples' header stamps, and the timer at ``rate``
is the watchdog (safe state each period while no usable sample is younger than
``watchdog_timeout``); ``'timer'``: the loop runs in the timer at ``rate`` on the latest sample.

Per loop step:

1. measured force = ``force`` sample (``wrench.force.z``) - tare offset + tool weight ``m_t g
   cos(A)`` (the sensor sees the mass outboard of it; A from ``joint_states`` or the ``tilt_angle``
   parameter); a sample whose stamp is zero, in the future, older than ``watchdog_timeout`` or out
   of order is not used (counted on ``/diagnostics``);
2. the supervisor checks age (watchdog), finiteness, plausibility (``force_min``), force and stroke
   limits, and shapes the reference (approach force until contact, then a rate-limited ramp, then
   the setpoint with its derivatives);
3. engaged: the active law computes the valve voltage from the force, its filtered rate and the
   reference; otherwise the valve gets its safe state (``safe_voltage``, exhaust) and a fault is
   named at ERROR on ``/diagnostics``;
4. ``valve_command`` and ``controller_state`` are published; the sample-to-command latency (header
   stamp to command stamp) and the gaps between commands go into the statistics; the running
   sample-to-actuation delay (:class:`~flap_force_control.latency.LoopDelayEstimate`) is given to
   AFSMC's loop-delay schedule every 0.1 s (``afsmc.delay_reference``) and reported on
   ``/diagnostics`` (``loop_delay_ms``, ``delay_scale``); while tracking, a
   :class:`~flap_force_control.ringing.RingingDetector` judges each second at a steady setpoint
   and a ringing loop is named at WARN (``ringing``, ``ringing_rms_N``, ``ringing_hz``).

Gains are parameters (``pid.*``, ``smc.*`` for both SMC variants, ``afsmc.*``, ``valve.*`` for the
dead-band compensation shared by all four, ``rate_filter.*``, ``nominal.*`` for the model SMC and
the initial AFSMC guess use). Each group maps onto one configuration dataclass
(:mod:`flap_force_control.controller_specs`) through ``config_from_values``, and each default is
read from that dataclass. A change is validated
by building the new law; the core's reason is returned when it refuses, and nothing changes.
``controller_type`` switches the law at run time with a bumpless transfer from the last command
(logged as a switch); a gain change rebuilds the active law bumplessly, keeps what AFSMC learned,
and logs what changed.
"""  # noqa: E501
# (E501: the first line is the node's --help description, kept verbatim; see ros._summary.)
from __future__ import annotations

import collections
import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from flap_force_common import ros as rc
from flap_force_common.params import config_from_values
from flap_force_control.controller_specs import CONFIGS
from flap_force_control.controller_specs import groups as _groups
from flap_force_control.controller_specs import specs as _specs
from flap_force_control.controllers import (
    make_controller,
    make_rate_filter,
)
from flap_force_control.controllers.afsmc import prepare_scalar_kernels
from flap_force_control.latency import LoopDelayEstimate, LoopStats
from flap_force_control.ringing import RingingDetector
from flap_force_control.supervisor import (
    ENGAGED_MODES,
    Supervisor,
    held_setpoint,
    loop_step,
    outboard_weight,
    tare,
)
from flap_force_msgs.msg import ControllerState, ForceSetpoint, ValveCommand

#: Commands the latency percentiles on /diagnostics are taken over [-].
LATENCY_WINDOW = 2000
#: How often the law's loop-delay schedule is given the running delay estimate [s].
DELAY_UPDATE = 0.1
#: How long ``close()`` waits after the last safe command before the node is destroyed [s].
CLOSE_LINGER = 0.05


class ControllerNode(Node):
    """Sample- or timer-driven polishing-force controller with safety supervisor (module doc)."""

    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        self.groups = _groups()
        self.specs = [s for specs in self.groups.values() for s in specs]
        self.specs_by_name = {s.name: s for s in self.specs}
        self.values = rc.declare(self, self.specs)
        # AFSMC's compiled scalar kernels now, not in the first parameter callback that builds one
        prepare_scalar_kernels()
        # Build everything from the start-up values; a bad combination stops the node with the
        # reason.
        c = self._configs(self.values)
        self.loop = c['loop']
        self.period = 1.0 / self.loop.rate
        self.supervisor = Supervisor(c['supervisor'], period=self.period)
        self.law = self._make_law(c)
        self._validated = None   # (values, configs, law) checked by _on_set for _post_set
        self._wrong_frame, self._wrong_frame_seen = 0, ''   # force samples not in frame_id
        self.rate_filter = make_rate_filter(c['rate_filter'])
        self.stats = LoopStats(self.period, LATENCY_WINDOW)
        self.delay_estimate = LoopDelayEstimate(self.period)
        self.ringing = RingingDetector()   # an oscillation at a steady setpoint, named (WARN)
        self._delay_set = -math.inf   # monotonic time the law's schedule was last given it [s]
        self._sample_driven = self.loop.trigger == 'sample'
        self._clock = self.get_clock()
        self._now_ns = time.time_ns   # the stamps' clock (see _pick_clock)
        self._pick_clock()

        self.tare_offset = 0.0
        self._raw = collections.deque(maxlen=self.loop.tare_samples)
        self._force = None          # latest raw force sample [N]
        self._force_rx = None       # monotonic receipt time [s]
        self._stamp_ns = None       # its header stamp [ns]
        self._position = None
        self._setpoint = None       # (F, dF, ddF)
        self._sp_rx = 0.0           # monotonic receipt time of the latest setpoint [s]
        self._joint_tilt = None     # [rad]
        self.last_command = self.loop.safe_voltage
        self.last_output = None
        self.last_mode = 'wait'
        self.last_fault = ''
        self.loop_count = 0
        self._last_diag = 0.0
        self._diag_due = False
        # The two published messages, filled in place each step (publishing copies them).
        self._cmd, self._st = ValveCommand(), ControllerState()
        self._cmd.header.frame_id = self.loop.frame_id
        self._st.header = self._cmd.header
        self._st.controller = self.loop.controller_type

        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)

        self.cmd_pub = self.create_publisher(ValveCommand, 'valve_command', rc.SENSOR_QOS)
        self.state_pub = self.create_publisher(ControllerState, 'controller_state', rc.SENSOR_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', rc.DIAGNOSTICS_QOS)
        self.create_subscription(WrenchStamped, 'force', self._on_force, rc.SENSOR_QOS)
        self.create_subscription(ForceSetpoint, 'force_setpoint', self._on_setpoint,
                                 rc.SETPOINT_QOS)
        self.create_subscription(JointState, 'cylinder_state', self._on_cylinder, rc.SENSOR_QOS)
        self.create_subscription(JointState, 'joint_states', self._on_joints, 10)
        self.create_service(Trigger, '~/tare', self._on_tare)
        self.timer = self.create_timer(self.period, self._tick)
        self.get_logger().info(f'{self.loop.controller_type}, trigger {self.loop.trigger} at '
                               f'{self.loop.rate:.0f} Hz; valve safe until force and setpoint '
                               'arrive')
        # last: every thread the node's middleware and executor have made by now takes the policy
        self.scheduling = rc.apply_rt_priority(self, self.loop.rt_priority)

    # configuration ---------------------------------------------------------------------------
    def _configs(self, values) -> dict:
        """Build every configuration from the parameter values.

        Through :func:`config_from_values`, the one mapping from names to fields; ``law``: that of
        ``controller_type``. Raises ValueError.
        """
        c = {k: config_from_values(cls, values, self.groups[k]) for k, cls in CONFIGS.items()
             if k not in ('pid', 'smc', 'afsmc')}
        name = c['loop'].controller_type
        key, extra = ('smc', {'switching': name[4:]}) if name.startswith('smc_') else (name, {})
        c['law'] = config_from_values(CONFIGS[key], values, self.groups[key], **extra)
        return c

    def _make_law(self, c):
        return make_controller(c['loop'].controller_type, c['law'], c['nominal'],
                               deadband=c['valve'])

    def _on_set(self, params):
        changed, reason = rc.changed_values(self.specs_by_name, params)
        if reason:
            return rc.result(reason)
        candidate = {**self.values, **changed}
        try:
            c = self._configs(candidate)
            law = self._make_law(c)
        except ValueError as exc:
            return rc.result(str(exc))
        self._validated = (candidate, c, law)   # applied by _post_set, not built a second time
        return rc.result(None)

    def _post_set(self, params):
        changed, _ = rc.changed_values(self.specs_by_name, params)
        old, self.values = self.values, {**self.values, **changed}
        diff = {k: (old[k], v) for k, v in changed.items() if old[k] != v}
        if not diff:
            return
        validated, self._validated = self._validated, None
        if validated is not None and validated[0] == self.values:
            c, law = validated[1], validated[2]
        else:
            c, law = self._configs(self.values), None
        self.loop = c['loop']
        self.supervisor.config = c['supervisor']
        self._sample_driven = self.loop.trigger == 'sample'
        self._st.controller = self.loop.controller_type
        if any(k.startswith('rate_filter.') for k in diff):
            self.rate_filter = make_rate_filter(c['rate_filter'])
        if 'tare_samples' in diff:
            self._raw = collections.deque(self._raw, maxlen=self.loop.tare_samples)
        name = self.loop.controller_type
        key = 'smc' if name.startswith('smc_') else name
        text = ', '.join(f'{k} {a} -> {b}' for k, (a, b) in diff.items() if k != 'controller_type')
        if 'controller_type' in diff:
            self._swap_law(c, keep_adaptation=False, law=law)
            self.get_logger().info(f'control law switched: {diff["controller_type"][0]} -> {name} '
                                   f'(bumpless from {self.last_command:.3f} V)'
                                   + (f'; also {text}' if text else ''))
        elif any(k.startswith(('nominal.', 'valve.', key + '.')) for k in diff):
            self._swap_law(c, keep_adaptation=True, law=law)
            self.get_logger().info(f'{name} gains changed: {text} (bumpless from '
                                   f'{self.last_command:.3f} V)')
        else:
            self.get_logger().info(f'parameters changed: {text}')

    def _give_delay(self, law) -> None:
        """Give ``law``'s loop-delay schedule (AFSMC; others have none) the running estimate."""
        delay = self.delay_estimate.delay
        if delay is not None and delay > 0.0 and hasattr(law, 'set_loop_delay'):
            law.set_loop_delay(delay)

    def _swap_law(self, c, keep_adaptation, law=None):
        new = self._make_law(c) if law is None else law
        self._give_delay(new)   # the new gains act on the loop's delay from the first step
        old = self.law
        if keep_adaptation and new.name == 'afsmc' and old.name == new.name:
            try:  # same rule base: keep what the old one learned
                if old.theta_f.shape == new.theta_f.shape:
                    new.set_parameters(old.theta_f, old.theta_g_intake, old.theta_g_exhaust)
            except AttributeError:
                pass
        if self.last_mode in ENGAGED_MODES:
            new.transfer(self.last_command)
        self.law = new

    # inputs ----------------------------------------------------------------------------------
    def _on_force(self, msg: WrenchStamped):
        """Take a force sample; with trigger ``'sample'`` run the loop step on it at once."""
        arrival = self._now_ns()
        self.stats.samples_in += 1
        frame = msg.header.frame_id
        if frame and frame != self.loop.frame_id:   # another sensor's frame: never the measurement
            self._wrong_frame += 1
            self._wrong_frame_seen = frame
            return
        st = msg.header.stamp
        stamp = st.sec * 1_000_000_000 + st.nanosec
        dt = self.supervisor.accept_sample(stamp, arrival)
        if not dt:   # refused for its stamp: not used, as if it had not arrived
            return
        raw = msg.wrench.force.z
        self._force = raw
        self._force_rx = now = time.monotonic()
        self._stamp_ns = stamp
        if raw - raw == 0.0:   # finite
            self._raw.append(raw)
        if self._sample_driven:
            self._step(now, dt, stamp)

    def _on_setpoint(self, msg: ForceSetpoint):
        self._setpoint = (msg.force, msg.force_rate, msg.force_accel)
        self._sp_rx = time.monotonic()

    def setpoint_now(self, now: float):
        """Carry the latest setpoint forward to ``now`` with its own derivatives.

        A second-order hold, so a setpoint stream slower than the control rate gives a smooth
        reference.
        """
        return held_setpoint(self._setpoint, now - self._sp_rx, self.loop.setpoint_hold_max)

    def _on_cylinder(self, msg: JointState):
        if msg.position:
            self._position = msg.position[0]

    def _on_joints(self, msg: JointState):
        i = msg.name.index(self.loop.a_axis_joint) if self.loop.a_axis_joint in msg.name else -1
        if 0 <= i < len(msg.position):
            self._joint_tilt = msg.position[i]

    def tilt(self) -> float:
        """A-axis angle [rad] in use."""
        if self.loop.tilt_source == 'joint_states' and self._joint_tilt is not None:
            return self._joint_tilt
        return self.loop.tilt_angle

    def compensated(self, raw: float) -> float:
        """Remove the tare offset and the outboard tool weight from a reading [N]."""
        return raw - self.tare_offset + outboard_weight(self.loop.tool_mass, self.tilt())

    def _on_tare(self, request, response):
        fresh = self._force_rx is not None and \
            time.monotonic() - self._force_rx <= self.supervisor.config.watchdog_timeout
        offset, response.message = tare(self._raw, self._raw.maxlen, fresh, self.last_mode,
                                        self.loop.tool_mass, self.tilt())
        response.success = offset is not None
        if response.success:
            self.tare_offset = offset
            self.get_logger().info(response.message)
        return response

    # control loop ----------------------------------------------------------------------------
    def _tick(self):
        """Timer at ``rate``: the loop step (trigger ``'timer'``) or the watchdog (``'sample'``)."""
        now = time.monotonic()
        rx = self._force_rx
        fresh = rx is not None and now - rx <= self.supervisor.config.watchdog_timeout
        if not self._sample_driven:
            self._step(now, self.period, self._stamp_ns if fresh else None)
        elif not fresh:   # watchdog: no usable sample, the safe state every period
            self._step(now, self.period, None)
        if self._diag_due or now - self._last_diag >= 1.0:
            self._publish_diagnostics(now)

    def _step(self, now: float, dt: float, stamp) -> None:
        """One loop step at ``now`` [s, monotonic] over ``dt`` [s].

        ``stamp``: the header stamp [ns] of the fresh sample it uses (for the latency), or None.
        """
        raw = self._force
        age = None if self._force_rx is None else now - self._force_rx
        force = None if raw is None else self.compensated(raw)
        step = loop_step(self.supervisor, self.law, self.rate_filter, self.loop.safe_voltage,
                         self.last_mode in ENGAGED_MODES, now, dt, force, age, self._position,
                         self.setpoint_now(now), raw)
        sup, out, command, limited = step
        if sup.fault != self.last_fault:
            self._diag_due = True
        if sup.mode == 'track' and force is not None:
            was = self.ringing.ringing
            self.ringing.add(now, sup.reference, force)
            if self.ringing.ringing != was:
                self._diag_due = True
        elif self.ringing.collecting:   # out of tracking: a window starts afresh
            self.ringing.restart()
        self.last_command = command
        self.last_output = out
        self.last_mode = sup.mode
        self.last_fault = sup.fault
        self.loop_count += 1

        t = self._now_ns()
        cmd = self._cmd
        cmd.header.stamp.sec, cmd.header.stamp.nanosec = divmod(t, 1_000_000_000)
        cmd.voltage = float(command)
        cmd.limited = bool(limited)
        cmd.safe_state = not sup.engaged
        cmd.fault = sup.fault
        self.cmd_pub.publish(cmd)
        if stamp is None:
            self.stats.command(now, None)
        else:
            latency = (t - stamp) * 1e-9
            self.stats.command(now, latency)
            self.delay_estimate.add(latency, dt)
            if now - self._delay_set >= DELAY_UPDATE:
                self._delay_set = now
                self._give_delay(self.law)

        st = self._st   # its header is the command's
        st.reference = sup.reference
        st.measured = math.nan if force is None else force
        if out is None:
            st.error = st.error_rate = st.sliding_variable = st.f_hat = st.g_hat = math.nan
            st.command_raw = command
        else:
            st.error, st.error_rate = float(out.error), float(out.error_rate)
            st.sliding_variable = float(out.sliding_variable)
            st.f_hat, st.g_hat = float(out.f_hat), float(out.g_hat)
            st.command_raw = float(out.command_raw)
        st.command = cmd.voltage
        st.safe_state = cmd.safe_state
        self.state_pub.publish(st)

    def close(self) -> None:
        """Command the valve's safe state once on a clean stop.

        On SIGINT/SIGTERM (see ``flap_force_common.ros.run``): command it once (``safe_voltage``,
        ``safe_state`` true, fault ``controller_stopped``), so the valve exhausts now rather than
        when the plant's or DAQ bridge's command watchdog expires, and say so on ``/diagnostics``.
        Sent three times, 5 ms apart: the command stream is best effort. Then the node lingers
        :data:`CLOSE_LINGER` s before it is destroyed, so that readers can take the last
        commands (ci43: a watcher's last command after SIGTERM was an engaged one, the three safe
        ones sent back-to-back all lost; the likely cause, not verified: with Fast DDS's
        shared-memory delivery a reader takes samples from the writer's segment, which goes with
        the node). Nothing to send once rclpy was shut down from outside.
        """
        self.timer.cancel()
        self._sample_driven = False   # no step from a sample that is still queued
        if not self.context.ok():
            return
        cmd = ValveCommand()
        cmd.header.stamp = self.get_clock().now().to_msg()
        cmd.header.frame_id = self.loop.frame_id
        cmd.voltage = float(self.loop.safe_voltage)
        cmd.safe_state = True
        cmd.fault = 'controller_stopped'
        for i in range(3):
            if i:
                time.sleep(0.005)
            self.cmd_pub.publish(cmd)
        self.last_command = cmd.voltage
        self.diag_pub.publish(rc.diagnostic_array(self, [
            rc.status(f'{self.get_name()}: force loop', rc.WARN, 'stopped: valve in safe state',
                      hardware_id=self.get_namespace(),
                      values={'mode': 'stopped', 'command_V': cmd.voltage,
                              'fault_count': self.supervisor.fault_count})]))
        time.sleep(CLOSE_LINGER)

    def _pick_clock(self) -> None:
        """Read the node's clock the cheap way: ``time.time_ns`` while it is the system clock.

        ``Clock.now()`` costs about 10 us (a Time object per call), twice per step; the ROS clock
        equals the system clock unless ROS time (``use_sim_time``) is active. Checked at start and
        with each diagnostics report.
        """
        active = self._clock.ros_time_is_active
        self._now_ns = (lambda: self._clock.now().nanoseconds) if active else time.time_ns

    def _publish_diagnostics(self, now):
        self._last_diag = now
        self._diag_due = False
        self._pick_clock()
        sup = self.supervisor
        if sup.fault:
            level, message = rc.ERROR, f'safe state: {sup.fault}'
        elif sup.mode == 'wait':
            level, message = rc.WARN, 'valve safe: waiting for ' + (
                'force' if self._force is None else 'setpoint')
        else:
            level, message = rc.OK, f'{self.loop.controller_type} {sup.mode}'
        if self.scheduling.refused:
            level = max(level, rc.WARN)
            message += f'; rt_priority {self.scheduling.requested} refused'
        ring, delay = self.ringing, self.delay_estimate.delay
        if ring.ringing:
            level = max(level, rc.WARN)
            message += (f'; ringing: {ring.rms:.2f} N RMS at {ring.frequency:.0f} Hz at a steady '
                        'setpoint (loop_delay_ms, afsmc.delay_reference; lower the adaptation)')
        counts = sup.stamp_counts
        values = {
            'mode': sup.mode, 'fault': sup.fault, 'controller_type': self.loop.controller_type,
            'trigger': self.loop.trigger, 'command_V': self.last_command,
            'fault_count': sup.fault_count, 'contact_losses': sup.contact_losses,
            'loops': self.loop_count, **self.stats.report(),
            'loop_delay_ms': math.nan if delay is None else 1e3 * delay,
            'delay_scale': getattr(self.law, 'delay_scale', 1.0),
            'ringing': ring.ringing, 'ringing_rms_N': ring.rms, 'ringing_hz': ring.frequency,
            'stale_stamps': counts['stale_stamp'], 'bad_stamps': counts['bad_stamp'],
            'dt_clamped': counts['dt_clamped'], 'clock_steps': counts['clock_steps'],
            'stamp_fault': sup.stamp_detail,
            'wrong_frame_samples': self._wrong_frame, 'wrong_frame_seen': self._wrong_frame_seen,
            'tare_offset_N': self.tare_offset, 'tilt_deg': math.degrees(self.tilt()),
            'scheduling': str(self.scheduling),
        }
        self.diag_pub.publish(rc.diagnostic_array(self, [
            rc.status(f'{self.get_name()}: force loop', level, message,
                      hardware_id=self.get_namespace(), values=values)]))


def main(args=None):
    """Run ``controller [--executor events|single] [--ros-args ...]``.

    Events: about half the CPU per tick of the single-threaded executor, see docs/plant_sim.md.
    """
    sys.exit(rc.main_with_executor('controller', lambda: ControllerNode(), args=args,
                                   specs=_specs(), description=__doc__))


if __name__ == '__main__':
    main()
