"""plant_sim node.

Force follows the core, watchdog, parameters, refusals, topics in, subprocess run.

In-process tests put the node and a peer on one SingleThreadedExecutor of a private context and
spin until a predicate holds or a generous deadline passes (2 cores shared with other jobs: no
tight timing). The expected forces come from running the ROS-free core offline with the same
parameters.
"""
from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest
import ros_helpers

pytestmark = pytest.mark.ros


def core_steady_force(u_volts: float, seconds: float = 1.0, **changes) -> float:
    """Noise-free sensor force after ``seconds`` at a constant valve voltage, from rest [N]."""
    from flap_force_sim.params import PlantParams
    from flap_force_sim.plant import PneumaticPlant
    from flap_force_sim.plant_sim_node import SPECS_BY_NAME

    params = PlantParams().replace(sensor_noise_rms=0.0, **changes)
    plant = PneumaticPlant(params, seed=0, dt_sim=SPECS_BY_NAME['dt_sim'].default)
    for _ in range(int(round(seconds / 1e-3))):
        plant.step(u_volts, 1e-3)
    return float(plant.measure().force[0])


class Harness:
    """The node under test, a peer node with publishers/subscribers, and their executor."""

    def __init__(self, context, overrides=()):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient
        from sensor_msgs.msg import FluidPressure, JointState

        from flap_force_common import ros as rc
        from flap_force_msgs.msg import ForceSetpoint, ValveCommand
        from flap_force_sim.plant_sim_node import PlantSimNode

        params = [Parameter(k, value=v) for k, v in dict(overrides).items()]
        self.node = PlantSimNode(context=context, parameter_overrides=params)
        self.peer = Node('plant_sim_test_peer', context=context)
        self.force, self.pressure, self.cyl, self.diag, self.applied = [], [], [], [], []
        self.peer.create_subscription(ValveCommand, 'valve_applied', self.applied.append,
                                      rc.SENSOR_QOS)
        self.peer.create_subscription(WrenchStamped, 'force', self.force.append, rc.SENSOR_QOS)
        self.peer.create_subscription(FluidPressure, 'chamber_pressure', self.pressure.append,
                                      rc.SENSOR_QOS)
        self.peer.create_subscription(JointState, 'cylinder_state', self.cyl.append, rc.SENSOR_QOS)
        self.peer.create_subscription(DiagnosticArray, '/diagnostics', self.diag.append,
                                      rc.DIAGNOSTICS_QOS)
        self.cmd_pub = self.peer.create_publisher(ValveCommand, 'valve_command', rc.SENSOR_QOS)
        self.sp_pub = self.peer.create_publisher(ForceSetpoint, 'force_setpoint', rc.SETPOINT_QOS)
        self.js_pub = self.peer.create_publisher(JointState, 'joint_states', 10)
        self.voltage = None          # None: the peer sends no commands
        self.sent = 0
        self.last_sent = None
        self.peer.create_timer(0.01, self._send)   # a 100 Hz "controller"
        self.params = AsyncParameterClient(self.peer, 'plant_sim')
        self.ex = SingleThreadedExecutor(context=context)
        self.ex.add_node(self.node)
        self.ex.add_node(self.peer)
        assert self.spin_until(lambda: self.cmd_pub.get_subscription_count() > 0
                               and len(self.force) > 5, 10)

    def _send(self):
        from flap_force_msgs.msg import ValveCommand
        if self.voltage is None:
            return
        m = ValveCommand()
        m.header.stamp = self.peer.get_clock().now().to_msg()
        m.voltage = float(self.voltage)
        self.cmd_pub.publish(m)
        self.sent += 1
        self.last_sent = time.monotonic()

    def spin_until(self, predicate, timeout):
        return ros_helpers.spin_until(self.ex, predicate, timeout, step=0.005)

    def run_plant(self, seconds, timeout=None):
        """Spin until the plant has advanced ``seconds`` of plant time (deadline 10x + 5 s wall)."""
        t0 = self.node.plant.time
        return self.spin_until(lambda: self.node.plant.time - t0 >= seconds,
                               timeout or 10 * seconds + 5)

    def set_params(self, **values):
        from rclpy.parameter import Parameter
        assert self.params.wait_for_services(timeout_sec=10.0)
        fut = self.params.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        assert self.spin_until(fut.done, 10), 'set_parameters timed out'
        return fut.result().results

    def statuses(self, suffix):
        return [s for arr in self.diag for s in arr.status if s.name.endswith(suffix)]

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()


