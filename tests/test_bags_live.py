"""A live loop recorded and analysed gives the metrics node's figures.

plant_sim, controller, metrics (``source:=force``, a window longer than the run) and the recorder
run as installed executables; the test plays the setpoint generator (40 N, then a sine about it).
Once the loop tracks, the metrics node's window is restarted (a change of ``window`` rebuilds it);
when the plant stops, the window freezes. Its last TrackingMetrics is compared with what
``analyze_bag`` computes from the bag over the same span (``start``), with the same functions.

Stated tolerance: sample counts, mean |e| and RMS within 10 % (relative), chattering TV within 25 %,
max |e| within a factor of 2. Both hold the setpoint by stamp and take the chattering from the valve
commands on their own stamps, with the same code, but both subscribe the 1 kHz streams best effort, so
on a loaded machine neither is sure to see every sample; the means barely notice, the maximum is one
sample, and each dropped command lowers the total variation a little (measured here: means within
1-5 %, maxima up to 1.7x apart; before the metrics node took the commands on their own stamps, a run
under a CPU hog gave TV 6.7 against the bag's 8.5 V/s).
"""
from __future__ import annotations

import math
import signal
import time

import pytest

import ros_helpers

pytestmark = pytest.mark.ros


def test_recorded_run_matches_metrics_node(tmp_path, domain_id, ros_context):
    from diagnostic_msgs.msg import DiagnosticArray
    from flap_force_msgs.msg import ForceSetpoint, TrackingMetrics
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from flap_force_control.analyze_bag import AnalysisOptions, analyze_bag
    from flap_force_sim import ros_common as rc

    bag = tmp_path / 'live'
    rec = ros_helpers.start('flap_force_control', 'recorder', domain_id,
                            ['--ros-args', '-p', f'output:={bag}'])
    metrics = ros_helpers.start('flap_force_control', 'metrics', domain_id, [
        '--ros-args', '-p', 'source:=force', '-p', 'window:=600.0', '-p', 'publish_period:=0.2'])
    plant = ros_helpers.start('flap_force_sim', 'plant_sim', domain_id)
    ctrl = ros_helpers.start('flap_force_control', 'controller', domain_id)
    procs = [plant, ctrl, metrics, rec]
    node = Node('bags_live_test', context=ros_context)
    got = []
    recorded = {'received': 0}
    ctrl_mode = {'mode': ''}
    node.create_subscription(TrackingMetrics, 'metrics', got.append, rc.METRICS_QOS)

    def on_diag(msg):
        for st in msg.status:
            if st.name.startswith('recorder'):
                values = {kv.key: kv.value for kv in st.values}
                recorded['received'] = int(values.get('received', 0))
            elif st.name.startswith('controller'):
                ctrl_mode['mode'] = {kv.key: kv.value for kv in st.values}.get('mode', '')
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, rc.DIAGNOSTICS_QOS)
    sp_pub = node.create_publisher(ForceSetpoint, 'force_setpoint', rc.SETPOINT_QOS)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    try:
        # every process up: the recorder and the metrics node see the setpoint publisher
        assert ros_helpers.spin_until(ex, lambda: sp_pub.get_subscription_count() >= 3, 30), \
            [p.poll() for p in procs]
        # ... and the recorder already writes the plant's streams (not only discovered them)
        assert ros_helpers.spin_until(ex, lambda: recorded['received'] > 3000, 30), recorded
        sp = ForceSetpoint()
        sp.header.stamp = node.get_clock().now().to_msg()
        sp.force = 40.0
        sp.curvature_radius = float('inf')
        sp_pub.publish(sp)
        # approach and ramp (slow on a loaded machine: wait for the controller's word), settle
        assert ros_helpers.spin_until(ex, lambda: ctrl_mode['mode'] == 'track', 30), ctrl_mode
        ros_helpers.spin_until(ex, lambda: False, 1.0)
        # a sine about 40 N (10 N, 1 Hz), published at 200 Hz with its derivatives
        t_sine = time.monotonic()
        w = 2 * math.pi

        def publish_sine():
            tt = time.monotonic() - t_sine
            m = ForceSetpoint()
            m.header.stamp = node.get_clock().now().to_msg()
            m.force = 40.0 + 10.0 * math.sin(w * tt)
            m.force_rate = 10.0 * w * math.cos(w * tt)
            m.force_accel = -10.0 * w * w * math.sin(w * tt)
            m.curvature_radius = float('inf')
            sp_pub.publish(m)
        node.create_timer(0.005, publish_sine)
        ros_helpers.spin_until(ex, lambda: False, 1.0)      # past the sine's start transient
        client = AsyncParameterClient(node, 'metrics')
        assert ros_helpers.spin_until(ex, client.services_are_ready, 10)
        fut = client.set_parameters([Parameter('window', value=599.0)])   # restart the window
        assert ros_helpers.spin_until(ex, fut.done, 10) and fut.result().results[0].successful
        t_reset = time.time()   # the node's window began just before this (in its post-set callback)

        def window_full():  # at least 3 s and 1500 samples since the reset (a loaded machine drops some)
            return time.time() > t_reset + 3.0 and any(
                m.samples >= 1500 and m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 > t_reset + 0.5
                for m in got[-3:])
        assert ros_helpers.spin_until(ex, window_full, 30), [m.samples for m in got[-5:]]
        plant.send_signal(signal.SIGINT)
        assert ros_helpers.spin_until(ex, lambda: plant.poll() is not None, 10)
        n = len(got)
        assert ros_helpers.spin_until(ex, lambda: len(got) > n + 2, 5)  # frozen window, published
        live = got[-1]
    finally:
        outs = {p.args[0]: ros_helpers.stop(p) for p in procs}
        ex.shutdown()
        node.destroy_node()
    for name, out in outs.items():
        assert 'Traceback' not in out, (name, out)
    from flap_force_control.bagio import open_reader
    reader = open_reader(bag)
    conn = [c for c in reader.connections if c.topic == '/force']
    first = next(iter(reader.messages(connections=conn)))
    stamp = reader.deserialize(first[2], first[0].msgtype).header.stamp
    reader.close()
    start = t_reset - (stamp.sec + stamp.nanosec * 1e-9)
    result = analyze_bag(bag, AnalysisOptions(start=start)).metrics
    print(f'metrics node: n={live.samples} mean|e|={live.mean_abs_error:.4f} rms={live.rms_error:.4f}'
          f' max={live.max_abs_error:.3f} tv={live.chattering_tv:.2f}')
    print(f'analyze_bag:  n={result.samples} mean|e|={result.mean_abs_error:.4f} '
          f'rms={result.rms_error:.4f} max={result.max_abs_error:.3f} tv={result.chattering_tv:.2f}')
    assert live.samples > 1000
    assert abs(result.samples - live.samples) <= 0.1 * live.samples
    assert result.mean_abs_error == pytest.approx(live.mean_abs_error, rel=0.10)
    assert result.rms_error == pytest.approx(live.rms_error, rel=0.10)
    assert 0.5 * live.max_abs_error <= result.max_abs_error <= 2.0 * live.max_abs_error
    assert result.chattering_tv == pytest.approx(live.chattering_tv, rel=0.25)
