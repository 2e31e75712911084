"""metrics node: the same figures as the ROS-free core, thresholds on /diagnostics, refusals."""
from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest
import ros_helpers

pytestmark = pytest.mark.ros


@pytest.fixture
def setup(ros_context):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from flap_force_common import ros as rc
    from flap_force_control.nodes.metrics_node import MetricsNode
    from flap_force_msgs.msg import ControllerState, TrackingMetrics

    node = MetricsNode(context=ros_context, parameter_overrides=[
        Parameter('window', value=10.0), Parameter('publish_period', value=0.05),
        Parameter('mean_abs_error_warn', value=0.4)])
    peer = Node('metrics_test_peer', context=ros_context)
    got = {'metrics': [], 'diag': []}
    peer.create_subscription(TrackingMetrics, 'metrics', got['metrics'].append, rc.METRICS_QOS)
    peer.create_subscription(DiagnosticArray, '/diagnostics', got['diag'].append,
                             rc.DIAGNOSTICS_QOS)
    pub = peer.create_publisher(ControllerState, 'controller_state', rc.SENSOR_QOS)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(peer)
    yield node, peer, pub, ex, got
    ex.shutdown()
    node.destroy_node()
    peer.destroy_node()


def _deliver(ex, pub, node, msg, expected_len):
    """Publish until the node holds ``expected_len`` samples.

    Best effort may drop one; the node ignores a repeated stamp, so a resend cannot double-count.
    """
    for _ in range(10):
        pub.publish(msg)
        if ros_helpers.spin_until(ex, lambda: len(node.window) == expected_len, 0.5):
            return True
    return False


def _state(t, r, y, u, u_raw, safe=False):
    from flap_force_msgs.msg import ControllerState
    m = ControllerState()
    m.header.stamp.sec = int(t)
    m.header.stamp.nanosec = int(round((t - int(t)) * 1e9))
    m.controller = 'afsmc'
    m.reference, m.measured, m.command, m.command_raw = r, y, u, u_raw
    m.error = y - r
    m.safe_state = safe
    return m


def test_metrics_match_core_and_warn(setup):
    from flap_force_control.metrics import tracking_metrics

    node, peer, pub, ex, got = setup
    assert ros_helpers.spin_until(ex, lambda: pub.get_subscription_count() > 0, 5)
    t = 100.0 + np.arange(400) * 1e-3
    r = np.full_like(t, 60.0)
    y = 60.0 + 0.5 * np.sin(2 * np.pi * 5 * t)  # known error: mean |e| = 0.5 * 2/pi
    u = 5.0 + 0.1 * np.sign(np.sin(2 * np.pi * 50 * t))
    u_raw = u.copy()
    u_raw[:40] = 11.0  # first 10 % limited
    u[:40] = 10.0
    for k in range(t.size):  # one at a time: best effort keeps only the last 5 samples
        assert _deliver(ex, pub, node, _state(t[k], r[k], y[k], u[k], u_raw[k]), k + 1), k
    assert ros_helpers.spin_until(ex, lambda: node.last_result is not None
                                  and node.last_result.samples == t.size, 10)
    expected = tracking_metrics(t, r, y, u, u != u_raw)
    res = node.last_result
    np.testing.assert_allclose(res.mean_abs_error, expected.mean_abs_error, rtol=1e-12)
    np.testing.assert_allclose(res.mean_abs_error, 0.5 * 2 / math.pi, rtol=0.02)
    np.testing.assert_allclose(res.chattering_tv, expected.chattering_tv, rtol=1e-12)
    np.testing.assert_allclose(res.saturation_fraction, 0.1, rtol=1e-12)
    assert ros_helpers.spin_until(ex, lambda: any(
        abs(m.mean_abs_error - expected.mean_abs_error) < 1e-9 for m in got['metrics']), 5)
    # mean |e| 0.32 N is below the 0.4 N warning: the status is OK and says the figure. The
    # status of the whole window can arrive after its metrics message (another topic), and one
    # from before the last samples (saturated 20 % of 199, seen in a fresh-clone run) may be the
    # newest received until then: judge the status that covers the same 400 samples.

    def whole_window():
        return [s for a in got['diag'] for s in a.status if 'force tracking' in s.name
                and any(kv.key == 'saturation_fraction' and abs(float(kv.value) - 0.1) < 1e-6
                        for kv in s.values)]
    assert ros_helpers.spin_until(ex, whole_window, 5), got['diag'][-1:]
    ok = whole_window()
    assert ok and ok[-1].level == b'\x00', ok[-1] if ok else got['diag']


def _stamp(m, t):
    m.header.stamp.sec = int(t)
    m.header.stamp.nanosec = int(round((t - int(t)) * 1e9))
    return m