def _harness(context, command_timeout):
    h = Harness(context, {'command_timeout': command_timeout, 'diagnostics_period': 0.2})
    yield h
    h.close()


@pytest.fixture
def harness(ros_context):
    yield from _harness(ros_context, 0.5)


@pytest.fixture
def harness_100ms(ros_context):
    yield from _harness(ros_context, 0.1)


def test_topics_carry_units_frame_and_joint(harness):
    h = harness
    assert h.spin_until(lambda: h.pressure and h.cyl, 5)
    f, p, c = h.force[-1], h.pressure[-1], h.cyl[-1]
    assert f.header.frame_id == 'tool_contact'
    assert p.header.frame_id == 'tool_contact'
    np.testing.assert_allclose(p.fluid_pressure, 101325.0, rtol=1e-6)  # at rest, absolute [Pa]
    assert list(c.name) == ['spindle_slide'] and len(c.position) == 1 and len(c.velocity) == 1
    # touching the surface, mid-stroke [m]
    np.testing.assert_allclose(c.position[0], 0.025, atol=1e-6)


@pytest.fixture
def harness_patient(ros_context):
    # command_timeout 5 s: a stall of the test process (seen once, 0.51 s, in a fresh-clone run:
    # the peer's 100 Hz commands stopped, plant_sim went safe and the force fell to 120 N) must
    # not end the 8 V hold; the watchdog itself is tested below with 0.5 s and 0.1 s
    yield from _harness(ros_context, 5.0)


def test_force_rises_to_core_steady_state_at_8V(harness_patient):
    h = harness_patient
    expected = core_steady_force(8.0)
    h.voltage = 8.0
    assert h.spin_until(lambda: h.node.valve_state == 'active', 5)
    start = len(h.force)
    assert h.run_plant(1.0), 'plant did not advance 1 s of plant time in 15 s wall'
    got = np.array([m.wrench.force.z for m in h.force[start:]])
    assert got.size > 100, got.size
    assert got[:5].min() < 10.0, got[:5]              # it started near zero and rose
    np.testing.assert_allclose(got[-50:].mean(), expected, atol=1.0)  # sensor noise 0.1 N RMS
    assert expected > 150.0                           # the core's figure for the default plant
    # a stall of the shared machine may drop plant time (overruns); it must be counted, not hidden
    st = h.node.stats
    assert (st['overruns'] == 0) == (st['dropped_time'] == 0.0) and st['dropped_time'] >= 0.0, st


def test_zero_volts_keeps_force_near_zero(harness):
    h = harness
    h.voltage = 0.0
    assert h.spin_until(lambda: h.node.valve_state == 'active', 5)
    start = len(h.force)
    assert h.run_plant(0.5)
    got = np.array([m.wrench.force.z for m in h.force[start:]])
    assert got.size > 50
    assert np.abs(got).max() < 1.0, np.abs(got).max()   # 0.1 N RMS noise, zero contact force
    assert np.abs(got.mean()) < 0.1


def test_watchdog_applies_safe_state_and_resumes(harness_100ms):
    h = harness_100ms
    h.voltage = 8.0
    assert h.spin_until(lambda: h.node.valve_state == 'active', 5)
    assert h.run_plant(0.3)
    assert h.node.plant.pressure[0] > 5e5
    h.voltage = None                                   # the controller falls silent
    assert h.spin_until(lambda: h.node.valve_state == 'timeout', 10)
    # from the arrival of the last command to the safe state: command_timeout 0.1 s plus a generous
    # 0.5 s margin (one late tick on a loaded 2-core machine)
    latency = h.node.timeout_at - h.node._last_cmd_wall
    assert 0.1 <= latency < 0.1 + 0.5, latency
    # the plant time the last command acted for: the wall time up to the tick that tripped, less
    # what a late tick's catch-up dropped
    held = h.node.held_plant_time
    assert 0.0 < held <= latency + 0.002, (held, latency)
    print(f'watchdog tripped {latency * 1e3:.0f} ms after the last command arrived; the command '
          f'acted for {held * 1e3:.1f} ms of plant time')

    def said_so():
        return any(s.level == b'\x02' and 'command timeout' in s.message
                   for s in h.statuses('valve'))
    assert h.spin_until(said_so, 2), [s.message for s in h.statuses('valve')]
    assert h.node._u_cmd == 0.0
    assert h.run_plant(0.3)
    assert h.node.plant.pressure[0] < 2e5              # exhausting toward atmosphere
    h.voltage = 8.0                                    # resumes on the next command
    assert h.spin_until(lambda: h.node.valve_state == 'active', 5)
    n = len(h.diag)
    assert h.spin_until(lambda: len(h.diag) > n and h.statuses('valve')[-1].level == b'\x00', 5)
    assert h.node.stats['timeouts'] >= 1


