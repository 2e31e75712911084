"""daq_bridge + virtual_io + controller as separate processes on loopback (ROS tests).

* the closed loop through the Modbus bridge tracks a 40 N step: mean |e| below 2 N over 2 s once
  the controller tracks; the three processes run at the cell's ``rt_priority`` 50 where the machine
  grants it (``ros_helpers.loop_rt_priority``), so a busy CI machine does not make the delay;
* stopping virtual_io makes the bridge report ERROR (link_down, with counts), the controller goes
  safe (no force samples: stale_force) and nothing crashes; restarting virtual_io on the same port
  makes the bridge reconnect and the loop resume tracking;
* on a slow module (3 ms response latency, +-1 ms jitter) AFSMC's loop-delay schedule measures the
  delay and holds the force (without it the default rang at 3.4-4.3 N mean |e| there).
"""
from __future__ import annotations

import time

import numpy as np
import pytest
import ros_helpers as rh

from flap_force_sim.modbus_io import free_port

pytestmark = pytest.mark.ros


def _ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Observer:
    def __init__(self, context):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, QoSReliabilityPolicy

        from flap_force_common import ros as rc
        from flap_force_msgs.msg import ForceSetpoint, ValveCommand

        # best effort as the streams are offered, but a deep queue: the test's process is
        # time-shared beside a real-time loop, and it judges the loop by what it records
        rec_qos = QoSProfile(depth=2000, reliability=QoSReliabilityPolicy.BEST_EFFORT)
        self.node = Node('daq_test', context=context)
        self.force = []
        self.cmds = []
        self.diag = {}
        self.faults = []   # (time, fault) of the controller, as its diagnostics named them
        self.force_stamps = set()
        self.applied = []
        self.node.create_subscription(WrenchStamped, 'force', self._on_force, rec_qos)
        self.node.create_subscription(ValveCommand, 'valve_applied', lambda m: self.applied.append(
            (_ns(m), m.voltage, m.safe_state, m.fault)), rec_qos)
        self.node.create_subscription(ValveCommand, 'valve_command', lambda m: self.cmds.append(
            (time.monotonic(), m.voltage, m.safe_state)), rec_qos)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag,
                                      rc.DIAGNOSTICS_QOS)
        self.pub = self.node.create_publisher(ForceSetpoint, 'force_setpoint', rc.SETPOINT_QOS)

    def _on_force(self, m):
        self.force.append((time.monotonic(), m.wrench.force.z))
        self.force_stamps.add(_ns(m))

    def _on_diag(self, msg):
        for st in msg.status:
            values = {k.key: k.value for k in st.values}
            self.diag[st.name] = (st.level, st.message, values)
            if st.name == 'controller: force loop' and values.get('fault'):
                if not self.faults or self.faults[-1][1] != values['fault']:
                    self.faults.append((time.monotonic(), values['fault']))

    def setpoint(self, force):
        self.pub.publish(rh.flat_setpoint(self.node, force))

    def level(self, name):
        d = self.diag.get(name)
        return None if d is None else d[0][0]


def _fault_count(obs):
    d = obs.diag.get('controller: force loop')
    return int(d[2].get('fault_count', 0)) if d else 0


def _mode(obs):
    d = obs.diag.get('controller: force loop')
    return d[2].get('mode') if d else None


def _window(obs, ex, seconds, target=40.0):
    """Mean |e| over ``seconds``, its sample count, and the faults meanwhile."""
    f0, t0 = _fault_count(obs), time.monotonic()
    rh.spin_until(ex, lambda: False, seconds)
    err = [abs(f - target) for t, f in obs.force if t > t0]
    named = [fault for fault in obs.faults if fault[0] > t0]
    return float(np.mean(err)), len(err), _fault_count(obs) - f0, named


