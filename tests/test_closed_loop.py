"""The closed loop over DDS: installed plant_sim and controller processes, setpoint from the test.

Stated bounds (2 shared cores, three Python processes at 1 kHz, so generous on purpose):
- a 60 N step is tracked with mean |e| below 3 N over 2 s once the loop is in ``track`` mode
  (offline the same AFSMC reaches about 1 N, see docs/controllers.md);
- stopping plant_sim puts the valve command into its safe state, with the fault ``stale_force``,
  within the 50 ms watchdog plus 0.3 s of scheduling margin after the last force sample.
"""
from __future__ import annotations

import signal

import numpy as np
import pytest
import ros_helpers

pytestmark = pytest.mark.ros


@pytest.fixture
def loop(domain_id, ros_context):
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from flap_force_common import ros as rc
    from flap_force_msgs.msg import ControllerState, ForceSetpoint, ValveCommand

    plant = ros_helpers.start('flap_force_sim', 'plant_sim', domain_id)
    ctrl = ros_helpers.start('flap_force_control', 'controller', domain_id)
    node = Node('closed_loop_test', context=ros_context)
    got = {'state': [], 'cmd': [], 'force_t': []}
    node.create_subscription(ControllerState, 'controller_state', got['state'].append,
                             rc.SENSOR_QOS)
    # Times are the header stamps (system clock of this machine, shared by all processes), so the
    # measurement does not depend on when this test's executor gets to the messages.
    node.create_subscription(ValveCommand, 'valve_command',
                             lambda m: got['cmd'].append((rc.stamp_to_sec(m.header.stamp), m)),
                             rc.SENSOR_QOS)
    node.create_subscription(WrenchStamped, 'force',
                             lambda m: got['force_t'].append(rc.stamp_to_sec(m.header.stamp)),
                             rc.SENSOR_QOS)
    sp_pub = node.create_publisher(ForceSetpoint, 'force_setpoint', rc.SETPOINT_QOS)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)

    def setpoint(force):
        sp_pub.publish(ros_helpers.flat_setpoint(node, force))

    yield ex, got, setpoint, plant, ctrl
    outs = [ros_helpers.stop(p) for p in (ctrl, plant)]
    ex.shutdown()
    node.destroy_node()
    for out in outs:
        assert 'Traceback' not in out, out


def test_step_is_tracked_over_dds(loop):
    ex, got, setpoint, plant, ctrl = loop
    setpoint(60.0)

    def tracking():
        return (got['state'] and got['state'][-1].reference == 60.0
                and not got['state'][-1].safe_state)

    assert ros_helpers.spin_until(ex, tracking, 30), (
        got['state'][-1] if got['state'] else 'no controller_state',
        plant.poll(), ctrl.poll())
    ros_helpers.spin_until(ex, lambda: False, 1.0)  # settle
    # A 2 s window free of watchdog trips (on a loaded 2-core machine a process can stall for
    # longer than the 50 ms watchdog; that is the safety layer working, not tracking): up to 3
    # tries.
    for _ in range(3):
        n0 = len(got['state'])
        ros_helpers.spin_until(ex, lambda: False, 2.0)
        window = got['state'][n0:]
        if window and not any(s.safe_state for s in window):
            break
    assert len(window) > 500, len(window)  # >= 250 Hz reached the test through DDS
    assert not any(s.safe_state for s in window), 'a watchdog trip in each of 3 windows'
    err = np.array([s.measured - s.reference for s in window])
    mae = float(np.mean(np.abs(err)))
    print(f'closed loop over DDS: mean |e| {mae:.3f} N over {len(window)} samples')
    assert mae < 3.0


def test_stopping_the_plant_gives_safe_state_within_watchdog(loop):
    ex, got, setpoint, plant, ctrl = loop
    setpoint(40.0)
    assert ros_helpers.spin_until(
        ex, lambda: got['cmd'] and not got['cmd'][-1][1].safe_state and got['force_t'], 30), \
        f"commands {len(got['cmd'])}, force samples {len(got['force_t'])}"
    ros_helpers.spin_until(ex, lambda: False, 0.5)
    plant.send_signal(signal.SIGINT)
    assert ros_helpers.spin_until(ex, lambda: plant.poll() is not None, 10)
    ros_helpers.spin_until(ex, lambda: False, 0.2)
    last_force = max(got['force_t'])
    assert ros_helpers.spin_until(
        ex, lambda: got['cmd'][-1][1].safe_state and got['cmd'][-1][1].fault == 'stale_force', 5)
    first_safe = next(t for t, m in got['cmd'] if t > last_force and m.safe_state)
    delay = first_safe - last_force
    print(f'safe state {1000 * delay:.0f} ms after the last force sample')
    assert delay < 0.05 + 0.3
    assert got['cmd'][-1][1].voltage == 0.0
