"""Tests of the setpoint_generator node.

Profiles, path mode on the sample blade, transient local, refusals, CNC progress.

The node runs in-process on one executor (and one subprocess of the installed executable for the
start-up refusal). Its ROS-free core (specs, build(), SetpointRunner) is tested in
tests/test_setpoint_runner.py, without rclpy.
Timing bounds are generous (2 shared cores): no test asserts on how fast a message arrives, only
that it arrives within a deadline of several seconds.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import ros_helpers

pytestmark = pytest.mark.ros

MM = 1e-3


# ------------------------------------------------------------------------------ in-process node
class Rig:
    """The generator plus a peer node that listens to force_setpoint and /diagnostics."""

    def __init__(self, ros_context, **overrides):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.parameter import Parameter

        from flap_force_common import ros as rc
        from flap_force_control.nodes.setpoint_node import SetpointGenerator
        from flap_force_msgs.msg import ForceSetpoint

        params = {'rate': 200.0, 'diagnostics_period': 0.2, **overrides}
        self.node = SetpointGenerator(context=ros_context, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        self.peer = Node('setpoint_test_peer', context=ros_context)
        self.sp, self.diag = [], []
        self.peer.create_subscription(ForceSetpoint, 'force_setpoint', self.sp.append,
                                      rc.SETPOINT_QOS)
        self.peer.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag,
                                      rc.DIAGNOSTICS_QOS)
        self.ex = SingleThreadedExecutor(context=ros_context)
        self.ex.add_node(self.node)
        self.ex.add_node(self.peer)
        self.context = ros_context

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name.startswith('setpoint_generator'):
                self.diag.append((st.level, st.message, {kv.key: kv.value for kv in st.values}))

    def spin_until(self, predicate, timeout=10.0):
        return ros_helpers.spin_until(self.ex, predicate, timeout)

    def collect(self, n, timeout=10.0):
        start = len(self.sp)
        assert self.spin_until(lambda: len(self.sp) >= start + n, timeout), \
            f'only {len(self.sp) - start} of {n} setpoints in {timeout} s'
        return self.sp[start:]

    def set(self, **values):
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient
        client = AsyncParameterClient(self.peer, 'setpoint_generator')
        assert client.wait_for_services(timeout_sec=5.0)
        fut = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        assert self.spin_until(fut.done, 10.0)
        return fut.result().results

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()


@pytest.fixture
def rig_factory(ros_context):
    rigs = []

    def make(**overrides):
        rig = Rig(ros_context, **overrides)
        rigs.append(rig)
        return rig
    yield make
    for rig in rigs:
        rig.close()


def test_step_mode(rig_factory):
    rig = rig_factory(mode='step', start_delay=0.3, **{'step.rise_time': 0.1,
                                                       'step.amplitude': 60.0})
    msgs = rig.collect(160)  # 0.8 s at 200 Hz
    F = np.array([m.force for m in msgs])
    dF = np.array([m.force_rate for m in msgs])
    ddF = np.array([m.force_accel for m in msgs])
    assert np.all(np.isfinite(F) & np.isfinite(dF) & np.isfinite(ddF))
    assert F[0] == 0.0 and F[-1] == pytest.approx(60.0)
    assert 0.0 < dF.max() <= 1.875 * 60.0 / 0.1 * (1 + 1e-9)  # quintic smooth step peak rate
    assert np.abs(ddF).max() <= 5.774 * 60.0 / 0.1 ** 2 * 1.001
    assert np.all(np.diff(F) >= -1e-12)
    assert all(m.arc_length == 0.0 and math.isinf(m.curvature_radius) for m in msgs)
    assert msgs[0].header.frame_id == 'tool_contact'


def test_sine_about_preload(rig_factory):
    A, P, f = 20.0, 70.0, 2.0
    rig = rig_factory(mode='sine', **{'sine.preload': P, 'sine.amplitude': A,
                                      'sine.frequency': f})
    msgs = rig.collect(100)
    F = np.array([m.force for m in msgs])
    dF = np.array([m.force_rate for m in msgs])
    ddF = np.array([m.force_accel for m in msgs])
    w = 2 * math.pi * f
    # on the sine: ((F - P)/A)^2 + (dF/(A w))^2 = 1 and ddF = -w^2 (F - P)
    np.testing.assert_allclose(((F - P) / A) ** 2 + (dF / (A * w)) ** 2, 1.0, atol=1e-9)
    np.testing.assert_allclose(ddF, -w ** 2 * (F - P), atol=1e-6)
    assert F.min() >= P - A - 1e-9 and F.max() <= P + A + 1e-9
    assert F.max() - F.min() > A  # covers more than half the swing in 0.5 s


def _diag_value(rig, key):
    return rig.diag[-1][2][key] if rig.diag else None


def test_path_mode_on_sample_blade(rig_factory):
    # 24.2 s / 40 = 0.6 s; shaping filter: the reference filter's limits (checked below)
    rig = rig_factory(mode='path', feed_override=40.0, at_end='end_force', shaping='filter')
    assert rig.spin_until(lambda: _diag_value(rig, 'path_complete') == 'true', 20.0)
    msgs = list(rig.sp)
    s = np.array([m.arc_length for m in msgs])
    R = np.array([m.curvature_radius for m in msgs])
    F = np.array([m.force for m in msgs])
    L = rig.node.runner.path.length / MM
    assert np.all(np.diff(s) >= 0.0)
    assert s[-1] == pytest.approx(L)
    assert np.any(np.isfinite(R) & (R > 0)) and np.any(np.isfinite(R) & (R < 0))
    first_convex = np.argmax(R > 0)
    last_concave = len(R) - 1 - np.argmax(R[::-1] < 0)
    assert first_convex < last_concave  # back (convex) first, basin (concave) later
    on_path = s < L
    assert np.all((F[on_path] >= 10.0 - 1e-6) & (F[on_path] <= 150.0 + 1e-6))
    assert np.all(np.abs([m.force_rate for m in msgs]) <= 200.0 + 1e-6)
    vals = rig.diag[-1][2]
    assert float(vals['progress']) == pytest.approx(1.0)
    assert vals['mode'] == 'path' and vals['passes'] == '1'
    assert {'force_limited', 'rate_limited', 'accel_limited'} <= set(vals)
    progress = [float(d[2]['progress']) for d in rig.diag]
    assert all(0.0 <= p <= 1.0 for p in progress)
    # the leading edge asks more than the actuator gives: said on /diagnostics, with the feed
    # override that would make the path feasible (the same core function as the harness)
    assert vals['shaping'] == 'filter' and vals['path_feasible'] == 'false'
    assert float(vals['feed_override_needed']) == pytest.approx(
        rig.node.runner.ps.feasibility(40.0)['feed_override_needed'])
    assert float(vals['feed_override_needed']) < 40.0
    assert any(d[0] == b'\x01' and 'feed_override_needed' in d[1] for d in rig.diag)


def test_path_mode_with_preview_shaping(rig_factory):
    rig = rig_factory(mode='path', feed_override=40.0, at_end='hold', shaping='preview',
                      shaping_margin=0.5)
    assert rig.spin_until(lambda: _diag_value(rig, 'path_complete') == 'true', 20.0)
    msgs = list(rig.sp)
    ps = rig.node.runner.ps
    s = np.array([m.arc_length for m in msgs]) * MM
    F = np.array([m.force for m in msgs])
    Fs, _, _ = ps.shaped_at(s, 40.0)
    locked = np.abs(F - Fs) < 1e-9
    assert locked.mean() > 0.5          # published as shaped once joined (not filtered)
    # shaped to the actuator's rates, not the reference filter's 200 N/s
    assert np.abs([m.force_rate for m in msgs]).max() > 400.0
    assert rig.diag[-1][2]['shaping'] == 'preview'


def test_late_subscriber_gets_last_setpoint(rig_factory, ros_context):
    from rclpy.node import Node

    from flap_force_common import ros as rc
    from flap_force_msgs.msg import ForceSetpoint
    rig = rig_factory(mode='step', rate=20.0, **{'step.amplitude': 42.0})
    rig.collect(3)
    rig.ex.remove_node(rig.node)  # the generator falls silent; only its history remains
    late = Node('late_listener', context=ros_context)
    got = []
    late.create_subscription(ForceSetpoint, 'force_setpoint', got.append, rc.SETPOINT_QOS)
    rig.ex.add_node(late)
    try:
        assert rig.spin_until(lambda: len(got) >= 1, 10.0)
        assert got[0].force == pytest.approx(42.0)
        assert got[0].header.stamp == rig.sp[-1].header.stamp
    finally:
        rig.ex.remove_node(late)
        late.destroy_node()


BAD_CSV = """# a path with a typo on line 8
x,y,z
0.0,0.0,0.0
1.0,0.0,0.0
2.0,0.1,0.0
3.0,0.3,0.0
4.0,0.6,0.0
5.0,oops,0.0
6.0,1.5,0.0
"""


def test_runtime_bad_path_refused_and_publishing_continues(rig_factory, tmp_path):
    bad = tmp_path / 'bad_path.csv'
    bad.write_text(BAD_CSV)
    rig = rig_factory(mode='path')
    rig.collect(5)
    old_file = rig.node.build.path_file
    res = rig.set(path_file=str(bad))[0]
    assert not res.successful
    assert 'bad_path.csv:8:' in res.reason and 'oops' in res.reason
    msgs = rig.collect(20)  # still publishing
    assert all(math.isfinite(m.force) for m in msgs)
    assert rig.node.get_parameter('path_file').value == ''
    assert rig.node.build.path_file == old_file
    assert rig.spin_until(lambda: any('bad_path.csv:8' in d[2].get('last_refused', '')
                                      for d in rig.diag), 5.0)
    # a good file is accepted and restarts the path at its start
    good = tmp_path / 'good_path.csv'
    good.write_text(BAD_CSV.replace('oops', '1.0'))
    assert rig.set(path_file=str(good))[0].successful
    assert rig.node.build.path_file == str(good)
    assert rig.collect(3)[-1].arc_length < 1.0


def test_runtime_core_refusal_names_reason(rig_factory):
    rig = rig_factory(mode='sine')
    res = rig.set(**{'sine.amplitude': 90.0})[0]
    assert not res.successful and 'preload' in res.reason
    assert rig.node.runner.profiles['sine'].amplitude == 60.0
    res = rig.set(f_min=200.0)[0]
    assert not res.successful and 'f_max' in res.reason
    assert rig.set(mode='step')[0].successful  # and a mode switch applies at once
    assert rig.node.runner.config.mode == 'step'
    t0 = rig.node.runner.t0
    rig.collect(2)
    assert rig.set(mode='step')[0].successful  # the same mode again restarts the profile clock
    assert rig.node.runner.t0 > t0


def test_startup_with_bad_file_exits_2(domain_id, tmp_path):
    bad = tmp_path / 'bad_path.csv'
    bad.write_text(BAD_CSV)
    proc = ros_helpers.start('flap_force_control', 'setpoint_generator', domain_id,
                             ['--ros-args', '-p', f'path_file:={bad}'])
    try:
        code = proc.wait(timeout=30)
    finally:
        out = ros_helpers.stop(proc)
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert code == 2, out
    assert len(lines) == 1, out
    assert f'{bad}:8:' in lines[0] and 'oops' in lines[0]


def test_joint_states_progress_is_monotone(rig_factory):
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    rig = rig_factory(mode='path', progress_source='joint_states', joint_x='X', joint_y='Y',
                      joint_z='Z')
    path = rig.node.runner.path
    pub = rig.peer.create_publisher(JointState, 'joint_states', QoSProfile(depth=10))
    assert rig.spin_until(lambda: pub.get_subscription_count() > 0, 5.0)

    def send(s):
        x, y, z = path.position_at(s)
        msg = JointState(name=['C', 'X', 'Y', 'Z', 'A'], position=[0.0, x, y, z, 0.0])
        n0 = rig.node.runner.positions_used
        pub.publish(msg)
        assert rig.spin_until(lambda: rig.node.runner.positions_used > n0, 5.0)
        return rig.collect(2)[-1].arc_length

    got = [send(s) for s in np.linspace(0.0, 20e-3, 9)]
    np.testing.assert_allclose(got, np.linspace(0.0, 20.0, 9), atol=0.02)  # mm
    back = send(5e-3)  # the CNC steps back 15 mm: progress holds
    assert back == pytest.approx(got[-1], abs=1e-9)
    forward = send(22e-3)
    assert forward == pytest.approx(22.0, abs=0.02)
    # a message without the configured joints is reported, and progress holds
    pub.publish(JointState(name=['U', 'V'], position=[0.0, 0.0]))
    assert rig.spin_until(lambda: any('lacks' in d[1] for d in rig.diag), 5.0)
    assert rig.collect(2)[-1].arc_length == pytest.approx(forward, abs=1e-9)
