"""Tests of the controller node, in process.

Safety (watchdog, NaN, implausible force, stamps), parameters, bumpless switch, tare, diagnostics;
the loop tests run with both triggers (``sample``: the loop runs on each force sample; ``timer``).
"""
from __future__ import annotations

import math
import re

import pytest
import ros_helpers

pytestmark = pytest.mark.ros


WATCHDOG = 0.3  # [s]
TRIGGERS = ('sample', 'timer')


class Rig:
    """Controller node plus a peer that plays sensor and setpoint generator at 1 kHz."""

    def __init__(self, context, overrides=(), trigger='sample'):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.parameter import Parameter

        from flap_force_common import ros as rc
        from flap_force_control.nodes.controller_node import ControllerNode
        from flap_force_msgs.msg import ControllerState, ForceSetpoint, ValveCommand

        # The node and its fake sensor share one executor with two 1 kHz timers: on a loaded
        # machine a 50 ms gap happens, so the rig's watchdog is 0.3 s unless a test says otherwise.
        overrides = {'watchdog_timeout': WATCHDOG, 'trigger': trigger, **dict(overrides)}
        self.node = ControllerNode(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in overrides.items()])
        self.peer = Node('controller_test_peer', context=context)
        self.force = None          # value the fake sensor publishes (None: silent)
        self.stamp_shift = 0       # added to the fake sensor's stamps [ns]
        self.stamp_fixed = None    # every stamp this value [ns] instead (None: the clock's)
        self.last_stamp = None     # of the latest sample published [ns]
        self.commands, self.states, self.diags = [], [], []
        self.peer.create_subscription(ValveCommand, 'valve_command', self.commands.append,
                                      rc.SENSOR_QOS)
        self.peer.create_subscription(ControllerState, 'controller_state', self.states.append,
                                      rc.SENSOR_QOS)
        self.peer.create_subscription(DiagnosticArray, '/diagnostics', self.diags.append,
                                      rc.DIAGNOSTICS_QOS)
        self.force_pub = self.peer.create_publisher(WrenchStamped, 'force', rc.SENSOR_QOS)
        self.sp_pub = self.peer.create_publisher(ForceSetpoint, 'force_setpoint', rc.SETPOINT_QOS)
        self.peer.create_timer(1e-3, self._publish_force)
        self.ex = SingleThreadedExecutor(context=context)
        self.ex.add_node(self.node)
        self.ex.add_node(self.peer)
        self._WrenchStamped = WrenchStamped
        self._ForceSetpoint = ForceSetpoint

    def _publish_force(self):
        if self.force is not None:
            ns = self.stamp_fixed
            if ns is None:
                ns = self.peer.get_clock().now().nanoseconds + self.stamp_shift
            self.sample(self.force, ns)

    def sample(self, force, stamp_ns):
        """Publish one force sample stamped ``stamp_ns``."""
        m = self._WrenchStamped()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        m.wrench.force.z = float(force)
        self.force_pub.publish(m)
        self.last_stamp = int(stamp_ns)

    def now_ns(self):
        return self.peer.get_clock().now().nanoseconds

    def diag_values(self):
        """Values of the latest /diagnostics status of the controller ({} before one)."""
        for a in reversed(self.diags):
            for st in a.status:
                if 'force loop' in st.name:
                    return {kv.key: kv.value for kv in st.values}
        return {}

    def setpoint(self, force):
        m = self._ForceSetpoint()
        m.force = float(force)
        self.sp_pub.publish(m)

    def spin(self, predicate, timeout):
        return ros_helpers.spin_until(self.ex, predicate, timeout)

    def spin_for(self, seconds):
        import time
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.001)

    def errors(self, name):
        return [s for a in self.diags for s in a.status if s.level == b'\x02' and name in s.message]

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()


@pytest.fixture(params=TRIGGERS)
def rig(ros_context, request):
    r = Rig(ros_context, trigger=request.param)
    yield r
    r.close()


