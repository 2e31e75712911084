"""The controller SIGKILLed while the loop runs through daq_bridge: the valve goes safe in time.

What matters on a real cell: when the controller dies, the valve is exhausted within
``command_timeout``. virtual_io (WAGO 750-352 profile), daq_bridge (500 Hz, ``command_timeout``
0.1 s) and controller (500 Hz) run as installed executables on a private domain; the loop tracks
40 N, then the controller is SIGKILLed, several times (restarted in between). Per kill:

* must hold: the bridge's first safe write after the kill (``valve_applied``, its own record of
  each exchange, stamped at the exchange) carries ``command_timeout`` and 0 V;
* asserted: the module's output register reads 0 V, and stays there, from an instant within
  ``command_timeout`` + :data:`MARGIN` of the last ``valve_command``'s stamp. The instant is the
  module's own record (``output_since`` in virtual_io's /diagnostics, system time), the stamps are
  taken by the processes themselves on one wall clock, so neither this test's scheduling nor a late
  report enters; printed: whether the bridge wrote it or the module's fieldbus watchdog zeroed it,
  and the largest gaps of the bridge loop's exchanges and of virtual_io's reports.

Before the bridge's loop moved into a child process (``io_process``, now the default) the safe
output came 1.0-3.1 s late now and then (8 of 67 kills), because the bridge's Modbus loop thread
and virtual_io's executor blocked inside ``publish()`` on a Fast DDS shared-memory port mutex the
killed controller held (the same stall as in test_faults_live, RELIABILITY.md). Then the
simulated module was left (its reports and its Modbus server stopped for about 1 s in 1 of about
20 kills, an expected failure here); since virtual_io's module, server and physics run in a child
process of their own as well (its ``io_process``), a stalled ROS side only delays its reports. A
late safe output fails.
"""
from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest
import ros_helpers as rh

from flap_force_sim.modbus_io import free_port

pytestmark = pytest.mark.ros

#: The bridge's valve watchdog [s] (its default).
COMMAND_TIMEOUT = 0.1
#: Margin [s] over ``command_timeout`` for the module to report 0 V: its reports come every 50 ms
#: and the machine is 2 shared cores. Measured here (load 4-6): the bridge's safe write 101-105 ms
#: after the last command, the module's report of 0 V 104-153 ms after it (59 kills without the
#: stall, this test and kill_stall); the stall (RELIABILITY.md) shows as 1.0-3.1 s.
MARGIN = 0.15
KILLS = 3


def _sec(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


class Observer:
    """valve_command (the controller's stamps), valve_applied (the bridge's), /diagnostics."""

    def __init__(self, context):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node

        from flap_force_common import ros as rc
        from flap_force_msgs.msg import ForceSetpoint, ValveCommand

        self.node = Node('bridge_kill_test', context=context)
        self.cmds, self.applied, self.module = [], [], []
        self.diag = {}
        n = self.node
        n.create_subscription(ValveCommand, 'valve_command', lambda m: self.cmds.append(
            (_sec(m.header.stamp), m.voltage, m.safe_state)), rc.SENSOR_QOS)
        n.create_subscription(ValveCommand, 'valve_applied', lambda m: self.applied.append(
            (_sec(m.header.stamp), m.voltage, m.safe_state, m.fault)), rc.SENSOR_QOS)
        n.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, rc.DIAGNOSTICS_QOS)
        self.pub = n.create_publisher(ForceSetpoint, 'force_setpoint', rc.SETPOINT_QOS)

    def _on_diag(self, msg):
        for st in msg.status:
            vals = {k.key: k.value for k in st.values}
            self.diag[st.name] = (st.level, st.message, vals)
            if st.name == 'virtual_io: module':
                self.module.append((_sec(msg.header.stamp), float(vals['output_voltage']),
                                    int(vals['watchdog_expiries']),
                                    float(vals['output_since'])))

    def setpoint(self, force):
        self.pub.publish(rh.flat_setpoint(self.node, force))

    def mode(self):
        d = self.diag.get('controller: force loop')
        return d[2].get('mode') if d else None