def test_a_paused_process_pauses_the_simulated_valve_with_it(harness_100ms):
    """A process held up for 1 s pauses the ticks and the plant together.

    (What a Fast DDS publish blocked on a dead peer's lock does: RELIABILITY.md "The SIGKILL
    stall".) The watchdog trips late by the wall clock, but the last command acts for no more plant
    time than before the pause, and the catch-up after it is integrated with the safe voltage.
    """
    h = harness_100ms
    h.voltage = 8.0
    assert h.spin_until(lambda: h.node.valve_state == 'active', 5)
    assert h.run_plant(0.2)
    h.voltage = None
    t_pause = time.monotonic()
    since_cmd = t_pause - h.node._last_cmd_wall
    time.sleep(1.0)                                   # nothing of this process runs
    assert h.spin_until(lambda: h.node.valve_state == 'timeout', 10)
    # from the peer's last send: a command it sent before the pause may be taken from the queue
    # after it (seen under load), and it is judged by its stamp then
    latency = h.node.timeout_at - h.last_sent
    held = h.node.held_plant_time
    print(f'paused 1 s: watchdog tripped {latency:.3f} s after the last command by the wall '
          f'clock; the command acted for {held * 1e3:.1f} ms of plant time '
          f'({since_cmd * 1e3:.1f} ms of wall time passed between it and the pause)')
    assert latency >= 1.0
    # (+ the tick interval the command arrived in, which the plant integrates with it; before the
    # stamp check a command queued before the pause held the valve 148 ms of plant time here)
    assert held <= since_cmd + 0.02, (held, since_cmd)
    assert h.node.stats['overruns'] >= 1


def test_valve_applied_tells_what_the_valve_got_and_from_when(harness):
    from flap_force_msgs.msg import ValveCommand

    def ns(msg):
        return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

    h = harness
    # before the first command: the safe state, named 'waiting'
    assert h.spin_until(lambda: h.applied, 5)
    assert h.applied[-1].safe_state and h.applied[-1].fault == 'waiting'
    assert h.applied[-1].voltage == 0.0
    h.voltage = 8.0
    assert h.spin_until(lambda: h.applied and not h.applied[-1].safe_state, 5)
    n, m = len(h.applied), len(h.force)
    assert h.spin_until(lambda: len(h.applied) > n + 50 and len(h.force) > m + 50, 5)
    active = [a for a in h.applied[n:] if not a.safe_state]
    assert active and all(a.voltage == 8.0 and a.fault == '' for a in active)
    # each one is stamped at a tick: where the interval it was integrated over begins, the
    # stamp of the force sample one tick before the one it produced
    force_stamps = {ns(f) for f in h.force}
    got = [ns(a) for a in h.applied[n:]]
    assert sum(t in force_stamps for t in got) >= 0.9 * len(got)
    assert np.all(np.diff(got) > 0)
    # commanded safe: the controller's fault name travels on
    h.voltage = None
    cmd = ValveCommand()
    cmd.voltage, cmd.safe_state, cmd.fault = 9.0, True, 'stale_force'
    h.cmd_pub.publish(cmd)
    assert h.spin_until(lambda: h.applied and h.applied[-1].fault == 'stale_force', 5)
    assert h.applied[-1].safe_state and h.applied[-1].voltage == 0.0