@contextlib.contextmanager
def _force_source(ros_context, peer_name):
    """Run a metrics node with source = force and a peer publishing to it, on one executor.

    Yields ``(node, ex, publishers)``, ``publishers`` the peer's ``force_setpoint``, ``force``
    and ``valve_command`` publishers (the contract's QoS); all destroyed afterwards.
    """
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from flap_force_common import ros as rc
    from flap_force_control.nodes.metrics_node import MetricsNode
    from flap_force_msgs.msg import ForceSetpoint, ValveCommand

    node = MetricsNode(context=ros_context, parameter_overrides=[
        Parameter('source', value='force'), Parameter('window', value=10.0),
        Parameter('publish_period', value=0.05)])
    peer = Node(peer_name, context=ros_context)
    pubs = (peer.create_publisher(ForceSetpoint, 'force_setpoint', rc.SETPOINT_QOS),
            peer.create_publisher(WrenchStamped, 'force', rc.SENSOR_QOS),
            peer.create_publisher(ValveCommand, 'valve_command', rc.SENSOR_QOS))
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(peer)
    try:
        yield node, ex, pubs
    finally:
        ex.shutdown()
        node.destroy_node()
        peer.destroy_node()


@pytest.mark.parametrize('setpoints', ['first', 'late'])
def test_force_source_takes_chattering_from_commands_on_their_own_stamps(ros_context, setpoints):
    """With source = force, chattering comes from the valve commands on their own stamps.

    Errors come from force with the setpoint held by stamp; chattering and saturation from every
    valve command on its own stamps (as analyze_bag), not the command sampled at the force stamps,
    which would skip commands and bias the total variation.

    ``late``: the setpoints arrive after the force samples they apply to (a reliable sample
    repaired late, an executor that serves the force burst first): the figures are the same.
    """
    from geometry_msgs.msg import WrenchStamped

    from flap_force_control.metrics import combine_metrics, tracking_metrics
    from flap_force_msgs.msg import ForceSetpoint, ValveCommand

    with _force_source(ros_context, 'metrics_force_peer') as (node, ex, (sp_pub, f_pub, c_pub)):
        assert ros_helpers.spin_until(ex, lambda: f_pub.get_subscription_count() > 0
                                      and c_pub.get_subscription_count() > 0
                                      and sp_pub.get_subscription_count() > 0, 5)
        def send_setpoints():
            # 60 N stamped at 99.0 s, 40 N from 100.1 s (and once more at 101 s)
            for ts, f in ((99.0, 60.0), (100.1, 40.0), (101.0, 40.0)):
                m = _stamp(ForceSetpoint(), ts)
                m.force = f
                sp_pub.publish(m)
                assert ros_helpers.spin_until(
                    ex, lambda ts=ts: node._sp_hist and node._sp_hist[-1][0] == ts, 5)
        if setpoints == 'first':
            send_setpoints()
        # commands at 1.5 kHz, a 5 Hz sine with 0.2 V alternating on it: their total variation
        # is far above that of the command held at the 1 kHz force stamps
        tc = 100.0 + np.arange(300) / 1500.0
        u = 5.0 + np.sin(2 * np.pi * 5 * tc) + 0.2 * (np.arange(300) % 2)
        lim = np.arange(300) < 30
        for k in range(tc.size):
            c = _stamp(ValveCommand(), tc[k])
            c.voltage, c.limited = float(u[k]), bool(lim[k])
            for _ in range(10):
                c_pub.publish(c)
                if ros_helpers.spin_until(ex, lambda k=k: len(node.command_window) == k + 1, 0.5):
                    break
            assert len(node.command_window) == k + 1, k
        tf = 100.0 + np.arange(200) * 1e-3
        y = 55.0 + np.cos(2 * np.pi * 3 * tf)
        for k in range(tf.size):
            w = _stamp(WrenchStamped(), tf[k])
            w.wrench.force.z = float(y[k])
            assert _deliver(ex, f_pub, node, w, k + 1), k
        if setpoints == 'late':
            ros_helpers.spin_until(ex, lambda: False, 0.2)
            assert node.last_result is None     # no setpoint yet: nothing to compare with
            send_setpoints()
        assert ros_helpers.spin_until(ex, lambda: node.last_result is not None
                                      and node.last_result.samples == tf.size, 10)
        r = np.where(tf < 100.1, 60.0, 40.0)
        expected = combine_metrics(tracking_metrics(tf, r, y),
                                   tracking_metrics(tc, np.zeros_like(tc), np.zeros_like(tc), u,
                                                    lim))
        res = node.last_result
        for name in ('samples', 'mean_abs_error', 'rms_error', 'max_abs_error', 'chattering_tv',
                     'chattering_hf_rms', 'saturation_fraction'):
            # rtol 1e-6: the stamps carry whole nanoseconds, so durations differ by < 1 ns
            np.testing.assert_allclose(getattr(res, name), getattr(expected, name), rtol=1e-6,
                                       err_msg=name)
        np.testing.assert_allclose(res.saturation_fraction, 0.1, rtol=1e-12)
        # the latest command at each force stamp
        held = u[np.searchsorted(tc, tf, side='right') - 1]
        assert res.chattering_tv > 1.5 * tracking_metrics(tf, r, y, held).chattering_tv