def _tracked(obs, ex, seconds, label, target=40.0):
    """Measure a window; a fault inside it is named, and the loop must then track again.

    A fault inside the window is the supervisor doing its job, not the loop's quality: a gap in
    the force samples trips it, safe state, re-approach. ci42 (io_process true, the first window):
    5.9 N, one fault, a longest period of 0.333 s after it where passing runs have 3 ms; ci47
    (io_process true, after the restart): 10.3 N, one fault, ``stale_stamp: 78.920 ms old on
    arrival``. Neither reproduced. So one such event is reported and the loop must then track in a
    second window without a fault; a ringing loop, which trips nothing, still fails (stop 23,
    io_process true, after the restart: 7.3 N without a fault, the default of then without the
    loop-delay schedule, which rang on this chain from 2 ms of module latency).
    """
    mae, n, trips, named = _window(obs, ex, seconds, target)
    loop = obs.diag.get('controller: force loop', (0, '', {}))[2]
    print(f'{label}: mean |e| {mae:.3f} N over {n} samples, {trips} fault(s); loop delay '
          f"{loop.get('loop_delay_ms')} ms, delay scale {loop.get('delay_scale')}")
    if trips and mae >= 2.0:
        print(f'  fault(s) in the window: {named}; {loop}')
        # one gap, one event: the gap's stale_force and then the late samples' stale_stamp
        # (seen with the bridge SIGSTOPped for 0.2 s: 1.4 ms apart)
        span = named[-1][0] - named[0][0] if named else 0.0
        assert trips <= 2 and span < 0.5, (trips, named)
        assert rh.spin_until(ex, lambda: _mode(obs) == 'track', 30.0), obs.diag
        assert rh.spin_until(ex, lambda: np.mean(
            [abs(f - target) for _, f in obs.force[-100:]]) < 2.0, 15.0), 'no recovery'
        mae, n, trips, named = _window(obs, ex, seconds, target)
        print(f'  after it: mean |e| {mae:.3f} N over {n} samples, {trips} fault(s)')
        assert trips == 0, named
    return mae, n