def test_controller_sigkill_bridge_writes_the_safe_output_within_command_timeout(ros_context,
                                                                               domain_id):
    from rclpy.executors import SingleThreadedExecutor

    port = free_port()
    ctrl_args = ['--ros-args', '-p', 'rate:=500.0']
    procs = {'virtual_io': rh.start('flap_force_sim', 'virtual_io', domain_id,
                                    ['--ros-args', '-p', f'port:={port}', '-p', 'latency:=0.0005',
                                     '-p', 'diagnostics_period:=0.05']),
             'daq_bridge': rh.start('flap_force_sim', 'daq_bridge', domain_id,
                                    ['--ros-args', '-p', f'port:={port}', '-p', 'rate:=500.0',
                                     '-p', f'command_timeout:={COMMAND_TIMEOUT}']),
             'controller': rh.start('flap_force_control', 'controller', domain_id, ctrl_args)}
    obs = Observer(ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(obs.node)
    rep, delays, out_delays, gaps, ros_stalls = [], [], [], [], []
    try:
        obs.setpoint(40.0)
        for k in range(KILLS):
            if k:
                procs['controller'] = rh.start('flap_force_control', 'controller', domain_id,
                                               ctrl_args)
            n0 = len(obs.applied)

            def engaged_written(n0=n0):  # the bridge writes the controller's engaged command
                new = obs.applied[n0:]
                return len(new) > 250 and not any(a[2] for a in new[-250:])

            assert rh.spin_until(ex, engaged_written, 40.0), (k, obs.diag, obs.applied[-3:])
            assert rh.spin_until(ex, lambda: obs.module and obs.module[-1][1] > 1.0, 5.0), \
                obs.module[-3:]
            rh.spin_until(ex, lambda: False, 0.5)
            # killed while engaged: the controller's last 100 commands were not safe
            assert rh.spin_until(ex, lambda: len(obs.cmds) > 100 and not any(
                c[2] for c in obs.cmds[-100:]), 10.0), f'kill {k}: controller not engaged'
            t_kill = time.time()
            procs['controller'].send_signal(signal.SIGKILL)
            procs['controller'].wait(10)

            def safe_written(t_kill=t_kill):
                return any(a[2] and a[0] > t_kill - 0.2 for a in obs.applied[-50:])

            assert rh.spin_until(ex, safe_written, 5.0), f'kill {k}: no safe write'
            last_cmd = max(c[0] for c in obs.cmds)
            before = [m for m in obs.module if m[0] <= last_cmd]

            def zero_reported(last_cmd=last_cmd):
                # a report stamped after the last command that reads 0 V, with the module's own
                # record of when the output took it (virtual_io's ROS side, which publishes the
                # reports, may be late; the module in its child process is not)
                return any(m[0] > last_cmd + 0.05 and m[1] == 0.0 for m in obs.module[-5:])

            assert rh.spin_until(ex, zero_reported, 6.0), \
                f'kill {k}: module output {obs.module[-3:]}'
            rh.spin_until(ex, lambda: False, 0.3)   # it stays at 0 V
            zero = obs.module[-1]
            assert before and zero[1] == 0.0, f'kill {k}: module output {obs.module[-3:]}'
            out_delay = zero[3] - last_cmd
            by_watchdog = zero[2] > before[-1][2]
            # the bridge's own record: its first safe write, and its loop's largest gap up to it
            first_safe = next(a for a in obs.applied if a[0] > last_cmd and a[2])
            delay = first_safe[0] - last_cmd
            stamps = np.array([a[0] for a in obs.applied if last_cmd - 0.2 < a[0] <= first_safe[0]])
            gap = float(np.max(np.diff(stamps))) if stamps.size > 1 else math.nan
            reports = np.array([m[0] for m in obs.module if last_cmd - 0.2 < m[0] <= zero[0]])
            report_gap = float(np.max(np.diff(reports))) if reports.size > 1 else math.nan
            delays.append(delay)
            out_delays.append(out_delay)
            gaps.append(gap)
            if report_gap > 0.5:
                ros_stalls.append(report_gap)
            who = 'module watchdog' if by_watchdog else 'written by the bridge'
            rep.append(f'kill {k}: module output 0 V {1000 * out_delay:.0f} ms after the last '
                       f'valve_command (its own record; {who}); the bridge wrote the safe output '
                       f'({first_safe[3]}) {1000 * delay:.1f} ms after it; largest gaps: the '
                       f"bridge loop's {1000 * gap:.1f} ms, virtual_io's reports "
                       f'{1000 * report_gap:.1f} ms')
            print(rep[-1])
            # Both the bridge's loop and the virtual module run in child processes of their own
            # (io_process): a Fast DDS shared-memory stall of a ROS process after the kill
            # (RELIABILITY.md) may delay the reports, never the safe output
            assert first_safe[3] == 'command_timeout', (first_safe, rep[-1])
            assert first_safe[1] == 0.0, first_safe
            assert last_cmd < zero[3], rep[-1]
            assert out_delay < COMMAND_TIMEOUT + MARGIN, rep[-1]
            for name in ('virtual_io', 'daq_bridge'):
                assert procs[name].poll() is None, f'{name} died'
        print(f'module output 0 V after the last command: '
              f'{", ".join(f"{1000 * d:.0f}" for d in out_delays)} ms; the bridge\'s safe write: '
              f'{", ".join(f"{1000 * d:.1f}" for d in delays)} ms (command_timeout '
              f'{1000 * COMMAND_TIMEOUT:.0f} ms); bridge loop gaps '
              f'{", ".join(f"{1000 * g:.1f}" for g in gaps)} ms; virtual_io ROS-side stalls '
              f'(reports silent > 0.5 s, the output on time regardless): {len(ros_stalls)}')
    finally:
        ex.shutdown()
        obs.node.destroy_node()
        for name in ('controller', 'daq_bridge', 'virtual_io'):
            if procs[name].poll() is None:
                out = rh.stop(procs[name])
                assert 'Traceback' not in out, f'{name}:\n{out[-2000:]}'