def test_without_sensor_the_valve_is_safe_and_says_so(rig):
    assert rig.spin(lambda: len(rig.commands) > 20 and rig.errors('stale_force'), 5)
    assert all(c.safe_state and c.voltage == 0.0 and c.fault == 'stale_force'
               for c in rig.commands[-10:])


def test_soft_touch_engages_and_pushes_towards_the_surface(rig):
    rig.force = 0.0
    rig.setpoint(60.0)
    assert rig.spin(lambda: rig.node.last_mode == 'approach', 5), rig.node.last_mode
    rig.spin_for(0.2)
    assert rig.spin(lambda: rig.states and not rig.states[-1].safe_state, 2), rig.node.last_fault
    st = rig.states[-1]
    assert st.controller == 'afsmc'
    assert 0.0 < st.reference <= 5.0 + 1e-9  # approach force, not the 60 N setpoint
    assert rig.commands[-1].voltage > 5.0    # intake: the cylinder pushes


@pytest.mark.parametrize('bad, fault', [(math.nan, 'non_finite_force'),
                                        (math.inf, 'non_finite_force'),
                                        (500.0, 'force_limit'),
                                        (-50.0, 'implausible_force')])
def test_bad_measurement_gives_safe_state_and_diagnostic(rig, bad, fault):
    rig.force = 20.0
    rig.setpoint(20.0)
    assert rig.spin(lambda: rig.node.last_mode in ('ramp', 'track'), 5)
    rig.force = bad
    assert rig.spin(lambda: rig.commands and rig.commands[-1].safe_state
                    and rig.commands[-1].fault == fault, 2)
    assert rig.commands[-1].voltage == 0.0
    assert rig.spin(lambda: rig.errors(fault), 2)
    # healthy again: resumes after the hold, through the ramp (not straight to the setpoint)
    rig.force = 20.0
    assert rig.spin(lambda: rig.node.last_mode in ('approach', 'ramp', 'track'), 3)
    assert rig.spin(lambda: not rig.commands[-1].safe_state, 2)


def test_stale_sensor_gives_safe_state_within_watchdog(rig):
    import time
    rig.force = 20.0
    rig.setpoint(20.0)
    assert rig.spin(lambda: rig.node.last_mode in ('ramp', 'track'), 5)
    rig.force = None
    t0 = time.monotonic()
    assert rig.spin(lambda: rig.node.last_fault == 'stale_force', 2)
    # the rig's watchdog plus a generous scheduling margin for a shared machine
    assert time.monotonic() - t0 < WATCHDOG + 0.5
    assert rig.spin(lambda: rig.commands[-1].safe_state and rig.errors('stale_force'), 2)


def test_bad_parameters_refused_with_reason_and_node_keeps_publishing(rig):
    from rclpy.parameter import Parameter
    node = rig.node
    res = node.set_parameters([Parameter('contact_threshold', value=50.0)])[0]
    assert (not res.successful and 'contact_threshold' in res.reason
            and 'approach_force' in res.reason)
    assert node.get_parameter('contact_threshold').value == 2.0
    assert node.supervisor.config.contact_threshold == 2.0
    res = node.set_parameters([Parameter('afsmc.widths_1', value=[1.0, 2.0])])[0]
    assert not res.successful and res.reason, res
    res = node.set_parameters([Parameter('controller_type', value='lqr')])[0]
    assert not res.successful and 'lqr' in res.reason
    res = node.set_parameters([Parameter('valve.command_min', value=9.0),
                               Parameter('valve.command_max', value=8.0)])[0]
    assert not res.successful
    res = node.set_parameters([Parameter('afsmc.c1', value=25.0)])[0]
    assert res.successful and node.law.config.c1 == 25.0
    n = len(rig.commands)
    assert rig.spin(lambda: len(rig.commands) > n + 50, 3)