def test_threshold_warns_and_safe_state_is_counted(setup):
    from rclpy.parameter import Parameter

    node, peer, pub, ex, got = setup
    assert ros_helpers.spin_until(ex, lambda: pub.get_subscription_count() > 0, 5)
    node.set_parameters([Parameter('mean_abs_error_warn', value=0.1)])
    for k in range(200):
        assert _deliver(ex, pub, node, _state(50 + k * 1e-3, 60.0, 59.0, 5.0, 5.0,
                                              safe=100 <= k < 150), k + 1), k

    def warned():
        return any(s.level == b'\x01' and 'mean |e| 1.00 N' in s.message
                   for a in got['diag'] for s in a.status)
    assert ros_helpers.spin_until(ex, warned, 10), [s.message for a in got['diag']
                                                    for s in a.status]
    assert node.safe_state_events == 1


def test_bad_parameters_are_refused_with_reason(setup):
    from rclpy.parameter import Parameter

    node, peer, pub, ex, got = setup
    res = node.set_parameters([Parameter('mean_abs_error_error', value=0.1)])[0]
    assert not res.successful and 'must be >= mean_abs_error_warn' in res.reason
    assert node.get_parameter('mean_abs_error_error').value == 10.0
    res = node.set_parameters([Parameter('window', value=-1.0)])[0]
    assert not res.successful
    assert node.window.window_s == 10.0
    res = node.set_parameters([Parameter('window', value=3.0)])[0]
    assert res.successful and node.window.window_s == 3.0
    # the node still publishes after the refusals
    n = len(got['diag'])
    assert ros_helpers.spin_until(ex, lambda: len(got['diag']) > n + 2, 5)


def test_installed_executable_runs_and_stops_cleanly(domain_id, ros_context):
    import signal

    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    proc = ros_helpers.start('flap_force_control', 'metrics', domain_id)
    node = Node('metrics_exe_probe', context=ros_context)
    seen = []
    node.create_subscription(DiagnosticArray, '/diagnostics', seen.append, 10)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    try:  # a sign of life (its first /diagnostics), not a fixed sleep: start-up is slow under load
        alive = ros_helpers.spin_until(ex, lambda: seen or proc.poll() is not None, 30)
    finally:
        ex.shutdown()
        node.destroy_node()
    assert alive and proc.poll() is None, ros_helpers.stop(proc)
    out = ros_helpers.stop(proc, signal.SIGINT)
    assert proc.returncode == 0, out
    assert 'Traceback' not in out


def test_force_source_keeps_only_the_setpoints_it_needs(ros_context):
    """The setpoint history is bounded by the window (plus a margin).

    The bound includes the setpoint that holds onto the window's first sample, however long the
    setpoint stream runs.
    """
    from rclpy.parameter import Parameter

    from flap_force_control.nodes.metrics_node import SETPOINT_KEEP_MARGIN, MetricsNode
    from flap_force_msgs.msg import ForceSetpoint

    node = MetricsNode(context=ros_context, parameter_overrides=[
        Parameter('source', value='force'), Parameter('window', value=2.0)])
    try:
        for k in range(3000):   # 30 s at 100 Hz
            m = _stamp(ForceSetpoint(), 1000.0 + k * 0.01)
            m.force = float(k)
            node._on_setpoint(m)
        kept = list(node._sp_hist)
        assert len(kept) <= (2.0 + SETPOINT_KEEP_MARGIN) * 100 + 2
        assert kept[0][0] <= kept[-1][0] - 2.0     # older than the window: still covers its start
        assert kept[-1][1] == 2999.0
    finally:
        node.destroy_node()