def test_safe_state_and_non_finite_commands(harness):
    from flap_force_msgs.msg import ValveCommand

    h = harness
    m = ValveCommand()
    m.voltage = 9.0
    m.safe_state = True
    m.fault = 'stale_force'
    h.cmd_pub.publish(m)
    assert h.spin_until(lambda: h.node.valve_state == 'commanded_safe', 5)
    assert h.node._u_cmd == 0.0
    m = ValveCommand()
    m.voltage = math.nan
    h.cmd_pub.publish(m)
    assert h.spin_until(lambda: h.node.valve_state == 'bad_command', 5)
    assert h.node._u_cmd == 0.0
    assert h.spin_until(lambda: any(s.level == b'\x02' and 'non-finite' in s.message
                                    for s in h.statuses('valve')), 2)
    n = len(h.force)
    assert h.spin_until(lambda: len(h.force) > n + 20, 5)    # still publishing


def test_tilt_and_supply_pressure_take_effect(harness):
    h = harness
    # tilt 0: the cylinder points down; gravity presses the 3 kg slide on the surface
    h.voltage = 0.0
    res = h.set_params(tilt_angle=0.0)
    assert res[0].successful, res[0].reason
    np.testing.assert_allclose(h.node.plant.tilt_angle[0], 0.0, atol=1e-12)
    start = len(h.force)
    assert h.run_plant(0.5)
    got = np.array([m.wrench.force.z for m in h.force[start:]])
    # m g = 29.4 N less at most the 3 N breakaway friction that holds the slide
    np.testing.assert_allclose(got[-50:].mean(), 3.0 * 9.80665, atol=3.5)
    # supply pressure: the 8 V steady force follows the core's figure for the new supply
    res = h.set_params(tilt_angle=90.0, supply_pressure=5.0e5)
    assert all(r.successful for r in res), [r.reason for r in res]
    h.voltage = 8.0
    assert h.spin_until(lambda: h.node._u_cmd == 8.0, 5)
    start = len(h.force)
    assert h.run_plant(1.0)
    got = np.array([m.wrench.force.z for m in h.force[start:]])
    expected = core_steady_force(8.0, p_supply=5.0e5)
    np.testing.assert_allclose(got[-50:].mean(), expected, atol=1.5)
    assert expected < core_steady_force(8.0) - 40.0


def test_sensor_bias_rebuilds_core_and_keeps_state(harness):
    h = harness
    h.voltage = 0.0
    assert h.run_plant(0.2)
    t_before = h.node.plant.time
    res = h.set_params(sensor_bias=5.0, sensor_noise=0.0)
    assert all(r.successful for r in res), [r.reason for r in res]
    assert h.node.plant.time >= t_before                 # plant time continues
    start = len(h.force)
    assert h.run_plant(0.2)
    got = np.array([m.wrench.force.z for m in h.force[start + 5:]])
    np.testing.assert_allclose(got, 5.0, atol=1e-6)    # no noise, zero contact force, 5 N bias


@pytest.mark.parametrize('name, value, reason', [
    ('supply_pressure', -1.0e5, ''),                       # out of the descriptor range
    ('supply_pressure', 5.0e4, 'must exceed p_atm'),       # the core's cross-field rule
    ('tilt_angle', 400.0, ''),                             # out of range
    ('initial_gap', 0.03, 'surface_position'),             # behind the retracted end
    ('sensor_noise', math.nan, ''),                        # not a number
])
def test_bad_values_are_refused_with_reason(harness, name, value, reason):
    h = harness
    before = h.node.get_parameter(name).value
    res = h.set_params(**{name: value})[0]
    assert not res.successful
    assert res.reason, 'a refusal must say why'
    assert reason in res.reason, res.reason
    assert h.node.get_parameter(name).value == before
    np.testing.assert_allclose(h.node.params.p_supply, 7.0e5)
    n = len(h.force)
    assert h.spin_until(lambda: len(h.force) > n + 20, 5)   # keeps publishing


def test_read_only_parameter_is_refused(harness):
    res = harness.set_params(seed=3)[0]
    assert not res.successful
    assert harness.node.get_parameter('seed').value == 0