@pytest.mark.parametrize('io_process', ['true', 'false'])
def test_closed_loop_through_bridge_and_virtual_io_survives_a_module_restart(ros_context,
                                                                             domain_id,
                                                                             io_process):
    from rclpy.executors import SingleThreadedExecutor

    port = free_port()
    # the loop at the cell's real-time priority where granted (rh.loop_rt_priority says why)
    prio = rh.loop_rt_priority()
    rt = rh.rt_args(prio)
    vio_args = ['--ros-args', '-p', f'port:={port}', '-p', 'latency:=0.0005', *rt]
    procs = {'virtual_io': rh.start('flap_force_sim', 'virtual_io', domain_id, vio_args),
             'daq_bridge': rh.start('flap_force_sim', 'daq_bridge', domain_id,
                                    ['--ros-args', '-p', f'port:={port}', '-p', 'rate:=500.0',
                                     '-p', 'reconnect_max:=0.5', '-p',
                                     f'io_process:={io_process}', *rt]),
             'controller': rh.start('flap_force_control', 'controller', domain_id,
                                    ['--ros-args', '-p', 'rate:=500.0', *rt])}
    obs = Observer(ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(obs.node)
    try:
        assert rh.spin_until(ex, lambda: len(obs.force) > 50, 30.0), 'no force from the bridge'
        obs.setpoint(40.0)
        assert rh.spin_until(ex, lambda: _mode(obs) == 'track', 30.0), obs.diag
        # Settled: the last 100 samples within 2 N on average (seen within about 1 s on a quiet
        # machine; one fresh-clone run took longer, so the wait is up to 15 s), then measured.
        assert rh.spin_until(ex, lambda: len(obs.force) > 100 and np.mean(
            [abs(f - 40.0) for _, f in obs.force[-100:]]) < 2.0, 15.0), 'the loop did not settle'

        before = dict(obs.diag['controller: force loop'][2])
        mae, n = _tracked(obs, ex, 2.0, f'closed loop through daq_bridge/virtual_io (io_process '
                              f'{io_process}, rt_priority {prio}; before the window: '
                              f"{before.get('fault_count')} fault(s), longest period "
                              f"{before.get('max_period_s')} s)")
        assert n > 200 and mae < 2.0, str(obs.diag.get('controller: force loop'))
        assert obs.level('daq_bridge: link') == 0
        scheduling = obs.diag['controller: force loop'][2]['scheduling']
        assert scheduling.startswith(f'SCHED_FIFO {prio}' if prio else 'SCHED_OTHER'), scheduling
        timing = obs.diag['daq_bridge: timing'][2]
        if io_process == 'true':   # the child's hand-over to the ROS side, measured
            assert 0.0 < float(timing['delivery_max_ms']) < 1000.0, timing
        else:
            assert 'delivery_max_ms' not in timing, timing
        # valve_applied: what each exchange wrote, stamped as the samples it read; the voltages
        # are the controller's own commands (passed through unchanged)
        active = [a for a in obs.applied[-500:] if not a[2]]
        assert len(active) > 200, obs.applied[-5:]
        # Exact equality of floats and of nanosecond stamps: a value the bridge changed in any
        # way (scale, offset, rounding, a stale command) matches none, so the share that matches
        # is the share of the streams this test saw. This process is time-shared beside the
        # real-time loop and may lose part of both best-effort streams (a fresh-clone run: 421
        # of 500 applied voltages among the commands it received, 471 force samples in 2 s),
        # hence the bound of one half rather than all.
        commanded = {v for _, v, safe in obs.cmds if not safe}
        matched = sum(a[1] in commanded for a in active)
        assert matched >= 0.5 * len(active), (matched, len(active), len(obs.cmds))
        stamped = sum(a[0] in obs.force_stamps for a in active)
        assert stamped >= 0.5 * len(active), (stamped, len(active), len(obs.force_stamps))
        assert all(a[3] == '' for a in active)

        # the module goes away: the bridge reports it, the controller goes safe, nothing crashes
        out = rh.stop(procs.pop('virtual_io'))
        gone_ns = time.time_ns()   # the module's process has exited: nothing can be read after
        assert rh.spin_until(ex, lambda: obs.level('daq_bridge: link') == 2, 10.0), obs.diag
        lvl, msg, vals = obs.diag['daq_bridge: link']
        assert 'link_down' in msg or 'timeout' in msg, msg
        assert int(vals.get('count_link_down', 0)) + int(vals.get('count_timeout', 0)) >= 1
        assert rh.spin_until(ex, lambda: obs.cmds and obs.cmds[-1][2], 5.0), 'command not safe'
        # judged by the samples' stamps (the instant the bridge read them), not by when they
        # arrive: this time-shared process may still be draining samples read before the module
        # went away
        rh.spin_until(ex, lambda: False, 1.5)
        late = sorted(st for st in obs.force_stamps if st > gone_ns)
        assert not late, f'force published without a module: {len(late)} sample(s) stamped ' \
            f'{(late[0] - gone_ns) / 1e6:.1f} ms and more after it exited'
        late = [a for a in obs.applied if a[0] > gone_ns]
        assert not late, f'valve_applied published without a module: {late[:3]}'
        for name, p in procs.items():
            assert p.poll() is None, f'{name} died: {p.stdout.read()}'

        # the module comes back: the bridge reconnects, the loop resumes
        procs['virtual_io'] = rh.start('flap_force_sim', 'virtual_io', domain_id, vio_args)
        assert rh.spin_until(ex, lambda: obs.level('daq_bridge: link') == 0, 20.0), obs.diag
        assert int(obs.diag['daq_bridge: link'][2]['reconnects']) >= 1
        assert rh.spin_until(ex, lambda: _mode(obs) == 'track', 30.0), obs.diag
        assert rh.spin_until(ex, lambda: np.mean(
            [abs(f - 40.0) for _, f in obs.force[-100:]]) < 2.0, 15.0), 'no settling after restart'
        mae, n = _tracked(obs, ex, 1.5, 'after the restart')
        assert n > 100 and mae < 2.0, str(obs.diag.get('controller: force loop'))
    finally:
        ex.shutdown()
        obs.node.destroy_node()
        for name in ('controller', 'daq_bridge', 'virtual_io'):
            if name in procs:
                out = rh.stop(procs[name])
                assert procs[name].returncode == 0, f'{name}: {out[-2000:]}'


@pytest.mark.parametrize('schedule', ['on', 'off'])
def test_a_slow_module_is_held_by_the_loop_delay_schedule(ros_context, domain_id, schedule):
    """3 ms module latency with +-1 ms jitter: the loop measures its delay and holds 40 N.

    Measured when written (io_process true, SCHED_FIFO 50, 500 Hz): at 3 ms latency and +-0.2 ms
    jitter the controller reported a loop delay of 7.2 ms, scale 0.55, and held 0.14-0.16 N mean
    |e| per 2 s window; with ``afsmc.delay_reference:=1.0`` (the schedule off) the same chain rang
    at 3.4-4.3 N (max 11-18 N) without a fault. The bound of 1 N tells the two apart. ``off``:
    that ringing loop trips no fault, so the controller must name it on ``/diagnostics`` (WARN,
    ``ringing``); ``on``: it must not (this test with the schedule off, before the detector:
    2.19 N mean |e|).
    """
    from rclpy.executors import SingleThreadedExecutor

    port = free_port()
    rt = rh.rt_args(rh.loop_rt_priority())
    procs = {'virtual_io': rh.start('flap_force_sim', 'virtual_io', domain_id,
                                    ['--ros-args', '-p', f'port:={port}', '-p', 'latency:=0.003',
                                     '-p', 'jitter:=0.001', *rt]),
             'daq_bridge': rh.start('flap_force_sim', 'daq_bridge', domain_id,
                                    ['--ros-args', '-p', f'port:={port}', '-p', 'rate:=500.0',
                                     *rt]),
             'controller': rh.start('flap_force_control', 'controller', domain_id,
                                    ['--ros-args', '-p', 'rate:=500.0', *rt] + (
                                        ['-p', 'afsmc.delay_reference:=1.0']
                                        if schedule == 'off' else []))}
    obs = Observer(ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(obs.node)

    def status():
        return obs.diag['controller: force loop']
    try:
        assert rh.spin_until(ex, lambda: len(obs.force) > 50, 30.0), 'no force from the bridge'
        obs.setpoint(40.0)
        assert rh.spin_until(ex, lambda: _mode(obs) == 'track', 30.0), obs.diag
        if schedule == 'off':   # it rings, and says so
            assert rh.spin_until(ex, lambda: status()[2].get('ringing') == 'True', 15.0), status()
            level, message, values = status()
            print(f'schedule off: {message}; mean |e| of the last 500 samples '
                  f'{np.mean([abs(f - 40.0) for _, f in obs.force[-500:]]):.2f} N')
            assert level[0] >= 1 and 'ringing' in message, status()
            assert float(values['ringing_rms_N']) > 1.0 and float(values['ringing_hz']) > 1.0
            assert float(values['delay_scale']) == 1.0
            return
        assert rh.spin_until(ex, lambda: len(obs.force) > 100 and np.mean(
            [abs(f - 40.0) for _, f in obs.force[-100:]]) < 2.0, 15.0), 'the loop did not settle'
        rh.spin_until(ex, lambda: False, 1.0)   # the delay estimate averages over 0.5 s
        mae, n = _tracked(obs, ex, 2.0, 'slow module (3 ms +- 1 ms)')
        loop = obs.diag['controller: force loop'][2]
        assert n > 100 and mae < 1.0, str(loop)
        # the chain's delay: more than the module's latency plus a sample interval (>= 2 ms)
        assert float(loop['loop_delay_ms']) > 5.0, loop
        assert 0.0 < float(loop['delay_scale']) < 1.0, loop
        assert loop['ringing'] == 'False' and float(loop['ringing_rms_N']) < 1.0, loop
    finally:
        ex.shutdown()
        obs.node.destroy_node()
        for name in ('controller', 'daq_bridge', 'virtual_io'):
            out = rh.stop(procs[name])
            assert procs[name].returncode == 0, f'{name}: {out[-2000:]}'


def test_bridge_sigkill_module_watchdog_zeroes_the_valve_and_a_restart_resumes(ros_context,
                                                                              domain_id):
    """daq_bridge SIGKILLed mid-run: the module's watchdog zeroes the valve, a restart resumes.

    Nothing writes the valve any more, so the module's own fieldbus watchdog (WAGO profile, 0.1 s)
    drives the output to 0 V (exhaust); the controller goes safe on stale_force, nothing else
    crashes; a new bridge reconnects and the loop resumes. Seen: expiry reported 0.29 s after the
    kill (the module reports every 0.2 s).
    """
    import signal

    from rclpy.executors import SingleThreadedExecutor

    port = free_port()
    bridge_args = ['--ros-args', '-p', f'port:={port}', '-p', 'rate:=500.0']
    procs = {'virtual_io': rh.start('flap_force_sim', 'virtual_io', domain_id,
                                    ['--ros-args', '-p', f'port:={port}', '-p', 'latency:=0.0005',
                                     '-p', 'diagnostics_period:=0.2']),
             'daq_bridge': rh.start('flap_force_sim', 'daq_bridge', domain_id, bridge_args),
             'controller': rh.start('flap_force_control', 'controller', domain_id,
                                    ['--ros-args', '-p', 'rate:=500.0'])}
    obs = Observer(ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(obs.node)

    def module():
        d = obs.diag.get('virtual_io: module')
        return d[2] if d else {}
    try:
        assert rh.spin_until(ex, lambda: len(obs.force) > 50, 30.0), 'no force from the bridge'
        obs.setpoint(40.0)
        assert rh.spin_until(ex, lambda: _mode(obs) == 'track', 30.0), obs.diag
        assert rh.spin_until(ex, lambda: float(module().get('output_voltage', 0.0)) > 2.0, 5.0)
        assert module().get('watchdog_running') == 'True', module()
        procs['daq_bridge'].send_signal(signal.SIGKILL)
        procs['daq_bridge'].wait(10)
        t_kill = time.monotonic()
        assert rh.spin_until(ex, lambda: module().get('watchdog_expired') == 'True', 5.0), \
            module()
        t_wd = time.monotonic() - t_kill
        assert float(module()['output_voltage']) == 0.0
        assert rh.spin_until(ex, lambda: _mode(obs) == 'safe', 5.0), obs.diag
        assert obs.diag['controller: force loop'][2].get('fault') == 'stale_force'
        print(f'daq_bridge SIGKILL: module watchdog expired, output 0 V, seen {t_wd:.2f} s after '
              f'the kill (watchdog 0.1 s, diagnostics every 0.2 s); controller safe (stale_force)')
        for name in ('virtual_io', 'controller'):
            assert procs[name].poll() is None, f'{name} died'
        procs['daq_bridge'] = rh.start('flap_force_sim', 'daq_bridge', domain_id, bridge_args)
        assert rh.spin_until(ex, lambda: _mode(obs) == 'track', 30.0), obs.diag
        assert rh.spin_until(ex, lambda: module().get('watchdog_expired') == 'False', 5.0)
        assert rh.spin_until(ex, lambda: len(obs.force) > 100 and np.mean(
            [abs(f - 40.0) for _, f in obs.force[-100:]]) < 2.0, 15.0), 'no settling after restart'
    finally:
        ex.shutdown()
        obs.node.destroy_node()
        for name in ('controller', 'daq_bridge', 'virtual_io'):
            if name in procs and procs[name].poll() is None:
                rh.stop(procs[name])


def test_help_and_refused_profile(domain_id, tmp_path):
    import subprocess

    for exe in ('daq_bridge', 'virtual_io'):
        r = subprocess.run([str(rh.executable('flap_force_sim', exe)), '--help'],
                           capture_output=True, text=True, timeout=30)
        assert r.returncode == 0 and 'profile' in r.stdout and 'parameters' in r.stdout
    bad = tmp_path / 'bad.yaml'
    bad.write_text('profile:\n  transaction: fc99\n')
    p = rh.start('flap_force_sim', 'daq_bridge', domain_id,
                 ['--ros-args', '-p', f'profile:={bad}'])
    out = p.communicate(timeout=30)[0]
    assert p.returncode == 2 and str(bad) in out, out