def test_force_source_holds_setpoints_with_their_derivatives(ros_context):
    """Source force: a 200 Hz ramp setpoint is carried forward with its rate, as by the controller.

    The force follows the 500 N/s ramp exactly at 1 kHz: ~0 error with the default hold (the
    controller's setpoint_hold_max, 0.02 s); switched to 0 at run time, the zero-order figures of
    before (rate x age, up to 500 N/s x 4 ms = 2 N), the same as the core's
    :func:`~flap_force_control.metrics.align_by_time`. A negative hold is refused.
    """
    from geometry_msgs.msg import WrenchStamped
    from rclpy.parameter import Parameter

    from flap_force_control.metrics import align_by_time, tracking_metrics
    from flap_force_control.supervisor import LoopConfig
    from flap_force_msgs.msg import ForceSetpoint

    with _force_source(ros_context, 'metrics_hold_peer') as (node, ex, (sp_pub, f_pub, _)):
        assert node.get_parameter('setpoint_hold_max').value == LoopConfig().setpoint_hold_max
        d = node.describe_parameters(['setpoint_hold_max'])[0]
        assert 'rate and acceleration' in d.description and d.floating_point_range[0].to_value \
            == 1.0
        assert ros_helpers.spin_until(ex, lambda: f_pub.get_subscription_count() > 0
                                      and sp_pub.get_subscription_count() > 0, 5)
        t_sp = 100.0 + np.arange(40) * 0.005
        for ts in t_sp:   # one at a time: the contract's setpoint QoS keeps only the latest
            m = _stamp(ForceSetpoint(), ts)
            m.force, m.force_rate = 40.0 + 500.0 * (ts - 100.0), 500.0
            sp_pub.publish(m)
            assert ros_helpers.spin_until(
                ex, lambda ts=ts: node._sp_hist and node._sp_hist[-1][0] == ts, 5)
        tf = 100.0 + np.arange(200) * 1e-3
        y = 40.0 + 500.0 * (tf - 100.0)
        for k in range(tf.size):
            w = _stamp(WrenchStamped(), tf[k])
            w.wrench.force.z = float(y[k])
            assert _deliver(ex, f_pub, node, w, k + 1), k
        assert ros_helpers.spin_until(ex, lambda: node.last_result is not None
                                      and node.last_result.samples == tf.size, 10)
        res = node.last_result
        # the stamps carry whole nanoseconds: 500 N/s x 1 ns
        assert res.max_abs_error < 1e-5 and res.rms_error < 1e-5, res
        res = node.set_parameters([Parameter('setpoint_hold_max', value=-0.01)])[0]
        assert not res.successful and node.get_parameter('setpoint_hold_max').value == 0.02
        assert node.set_parameters([Parameter('setpoint_hold_max', value=0.0)])[0].successful
        _, r, yk = align_by_time(t_sp, 40.0 + 500.0 * (t_sp - 100.0), tf, y)
        expected = tracking_metrics(tf, r, yk)
        assert ros_helpers.spin_until(ex, lambda: node.last_result.max_abs_error > 1.0, 5)
        res = node.last_result
        assert res.samples == tf.size
        for name in ('mean_abs_error', 'rms_error', 'max_abs_error'):
            np.testing.assert_allclose(getattr(res, name), getattr(expected, name), rtol=1e-5,
                                       err_msg=name)
        np.testing.assert_allclose(res.max_abs_error, 2.0, rtol=1e-5)
        np.testing.assert_allclose(res.mean_abs_error, 1.0, rtol=1e-5)


def test_force_source_leaves_out_samples_of_a_refused_setpoint(ros_context):
    """A setpoint with a non-finite field has no reference (the controller refuses it).

    The force samples it holds onto are left out of the figures, as analyze_bag leaves them out
    (before, a setpoint with a NaN force made the window's tracking_metrics raise ValueError in the
    publication timer).
    """
    from geometry_msgs.msg import WrenchStamped
    from rclpy.parameter import Parameter

    from flap_force_control.nodes.metrics_node import MetricsNode
    from flap_force_msgs.msg import ForceSetpoint

    node = MetricsNode(context=ros_context, parameter_overrides=[
        Parameter('source', value='force'), Parameter('window', value=10.0)])
    try:
        for ts, f, rate in ((100.0, 40.0, 0.0), (100.05, 45.0, math.nan), (100.1, math.nan, 0.0),
                            (100.15, 50.0, 0.0)):
            m = _stamp(ForceSetpoint(), ts)
            m.force, m.force_rate = f, rate
            node._on_setpoint(m)
        for k in range(200):
            w = _stamp(WrenchStamped(), 100.0 + k * 1e-3)
            w.wrench.force.z = 41.0
            node._on_force(w)
        res = node._result()
        assert res.samples == 100   # 50 ms from the NaN rate, 50 ms from the NaN force left out
        np.testing.assert_allclose(res.mean_abs_error, (50 * 1.0 + 50 * 9.0) / 100, rtol=1e-6)
    finally:
        node.destroy_node()