def test_setpoint_curvature_and_joint_state_tilt(harness):
    from sensor_msgs.msg import JointState

    from flap_force_msgs.msg import ForceSetpoint

    h = harness
    sp = ForceSetpoint()
    sp.force = 60.0
    sp.curvature_radius = 20.0                             # convex, 20 mm
    h.sp_pub.publish(sp)
    assert h.spin_until(lambda: h.node.plant.curvature_radius[0] == 0.02, 5)
    sp.curvature_radius = -5.0  # concave and tighter than the wheel: refused
    h.sp_pub.publish(sp)
    assert h.spin_until(lambda: any('refused' in s.message for s in h.statuses('contact')), 5)
    np.testing.assert_allclose(h.node.plant.curvature_radius[0], 0.02)
    res = h.set_params(follow_setpoint_curvature=False, curvature_radius=math.inf)
    assert all(r.successful for r in res), [r.reason for r in res]
    assert math.isinf(h.node.plant.curvature_radius[0])

    js = JointState()
    js.name = ['X', 'A']
    js.position = [0.1, -0.5]
    h.js_pub.publish(js)  # ignored while tilt_from_joint_states is false
    assert h.set_params(tilt_from_joint_states=True)[0].successful
    h.js_pub.publish(js)
    assert h.spin_until(lambda: abs(h.node.plant.tilt_angle[0] - (math.pi / 2 - 0.5)) < 1e-9, 5)
    assert h.set_params(tilt_from_joint_states=False)[0].successful
    np.testing.assert_allclose(h.node.plant.tilt_angle[0], math.pi / 2)


def test_path_file_gives_the_contact_the_paths_curvature_over_its_patch(ros_context):
    """With path_file the contact takes the path's curvature at force_setpoint.arc_length.

    Over the Hertz patch (``contact_patch`` hertz, the default) while pressed on the surface,
    at a point with ``contact_patch`` point; the message's own radius is not used. A malformed
    path file is refused at start naming its line.
    """
    from pathlib import Path

    from flap_force_common.path import PolishPath
    from flap_force_msgs.msg import ForceSetpoint
    from flap_force_sim.contact_patch import ContactPatch

    sample = Path(__file__).resolve().parents[1] / 'src/flap_force_control/paths/blade_section.csv'
    path = PolishPath.from_csv(sample)
    h = Harness(ros_context, {'path_file': str(sample), 'diagnostics_period': 0.2})
    try:
        h.voltage = 7.0                                   # pressed on the surface
        assert h.run_plant(0.5)
        d = float(h.node.plant.deformation[0])
        assert d > 0.0
        sp = ForceSetpoint()
        sp.force = 30.0
        sp.curvature_radius = 1e6                         # ignored with path_file
        s0 = 30.95                                        # mm, just past the edge (concave)
        sp.arc_length = s0
        h.sp_pub.publish(sp)
        assert h.spin_until(lambda: h.node._patch_half_width > 0.0, 5)
        r_patch = float(h.node.plant.curvature_radius[0])
        r_point = path.radius_at(s0 * 1e-3)
        a = h.node._patch_half_width
        expected = ContactPatch.from_path(path).radius(s0 * 1e-3, a)
        print(f'arc length {s0} mm: point radius {r_point * 1e3:.2f} mm, over the patch '
              f'(half-width {a * 1e3:.2f} mm) {r_patch * 1e3:.2f} mm')
        assert 0.1e-3 < a < 5e-3
        np.testing.assert_allclose(r_patch, expected, rtol=0.05)
        assert r_point < 0.0 < r_patch     # concave at the point, the nose within the patch
        assert h.spin_until(lambda: any(s.name.endswith('contact') and any(
            k.key == 'contact_patch' and k.value == 'hertz' for k in s.values)
            for s in h.statuses('contact')), 5)
        assert h.set_params(contact_patch='point')[0].successful
        sp.arc_length = s0 + 0.001
        h.sp_pub.publish(sp)
        assert h.spin_until(lambda: h.node._patch_half_width == 0.0, 5)
        assert h.spin_until(lambda: abs(h.node.plant.curvature_radius[0] - r_point)
                            < 0.02 * abs(r_point), 5), h.node.plant.curvature_radius
        bad = h.set_params(contact_patch='area')[0]
        assert not bad.successful and 'contact_patch' in bad.reason
    finally:
        h.close()


def test_a_malformed_path_file_is_refused_at_start(ros_context, tmp_path):
    from rclpy.parameter import Parameter

    from flap_force_sim.plant_sim_node import PlantSimNode

    bad = tmp_path / 'bad.csv'
    bad.write_text('x,y,z\n0,0,0\n1,0,zero\n')
    with pytest.raises(ValueError, match='bad.csv:3: non-numeric'):
        PlantSimNode(context=ros_context, parameter_overrides=[Parameter('path_file',
                                                                          value=str(bad))])


