"""A step of the clock under the running controller: the loop goes on, the step is counted.

An NTP or PTP step moves the clock that stamps the force samples and the clock the controller
reads on their arrival together. Here that clock is ROS time: the controller runs with
``use_sim_time`` and a test node plays both the time source (``/clock``) and the sensor (force
samples at 1 kHz stamped on that clock), from the wall clock minus an offset the test changes:
5 s back, then 7 s forward, as a clock step would. Both triggers.

Must hold: no safe-state command in the 2 s after either step (the supervisor's stamp checks take
the step for what it is, not for a stream of old or out-of-order samples), the backward step is
counted once as ``clock_steps`` on ``/diagnostics``, and the loop keeps tracking.

Measured (2026-12-15, load average about 4, four runs of each): 0 safe commands out of
940-2350 in the 2 s after each step, one clock step counted for the backward one; after the
forward one at most one sample (in flight across the step, 7 s old on arrival) refused as stale.
"""
from __future__ import annotations

import time

import pytest
import ros_helpers

pytestmark = pytest.mark.ros


class SimClockRig:
    """Controller on sim time; a peer publishing /clock and force from wall time - offset."""

    def __init__(self, context, trigger):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from rosgraph_msgs.msg import Clock

        from flap_force_common import ros as rc
        from flap_force_control.nodes.controller_node import ControllerNode
        from flap_force_msgs.msg import ForceSetpoint, ValveCommand

        # watchdog 1 s: a loaded machine stalls this process for up to 0.2 s; not what is tested
        self.node = ControllerNode(context=context, parameter_overrides=[
            Parameter('use_sim_time', value=True), Parameter('trigger', value=trigger),
            Parameter('watchdog_timeout', value=1.0)])
        self.peer = Node('clock_step_peer', context=context)   # on the system clock
        self.clock_pub = self.peer.create_publisher(Clock, '/clock', 10)
        self.force_pub = self.peer.create_publisher(WrenchStamped, 'force', rc.SENSOR_QOS)
        self.sp_pub = self.peer.create_publisher(ForceSetpoint, 'force_setpoint',
                                                 rc.SETPOINT_QOS)
        self.cmds, self.diags = [], []
        self.peer.create_subscription(
            ValveCommand, 'valve_command',
            lambda m: self.cmds.append((time.monotonic(), m.safe_state, m.fault)), rc.SENSOR_QOS)
        self.peer.create_subscription(DiagnosticArray, '/diagnostics', self.diags.append,
                                      rc.DIAGNOSTICS_QOS)
        self.offset = time.time_ns() - 1000 * 10**9     # sim time starts at 1000 s
        self._Clock, self._Wrench, self._Setpoint = Clock, WrenchStamped, ForceSetpoint
        self.peer.create_timer(1e-3, self._tick)
        self.ex = SingleThreadedExecutor(context=context)
        self.ex.add_node(self.node)
        self.ex.add_node(self.peer)

    def _tick(self):
        c = self._Clock()
        c.clock.sec, c.clock.nanosec = divmod(time.time_ns() - self.offset, 10**9)
        self.clock_pub.publish(c)
        m = self._Wrench()
        m.header.stamp = c.clock
        m.wrench.force.z = 20.0
        self.force_pub.publish(m)

    def setpoint(self, force):
        m = self._Setpoint()
        m.force = float(force)
        self.sp_pub.publish(m)

    def spin(self, predicate, timeout):
        return ros_helpers.spin_until(self.ex, predicate, timeout)

    def diag_value(self, key):
        for a in reversed(self.diags):
            for st in a.status:
                if 'force loop' in st.name:
                    return {kv.key: kv.value for kv in st.values}.get(key)
        return None

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()


@pytest.mark.parametrize('trigger', ['sample', 'timer'])
def test_clock_steps_back_and_forward_under_the_running_loop(ros_context, trigger):
    rig = SimClockRig(ros_context, trigger)
    try:
        assert rig.spin(lambda: rig.node.get_clock().now().nanoseconds > 1000 * 10**9, 5)
        rig.setpoint(20.0)
        assert rig.spin(lambda: rig.node.last_mode == 'track', 10), rig.node.last_fault
        rig.spin(lambda: False, 0.5)
        counts = rig.node.supervisor.stamp_counts
        for label, shift in (('back 5 s', 5 * 10**9), ('forward 7 s', -7 * 10**9)):
            t0 = time.monotonic()
            stale_before = counts['stale_stamp'] + counts['bad_stamp']
            rig.offset += shift
            rig.spin(lambda: False, 2.0)
            after = [c for c in rig.cmds if c[0] > t0]
            safe = [c for c in after if c[1]]
            print(f'{trigger}, clock {label}: {len(after)} commands, {len(safe)} safe, counts '
                  f'{dict(counts)}')
            assert len(after) > 500, (label, len(after))
            assert not safe, (label, safe[:3], dict(counts))
            assert rig.node.last_mode == 'track', (label, rig.node.last_mode)
            # at most the samples in flight across the step are refused (old on arrival)
            assert counts['stale_stamp'] + counts['bad_stamp'] - stale_before <= 3, dict(counts)
        assert counts['clock_steps'] == 1, dict(counts)
        assert rig.spin(lambda: rig.diag_value('clock_steps') == '1', 3), rig.diag_value(
            'clock_steps')
    finally:
        rig.close()