@pytest.mark.parametrize('trigger', TRIGGERS)
@pytest.mark.parametrize('start, target', [('afsmc', 'pid'), ('pid', 'smc_sat'),
                                           ('smc_sgn', 'afsmc')])
def test_switch_at_runtime_is_bumpless(ros_context, start, target, trigger):
    from rclpy.parameter import Parameter
    # watchdog 1 s: a loaded machine stalls this process for up to 0.2 s; not what is tested here
    rig = Rig(ros_context, {'controller_type': start, 'watchdog_timeout': 1.0}, trigger=trigger)
    try:
        rig.force = 30.0
        rig.setpoint(30.0)
        assert rig.spin(lambda: rig.node.last_mode == 'track', 5)
        rig.spin_for(0.3)
        before = rig.node.last_command
        res = rig.node.set_parameters([Parameter('controller_type', value=target)])[0]
        assert res.successful
        n = rig.node.loop_count
        assert rig.spin(lambda: rig.node.loop_count > n, 2)
        after = rig.node.last_command
        assert rig.states[-1].controller == target or rig.node.values['controller_type'] == target
        assert abs(after - before) < 0.3, (before, after)   # stated bound: 0.3 V
    finally:
        rig.close()


def test_tare_removes_offset_and_is_refused_while_engaged(rig):
    from std_srvs.srv import Trigger
    rig.force = 3.0   # wheel off the part, sensor offset 3 N
    client = rig.peer.create_client(Trigger, '/controller/tare')
    assert rig.spin(lambda: client.service_is_ready() and len(rig.node._raw) >= 200, 5)
    fut = client.call_async(Trigger.Request())
    assert rig.spin(fut.done, 5)
    assert fut.result().success, fut.result().message
    assert abs(rig.node.tare_offset - 3.0) < 1e-9
    # states published before the tare may still be in flight: judge only those stamped after it
    tared_at = rig.node.get_clock().now().nanoseconds

    def stamp(st):
        return st.header.stamp.sec * 1_000_000_000 + st.header.stamp.nanosec

    rig.setpoint(20.0)
    assert rig.spin(lambda: rig.node.last_mode in ('approach', 'ramp'), 5)
    assert rig.spin(lambda: rig.states and stamp(rig.states[-1]) > tared_at, 2)
    assert abs(rig.states[-1].measured) < 1e-9
    fut = client.call_async(Trigger.Request())
    assert rig.spin(fut.done, 5)
    assert not fut.result().success and 'engaged' in fut.result().message


def test_gravity_compensation_from_joint_states(ros_context):
    from sensor_msgs.msg import JointState
    rig = Rig(ros_context, {'tool_mass': 1.0, 'tilt_source': 'joint_states'})
    try:
        pub = rig.peer.create_publisher(JointState, 'joint_states', 10)
        rig.force = -9.80665  # hanging straight down (A = 0): the sensor sees -m g
        js = JointState(name=['X', 'A'], position=[0.0, 0.0])
        assert rig.spin(lambda: (pub.publish(js), rig.node._joint_tilt == 0.0)[1], 3)
        assert rig.spin(lambda: rig.states and abs(rig.states[-1].measured) < 1e-9, 3)
    finally:
        rig.close()