def test_reset_service_returns_plant_to_rest(harness):
    from std_srvs.srv import Trigger

    h = harness
    h.voltage = 8.0
    assert h.run_plant(0.3)
    h.voltage = 0.0
    name = h.node.get_fully_qualified_name() + '/reset'   # ~/reset: private to the node
    assert name == '/plant_sim/reset'
    cli = h.peer.create_client(Trigger, name)
    assert cli.wait_for_service(timeout_sec=10.0)
    h.voltage = None
    fut = cli.call_async(Trigger.Request())
    assert h.spin_until(fut.done, 10)
    assert fut.result().success, fut.result().message
    np.testing.assert_allclose(h.node.plant.pressure[0], 101325.0, rtol=1e-3)
    assert h.node.plant.time < 0.5
    assert h.node.stats['ticks'] < h.node.values['sensor_rate']    # counters cleared by the reset


def test_start_up_refuses_bad_combination(ros_context):
    from rclpy.parameter import Parameter

    from flap_force_sim.plant_sim_node import PlantSimNode
    with pytest.raises(ValueError, match='p_supply'):
        PlantSimNode(context=ros_context, parameter_overrides=[
            Parameter('supply_pressure', value=9.0e4)])


def test_shipped_yaml_matches_declarations():
    from flap_force_control.tools.param_yaml import load_flat
    from flap_force_sim.plant_sim_node import SPECS
    path = ros_helpers.ROOT / 'src' / 'flap_force_sim' / 'config' / 'plant_sim.yaml'
    assert load_flat(path, 'plant_sim') == {s.name: s.default for s in SPECS}


def test_params_file_sets_defaults_and_explicit_parameters_win(ros_context, tmp_path):
    from rclpy.parameter import Parameter

    from flap_force_sim.plant_sim_node import PlantSimNode
    path = tmp_path / 'plant.yaml'
    path.write_text('plant:\n  p_supply: 6.0e+5\n  mass: 4.0\n  sensor_bias: 2.0\n'
                    '  contact:\n    damping_ratio: 0.2\n')
    node = PlantSimNode(context=ros_context, parameter_overrides=[
        Parameter('params_file', value=str(path)), Parameter('sensor_bias', value=-1.0)])
    try:
        assert node.get_parameter('supply_pressure').value == 6.0e5   # from the file
        assert node.params.mass == 4.0 and node.params.contact.damping_ratio == 0.2
        assert node.get_parameter('sensor_bias').value == -1.0        # the explicit value wins
        assert node.params.sensor_bias == -1.0
    finally:
        node.destroy_node()
    path.write_text('plant:\n  not_a_field: 1.0\n')
    with pytest.raises(ValueError, match='not_a_field'):
        PlantSimNode(context=ros_context, parameter_overrides=[
            Parameter('params_file', value=str(path))])
    with pytest.raises(ValueError, match='cannot read'):
        PlantSimNode(context=ros_context, parameter_overrides=[
            Parameter('params_file', value=str(tmp_path / 'missing.yaml'))])


def test_installed_executable_publishes_and_stops_cleanly(domain_id, ros_context):
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from flap_force_common import ros as rc

    proc = ros_helpers.start('flap_force_sim', 'plant_sim', domain_id)
    node = Node('plant_sim_rate_probe', context=ros_context)
    arrivals = []
    node.create_subscription(WrenchStamped, 'force', lambda m: arrivals.append(time.monotonic()),
                             rc.SENSOR_QOS)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    try:
        assert ros_helpers.spin_until(ex, lambda: len(arrivals) > 20 or proc.poll() is not None, 30)
        assert proc.poll() is None, proc.stdout.read()
        n0, t0 = len(arrivals), time.monotonic()
        ros_helpers.spin_until(ex, lambda: False, 3.0)
        rate = (len(arrivals) - n0) / (time.monotonic() - t0)
        print(f'plant_sim force received at {rate:.0f} Hz (sensor_rate 1000 Hz)')
        # generous: a 1 kHz best-effort stream seen by a Python subscriber on a shared 2-core
        # machine
        assert rate > 200.0, rate
    finally:
        out = ros_helpers.stop(proc, signal.SIGINT)
        ex.shutdown()
        node.destroy_node()
    assert proc.returncode == 0, out
    assert 'Traceback' not in out, out