def test_installed_executable_takes_params_file_and_parameter_services(domain_id, ros_context,
                                                                       tmp_path):
    """Start the installed controller with a params file; change and refuse gains remotely.

    The gains are changed and refused over the parameter services, as `ros2 param set` does.
    """
    import signal

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    src = (ros_helpers.ROOT / 'src' / 'flap_force_control' / 'config'
           / 'controller.yaml').read_text()
    params = tmp_path / 'controller.yaml'
    params.write_text(src.replace('controller_type: "afsmc"', 'controller_type: "pid"'))
    proc = ros_helpers.start('flap_force_control', 'controller', domain_id,
                             ['--ros-args', '--params-file', str(params)])
    node = Node('param_client_test', context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    try:
        client = AsyncParameterClient(node, 'controller')
        assert ros_helpers.spin_until(ex, lambda: client.services_are_ready(), 20), \
            proc.stdout.read() if proc.poll() is not None else 'no parameter services'
        fut = client.get_parameters(['controller_type', 'pid.kp'])
        assert ros_helpers.spin_until(ex, fut.done, 5)
        assert fut.result().values[0].string_value == 'pid'
        fut = client.set_parameters([Parameter('pid.kp', value=0.05)])
        assert ros_helpers.spin_until(ex, fut.done, 5)
        assert fut.result().results[0].successful
        fut = client.set_parameters([Parameter('pid.kp', value=-1.0)])
        assert ros_helpers.spin_until(ex, fut.done, 5)
        r = fut.result().results[0]
        assert not r.successful and r.reason
        fut = client.get_parameters(['pid.kp'])
        assert ros_helpers.spin_until(ex, fut.done, 5)
        assert fut.result().values[0].double_value == 0.05
        assert proc.poll() is None
    finally:
        out = ros_helpers.stop(proc, signal.SIGINT)
        ex.shutdown()
        node.destroy_node()
    assert proc.returncode == 0, out
    assert 'Traceback' not in out, out


@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM'])
def test_stopping_the_controller_leaves_the_valve_safe(domain_id, ros_context, sig):
    """SIGINT/SIGTERM: the controller commands the safe state once more and exits 0.

    The running tick finishes, the controller commands the safe state once more (fault
    ``controller_stopped``) and exits 0 without a FATAL or a traceback, also while its 1 kHz loop
    runs against a sensor (the signal then lands inside a callback).
    """
    import signal

    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from flap_force_common import ros as rc
    from flap_force_msgs.msg import ValveCommand

    proc = ros_helpers.start('flap_force_control', 'controller', domain_id)
    node = Node('controller_stop_probe', context=ros_context)
    cmds = []
    node.create_subscription(ValveCommand, 'valve_command', cmds.append, rc.SENSOR_QOS)
    force = node.create_publisher(WrenchStamped, 'force', rc.SENSOR_QOS)

    def publish_force():
        m = WrenchStamped()
        m.header.stamp = node.get_clock().now().to_msg()
        m.wrench.force.z = 10.0
        force.publish(m)
    node.create_timer(0.001, publish_force)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    try:
        assert ros_helpers.spin_until(ex, lambda: len(cmds) > 200, 30), \
            proc.stdout.read() if proc.poll() is not None else 'no valve_command'
        assert not any(c.fault == 'controller_stopped' for c in cmds)
        proc.send_signal(getattr(signal, sig))
        assert ros_helpers.spin_until(ex, lambda: proc.poll() is not None, 10)
        ros_helpers.spin_until(ex, lambda: any(c.fault == 'controller_stopped' for c in cmds), 2)
    finally:
        out = ros_helpers.stop(proc)
        ex.shutdown()
        node.destroy_node()
    assert proc.returncode == 0, out
    assert 'Traceback' not in out and '[FATAL]' not in out, out
    last = [c for c in cmds if c.fault == 'controller_stopped']
    assert last and last[-1].safe_state and last[-1].voltage == 0.0, [c.fault for c in cmds[-5:]]


def test_every_gain_of_the_laws_is_a_parameter():
    """Each field of the laws' configurations is a node parameter, except the documented ones.

    The exceptions are ``smc.switching`` (set by controller_type) and ``afsmc.law`` (the paper's
    printed, divergent signs are for offline demonstration only, never on the cell).
    """
    from dataclasses import fields

    from flap_force_control.controllers import (
        AFSMCConfig,
        DeadbandConfig,
        NominalModel,
        PIDConfig,
        RateFilterConfig,
        SMCConfig,
    )
    from flap_force_control.nodes.controller_node import _specs
    names = {s.name for s in _specs()}
    excluded = {'smc.switching', 'afsmc.law'}
    for prefix, cls in (('pid.', PIDConfig), ('smc.', SMCConfig), ('afsmc.', AFSMCConfig),
                        ('valve.', DeadbandConfig), ('rate_filter.', RateFilterConfig),
                        ('nominal.', NominalModel)):
        missing = {prefix + f.name for f in fields(cls)} - names - excluded
        assert not missing, missing


def _set_remote(rig, client, params):
    """Make one rcl_interfaces/srv/SetParameters call from the peer.

    As `ros2 param set` (and, one parameter after another, `ros2 param load`) make it.
    """
    from rcl_interfaces.srv import SetParameters
    req = SetParameters.Request()
    req.parameters = [p.to_parameter_msg() for p in params]
    fut = client.call_async(req)
    assert rig.spin(fut.done, 5)
    return fut.result().results


def test_list_gains_change_over_the_parameter_services(ros_context):
    """Remote double[] values, which rclpy hands over as array.array, change the list gains.

    They are accepted (converted once, in flap_force_common.params), reach the law, and a bad list
    is refused keeping the old one.
    """
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    rig = Rig(ros_context)
    try:
        _list_gains(rig, Parameter, SetParameters)
    finally:
        rig.close()


def _list_gains(rig, Parameter, SetParameters):
    client = rig.peer.create_client(SetParameters, '/controller/set_parameters')
    assert rig.spin(client.service_is_ready, 5)
    centres = [0.0, 30.0, 60.0, 90.0, 120.0, 150.0]
    res = _set_remote(rig, client, [Parameter('afsmc.centres_1', value=centres),
                                    Parameter('afsmc.widths_1', value=[15.0])])
    assert all(r.successful for r in res), [r.reason for r in res]
    assert rig.node.law.config.centres_1 == tuple(centres)
    assert rig.node.law.config.widths_1 == (15.0,)
    assert list(rig.node.get_parameter('afsmc.centres_1').value) == centres
    assert type(rig.node.values['afsmc.centres_1']) is list
    before = list(rig.node.get_parameter('afsmc.centres_2').value)
    for bad, words in (([-6000.0, math.nan, 6000.0], 'finite'), ([], 'at least 1')):
        r = _set_remote(rig, client,
                        [Parameter('afsmc.centres_2', Parameter.Type.DOUBLE_ARRAY, bad)])[0]
        assert not r.successful and 'afsmc.centres_2' in r.reason and words in r.reason, r.reason
        assert list(rig.node.get_parameter('afsmc.centres_2').value) == before
        assert list(rig.node.law.config.centres_2) == before
    r = _set_remote(rig, client, [Parameter('afsmc.widths_1', value=[1.0, 2.0])])[0]
    assert not r.successful and r.reason   # the core's reason: 2 widths for 6 centres
    assert rig.node.law.config.widths_1 == (15.0,)


def test_gain_change_logs_what_changed_and_only_a_type_change_logs_a_switch(ros_context, capfd):
    from rclpy.parameter import Parameter
    rig = Rig(ros_context)
    try:
        capfd.readouterr()
        assert rig.node.set_parameters([Parameter('afsmc.r1', value=20000.0)])[0].successful
        rig.spin_for(0.05)
        err = capfd.readouterr().err
        assert 'afsmc gains changed: afsmc.r1 18000.0 -> 20000.0' in err, err
        assert 'switched' not in err and 'control law now' not in err, err
        assert rig.node.law.config.r1 == 20000.0
        assert rig.node.set_parameters([Parameter('controller_type', value='pid')])[0].successful
        rig.spin_for(0.05)
        err = capfd.readouterr().err
        assert 'control law switched: afsmc -> pid' in err, err
        assert rig.node.law.name == 'pid'
    finally:
        rig.close()


# sample-driven loop, stamps, diagnostics -----------------------------------------------------
MS = 1_000_000   # [ns]


@pytest.mark.parametrize('trigger, ref_step', [('sample', 0.4), ('timer', 0.2)])
def test_sample_trigger_steps_once_per_sample_with_dt_from_the_stamps(ros_context, trigger,
                                                                       ref_step):
    """Samples stamped 2 ms apart, ramp at 200 N/s.

    Trigger ``sample``: one command per sample and the reference moves 200 N/s x 2 ms = 0.4 N per
    command (dt from the stamps); ``timer``: it moves 200 N/s x 1 ms per tick, whatever the samples.
    """
    rig = Rig(ros_context, {'resume_hold': 0.0, 'soft_touch': False}, trigger=trigger)
    try:
        rig.setpoint(60.0)
        base = rig.now_ns() - 50 * MS
        k = 0

        def feed(n):
            nonlocal k
            for _ in range(n):
                rig.sample(10.0, base + 2 * MS * k)
                k += 1
                rig.spin_for(0.003)   # real time runs ahead of the stamps: never in the future
        feed(5)
        assert rig.node.last_mode == 'ramp', (rig.node.last_mode, rig.node.last_fault)
        s0, c0, n0 = rig.node.stats.samples_in, rig.node.stats.commands_out, len(rig.states)
        feed(20)
        samples = rig.node.stats.samples_in - s0
        commands = rig.node.stats.commands_out - c0
        refs = [st.reference for st in rig.states[n0:] if not st.safe_state]
        steps = [b - a for a, b in zip(refs, refs[1:], strict=False) if b > a]
        if trigger == 'sample':
            assert commands == samples > 10, (commands, samples)
        else:
            assert commands > samples, (commands, samples)   # the 1 kHz timer, 3 ms per sample
        assert steps and all(abs(d - ref_step) < 1e-6 for d in steps), steps[:10]
        assert rig.node.supervisor.stamp_counts['dt_clamped'] == 0
    finally:
        rig.close()


def _ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _engage(rig):
    rig.force = 20.0
    rig.setpoint(20.0)
    assert rig.spin(lambda: rig.node.last_mode in ('ramp', 'track'), 5), rig.node.last_fault


@pytest.mark.parametrize('trigger', TRIGGERS)
@pytest.mark.parametrize('case, faults, words', [
    ('future', ('bad_stamp',), 'in the future'),
    ('past', ('stale_stamp',), 'old on arrival'),
    ('zero', ('bad_stamp',), 'zero stamp'),
    # a stuck stamp: repeated (or before the previous one), and it ages past the watchdog
    ('frozen', ('bad_stamp', 'stale_stamp'), 'repeated stamp|out of order|old on arrival'),
])
def test_bad_stamps_are_not_used_and_a_stream_of_them_trips_the_watchdog(ros_context, trigger,
                                                                         case, faults, words):
    import time
    rig = Rig(ros_context, trigger=trigger)
    try:
        _engage(rig)
        if case == 'future':
            rig.stamp_shift = 1000 * MS
        elif case == 'past':
            rig.stamp_shift = -1000 * MS
        else:
            rig.stamp_fixed = 0 if case == 'zero' else rig.now_ns() - 1 * MS
        t0 = time.monotonic()
        assert rig.spin(lambda: rig.commands and rig.commands[-1].safe_state
                        and rig.commands[-1].fault in faults, 3), rig.node.last_fault
        fault = rig.commands[-1].fault
        assert time.monotonic() - t0 < WATCHDOG + 0.5
        assert rig.commands[-1].voltage == 0.0
        assert rig.spin(lambda: rig.errors(fault), 2)
        v = rig.diag_values()
        refused = int(v['stale_stamps']) + int(v['bad_stamps'])
        assert refused > 10 and int(v[fault + 's']) > 0 and re.search(words, v['stamp_fault']), v
        # good stamps again: the loop resumes on them (after the hold, through the ramp)
        rig.stamp_shift, rig.stamp_fixed = 0, None
        assert rig.spin(lambda: rig.commands and not rig.commands[-1].safe_state, 3), \
            rig.node.last_fault
        assert rig.node.last_mode in ('approach', 'ramp', 'track')
    finally:
        rig.close()


@pytest.mark.parametrize('trigger', TRIGGERS)
def test_one_out_of_order_sample_is_counted_and_does_not_interrupt_the_loop(ros_context, trigger):
    # watchdog 1 s: a loaded machine stalls this process for up to 0.2 s; not what is tested here
    rig = Rig(ros_context, {'watchdog_timeout': 1.0}, trigger=trigger)
    try:
        _engage(rig)
        n, t0 = len(rig.commands), rig.now_ns()
        rig.sample(20.0, rig.last_stamp - 1 * MS)   # before the stream's previous sample
        assert rig.spin(lambda: rig.node.supervisor.stamp_counts['bad_stamp'] == 1, 2), \
            (rig.node.supervisor.stamp_counts, rig.node.supervisor.stamp_detail)
        rig.spin_for(0.05)
        after = [c for c in rig.commands[n:] if _ns(c.header.stamp) > t0]  # not those in flight
        assert after and not any(c.safe_state for c in after), \
            [c.fault for c in after if c.safe_state][:5]
        assert 'out of order' in rig.node.supervisor.stamp_detail
        assert rig.spin(lambda: rig.diag_values().get('bad_stamps') == '1', 2)
    finally:
        rig.close()


def test_diagnostics_carry_counts_and_latency(rig):
    _engage(rig)
    rig.spin_for(1.2)
    n = len(rig.diags)
    assert rig.spin(lambda: len(rig.diags) > n and rig.diag_values().get('mode') == 'track', 3)
    v = rig.diag_values()
    for key in ('samples_in', 'commands_out', 'late_commands', 'latency_p50_ms', 'latency_p99_ms',
                'latency_max_ms', 'trigger', 'stale_stamps', 'bad_stamps', 'dt_clamped',
                'stamp_fault', 'overruns', 'max_period_s'):
        assert key in v, (key, sorted(v))
    assert v['trigger'] == rig.node.loop.trigger
    assert int(v['samples_in']) > 500 and int(v['commands_out']) > 500
    assert 0 <= int(v['late_commands']) < int(v['commands_out'])
    p50, p99, pmax = (float(v[k]) for k in ('latency_p50_ms', 'latency_p99_ms', 'latency_max_ms'))
    assert 0.0 <= p50 <= p99 <= pmax < 1000.0, (p50, p99, pmax)
    assert v['bad_stamps'] == v['stale_stamps'] == '0'


@pytest.mark.parametrize('start, target', [('sample', 'timer'), ('timer', 'sample')])
def test_trigger_switch_at_run_time_is_bumpless(ros_context, start, target):
    from rclpy.parameter import Parameter
    rig = Rig(ros_context, {'watchdog_timeout': 1.0}, trigger=start)   # as above
    try:
        rig.force = 30.0
        rig.setpoint(30.0)
        assert rig.spin(lambda: rig.node.last_mode == 'track', 5)
        rig.spin_for(0.3)
        before, n, t0 = rig.node.last_command, len(rig.commands), rig.now_ns()
        assert rig.node.set_parameters([Parameter('trigger', value=target)])[0].successful
        assert rig.node.loop.trigger == target and rig.node._sample_driven == (target == 'sample')
        assert rig.spin(lambda: len(rig.commands) > n + 100, 3)
        after = [c for c in rig.commands[n:] if _ns(c.header.stamp) > t0]  # not those in flight
        assert after and not any(c.safe_state for c in after), \
            [c.fault for c in after if c.safe_state][:5]
        assert abs(after[0].voltage - before) < 0.3
    finally:
        rig.close()
