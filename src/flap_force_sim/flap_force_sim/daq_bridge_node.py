"""``daq_bridge`` node: the controller drives a real cell's analog I/O over Modbus TCP.

Each period (``rate``, in a child process of its own, ``io_process``, or a thread: the loop is the
cell's clock, and its command watchdog lives with it, :mod:`flap_force_sim.bridge_process`) one
Modbus TCP transaction writes the latest valve command and reads the analog inputs (FC 23
Read/Write Multiple
Registers where the module has it, a FC 16 write and a FC 3/4 read otherwise, per I/O profile), and
the node publishes exactly what ``plant_sim`` publishes, stamped at sampling (midway between request
and response):

* ``force`` (``geometry_msgs/WrenchStamped``): the force amplifier's reading in
  ``wrench.force.z`` [N];
* ``chamber_pressure`` (``sensor_msgs/FluidPressure``): absolute [Pa], variance from the channel's
  resolution [Pa^2];
* ``cylinder_state`` (``sensor_msgs/JointState``): joint ``spindle_slide``, position [m] and its
  finite-difference velocity [m/s], only where the profile wires a position sensor;
* ``valve_applied`` (``flap_force_msgs/ValveCommand``): the voltage this exchange wrote to the
  valve output, stamped as the samples it read (the output holds it until the next exchange);
  ``safe_state`` set, with the reason in ``fault``, when the written voltage is the safe state.
  What the commissioning fit (``identify_plant``) replays: the cell's true input timing;
* ``/diagnostics``: link (fault name, counts, reconnects), valve command, timing.

The register map and scaling come from a YAML I/O profile (``profile``: a shipped name or a path;
see ``config/io_profiles/``). Valve command: ``valve_command`` (``flap_force_msgs/ValveCommand``);
``safe_state`` true, a non-finite voltage, or no command for ``command_timeout`` writes the safe
state (0 V: exhaust, no force). Where the profile's module has a fieldbus watchdog the bridge sets
it at connect, so the output goes to zero by itself when the bridge stops talking.

Faults (loss of link, timeout, exception response, bad or out-of-range registers, a wire break, a
module status bit, frozen inputs): nothing is published for a faulted channel (never an invented or
stale ``force``), the output is driven safe where the link still allows, ``/diagnostics`` reports
ERROR with the fault name and counts at once, and the bridge reconnects with exponential backoff
(``reconnect_initial`` doubling up to ``reconnect_max``); the loop resumes by itself.

The profile core, the Modbus client and the loop are ROS-free (:mod:`flap_force_sim.daq`,
:mod:`flap_force_sim.modbus_io`); this module only converts.
"""
from __future__ import annotations

import math
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState

from flap_force_common import ros as rc
from flap_force_common.params import ParamSpec
from flap_force_common.realtime import rt_priority_spec
from flap_force_msgs.msg import ValveCommand

from . import daq
from .bridge_process import LoopProcess
from .modbus_io import BridgeLoop, ModbusLink
from .plant_sim_core import applied_fault
from .plant_sim_core import valve_command as command_voltage  # plant_sim's rules, one copy

__all__ = ['DaqBridgeNode', 'SPECS', 'main', 'command_voltage']

SLIDE_JOINT = 'spindle_slide'

SPECS = [
    ParamSpec('profile', daq.DEFAULT_PROFILE, 'I/O profile: a shipped name (' +
              ', '.join(daq.shipped_profiles()) + ') or the path of a YAML profile.',
              read_only=True),
    ParamSpec('host', '127.0.0.1', "The module's IP address or host name.", read_only=True),
    ParamSpec('port', 5020, "The module's Modbus TCP port (502 on real modules).", '-', 1, 65535,
              read_only=True),
    ParamSpec('rate', 1000.0, 'Loop rate: one Modbus exchange, one sample per period.', 'Hz',
              10.0, 2000.0, read_only=True),
    ParamSpec('io_timeout', 0.05, 'Connect and response timeout of one Modbus transaction.', 's',
              0.001, 5.0, read_only=True),
    ParamSpec('command_timeout', 0.1, 'Valve watchdog: with no valve_command for longer than '
              'this the output goes to its safe state (0 V, exhaust).', 's', 0.001, 60.0),
    ParamSpec('reconnect_initial', 0.05, 'First reconnection delay after a link fault; doubles '
              'each failed attempt.', 's', 0.001, 10.0, read_only=True),
    ParamSpec('reconnect_max', 2.0, 'Longest reconnection delay (the backoff bound).', 's',
              0.01, 60.0, read_only=True),
    ParamSpec('stale_after', 0.25, 'Inputs bit-identical for longer than this are reported as '
              'frozen_inputs and not published (a live amplifier moves at least one count within '
              'it); 0: off.', 's', 0.0, 10.0, read_only=True),
    ParamSpec('frame_id', 'tool_contact', 'header.frame_id of force, chamber_pressure and '
              'cylinder_state.', read_only=True),
    ParamSpec('diagnostics_period', 1.0, 'Period of the /diagnostics output.', 's', 0.05, 60.0,
              read_only=True),
    ParamSpec('io_process', True, 'Run the Modbus loop and the command watchdog in a child '
              'process of their own, which keeps its period and zeroes the output on time '
              'whatever this ROS process does (a DDS publish blocked for seconds on a killed '
              "peer's shared-memory lock stops every thread of this process); false: a thread "
              'of this process. Stamps then come from the system clock.', read_only=True),
    rt_priority_spec("this node's process and of its I/O child (every thread of each)"),
]
SPECS_BY_NAME = {s.name: s for s in SPECS}


class DaqBridgeNode(Node):
    """Modbus TCP bridge between the controller's topics and a cell's analog I/O module.

    Raises
    ------
    ValueError
        A bad start-up parameter or a malformed profile (the reason names file, key and line).
    """

    def __init__(self, **kwargs):
        super().__init__('daq_bridge', **kwargs)
        self.values = rc.declare(self, SPECS)
        v = self.values
        if v['reconnect_max'] < v['reconnect_initial']:
            raise ValueError(f"reconnect_max ({v['reconnect_max']} s) must be at least "
                             f"reconnect_initial ({v['reconnect_initial']} s)")
        self.profile = daq.load_profile(v['profile'])
        if v['rate'] > self.profile.max_rate:
            self.get_logger().warning(
                f"rate {v['rate']:g} Hz is above what profile {self.profile.name} states the "
                f'module carries ({self.profile.max_rate:g} Hz)')
        self.u_safe = self.profile.output.safe_voltage
        self.frame_id = v['frame_id']
        self._lock = threading.Lock()
        self._u_cmd = self.u_safe
        self.valve_state = 'waiting'
        self._cmd_fault = ''
        self._last_cmd = None
        self.stats = {'commands': 0, 'timeouts': 0, 'bad_commands': 0, 'published': 0,
                      'withheld': 0}
        self._win = (time.monotonic(), 0)
        self.sample_rate = math.nan
        self._last_pos = None

        qos = rc.SENSOR_QOS
        self.pub_force = self.create_publisher(WrenchStamped, 'force', qos)
        self.pub_pressure = self.create_publisher(FluidPressure, 'chamber_pressure', qos)
        self.pub_cyl = (self.create_publisher(JointState, 'cylinder_state', qos)
                        if self.profile.has_position else None)
        self.pub_applied = self.create_publisher(ValveCommand, 'valve_applied', qos)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', rc.DIAGNOSTICS_QOS)
        self.create_subscription(ValveCommand, 'valve_command', self._on_command, qos)
        pch = self.profile.channel('pressure')
        self._p_var = (pch.resolution * pch.sensitivity) ** 2 / 12.0

        self._process = bool(v['io_process'])
        if self._process:
            self.loop = LoopProcess(
                v['profile'], v['host'], v['port'], v['io_timeout'], v['rate'],
                v['command_timeout'], self.u_safe, self._on_sample, self._on_fault,
                backoff_initial=v['reconnect_initial'], backoff_max=v['reconnect_max'],
                stale_after=v['stale_after'], rt_priority=v['rt_priority'])
            self.link = self.loop.link
        else:
            self.link = ModbusLink(self.profile, v['host'], v['port'], v['io_timeout'])
            self.loop = BridgeLoop(
                self.profile, self.link, v['rate'], self._command, self._on_sample,
                self._on_fault, clock_ns=lambda: self.get_clock().now().nanoseconds,
                backoff_initial=v['reconnect_initial'], backoff_max=v['reconnect_max'],
                stale_after=v['stale_after'])
        self.create_timer(v['diagnostics_period'], self.publish_diagnostics)
        self.add_on_set_parameters_callback(self._on_set)
        self.loop.start()
        # after the loop's thread (io_process false) and the middleware's threads exist
        self.scheduling = rc.apply_rt_priority(self, v['rt_priority'], 'the ROS side')

    def _on_set(self, params):
        changed, reason = rc.changed_values(SPECS_BY_NAME, params)
        if not reason:
            self.values.update(changed)
            if self._process and 'command_timeout' in changed:
                self.loop.set_command_timeout(changed['command_timeout'])
        return rc.result(reason)

    # ------------------------------------------------------------------------ command
    def _on_command(self, msg: ValveCommand):
        u, state, fault = command_voltage(msg.voltage, msg.safe_state, msg.fault, self.u_safe)
        with self._lock:
            was = self.valve_state
            self._last_cmd = time.monotonic()
            self._u_cmd, self.valve_state, self._cmd_fault = u, state, fault
            self.stats['commands'] += 1
            if state == 'bad_command':
                self.stats['bad_commands'] += 1
            if self._process:
                self.loop.set_command(u, self._last_cmd, state)
        if state == 'bad_command' and was != 'bad_command':
            self.publish_diagnostics()

    def _command(self) -> float:
        """Return the voltage to write this period (called by the loop thread)."""
        with self._lock:
            if (self._last_cmd is not None and self.valve_state != 'timeout'
                    and time.monotonic() - self._last_cmd > self.values['command_timeout']):
                self.valve_state = 'timeout'
                self._u_cmd = self.u_safe
                self.stats['timeouts'] += 1
            return self._u_cmd

    # ------------------------------------------------------------------------ samples
    def _on_sample(self, stamp_ns: int, decoded) -> None:
        if not self.context.ok():
            return
        if self._process:
            self._command()   # the node's own view of the watchdog (the child applies it)
        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        vals = decoded.values
        self.stats['withheld'] += len(decoded.faults)
        try:
            a = ValveCommand()
            a.header.stamp.sec, a.header.stamp.nanosec = sec, nsec
            a.header.frame_id = self.frame_id
            a.voltage = float(self.loop.written_volts)
            with self._lock:
                state, cmd_fault = self.valve_state, self._cmd_fault
            if self._process:   # what the child decided for this very exchange
                state = self.loop.written_state
            link_fault = self.loop.written_fault
            a.safe_state = bool(link_fault) or state != 'active'
            a.fault = link_fault or applied_fault(state, cmd_fault)
            self.pub_applied.publish(a)
            if 'force' in vals:
                m = WrenchStamped()
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
                m.header.frame_id = self.frame_id
                m.wrench.force.z = float(vals['force'])
                self.pub_force.publish(m)
                self.stats['published'] += 1
            if 'pressure' in vals:
                p = FluidPressure()
                p.header.stamp.sec, p.header.stamp.nanosec = sec, nsec
                p.header.frame_id = self.frame_id
                p.fluid_pressure = float(vals['pressure'])
                p.variance = self._p_var
                self.pub_pressure.publish(p)
            if self.pub_cyl is not None and 'position' in vals:
                pos = float(vals['position'])
                vel = 0.0
                if self._last_pos is not None and stamp_ns > self._last_pos[0]:
                    vel = (pos - self._last_pos[1]) / ((stamp_ns - self._last_pos[0]) * 1e-9)
                self._last_pos = (stamp_ns, pos)
                c = JointState()
                c.header.stamp.sec, c.header.stamp.nanosec = sec, nsec
                c.header.frame_id = self.frame_id
                c.name = [SLIDE_JOINT]
                c.position = [pos]
                c.velocity = [vel]
                self.pub_cyl.publish(c)
            elif 'position' in decoded.faults:
                self._last_pos = None
        except Exception:  # noqa: BLE001 - a shutdown racing the loop invalidates the publishers
            if self.context.ok():
                raise

    def _on_fault(self, name: str, detail: str) -> None:
        if name:
            self.get_logger().error(f'{name}: {detail}', throttle_duration_sec=1.0)
        else:
            self.get_logger().info('I/O healthy again')
        try:
            self.publish_diagnostics()
        except Exception:  # noqa: BLE001 - shutdown race
            if self.context.ok():
                raise

    # ------------------------------------------------------------------------ diagnostics
    def _link_status(self):
        lp = self.loop
        st = lp.stats
        p = self.profile
        counts = {f'count_{k}': n for k, n in sorted(lp.counts.items())}
        if lp.fault:
            level = rc.ERROR
            msg = f'{lp.fault}: {lp.fault_detail}'
            if not self.link.connected:
                msg += f'; reconnecting (backoff {lp.backoff.current:.3g} s)'
            else:
                msg += '; output driven to the safe state'
        elif not self.link.connected:
            level, msg = rc.WARN, f'connecting to {self.link.host}:{self.link.port}'
        else:
            level, msg = rc.OK, (f'{p.module} at {self.link.host}:{self.link.port}, '
                                 f'{p.transactions_per_period()} transaction(s) per period')
        wd = p.watchdog
        return rc.status(f'{self.get_name()}: link', level, msg, hardware_id=p.name, values={
            'fault': lp.fault, 'connected': self.link.connected, 'profile': p.name,
            'transaction': p.transaction, 'watchdog': wd.kind,
            'watchdog_timeout': wd.timeout if wd.kind != 'none' else 0.0,
            'connects': st['connects'], 'reconnects': st['reconnects'],
            'resyncs': st['resyncs'],
            'safe_writes': st['safe_writes'], 'backoff': lp.backoff.current,
            'published': self.stats['published'], 'withheld': self.stats['withheld'], **counts})

    def _valve_status(self):
        with self._lock:
            state, u, fault = self.valve_state, self._u_cmd, self._cmd_fault
            age = math.inf if self._last_cmd is None else time.monotonic() - self._last_cmd
        if self.loop.fault:
            level, msg = rc.ERROR, f'I/O fault {self.loop.fault}: output at the safe state'
        elif state == 'active':
            level, msg = rc.OK, f'writing {u:.3f} V'
        elif state == 'waiting':
            level, msg = rc.WARN, 'no valve_command yet: output in safe state (0 V, exhaust)'
        elif state == 'commanded_safe':
            level, msg = rc.WARN, 'safe state commanded' + (f' (fault: {fault})' if fault else '')
        elif state == 'bad_command':
            level, msg = rc.ERROR, f'bad valve_command ({fault}): output in safe state'
        else:
            level, msg = rc.ERROR, (f'command timeout: no valve_command for {age:.3f} s > '
                                    f"{self.values['command_timeout']} s, output in safe state")
        return rc.status(f'{self.get_name()}: valve', level, msg, hardware_id=self.profile.name,
                         values={'state': state, 'voltage': u, 'written': self.loop.written_volts,
                                 'command_age': age, **{k: self.stats[k] for k in
                                                        ('commands', 'timeouts', 'bad_commands')}})

    def _timing_status(self):
        st = self.loop.stats
        now = time.monotonic()
        t0, n0 = self._win
        if now > t0:
            self.sample_rate = (st['exchanges'] - n0) / (now - t0)
        self._win = (now, st['exchanges'])
        rate = self.values['rate']
        rtt = st['rtt_sum'] / st['exchanges'] if st['exchanges'] else math.nan
        level, msg = rc.OK, f'{self.sample_rate:.0f} Hz of {rate:.0f} Hz'
        if self.link.connected and math.isfinite(self.sample_rate) and \
                self.sample_rate < 0.9 * rate:
            level, msg = rc.WARN, msg + ' (below 90 % of the rate)'
        sched = {'scheduling': str(self.scheduling)}
        refused = self.scheduling.reason
        if self._process:
            sched['io_scheduling'] = self.loop.scheduling
            refused = refused or self.loop.scheduling_refused
        if refused:
            level, msg = rc.WARN, msg + f'; rt_priority {self.values["rt_priority"]} refused'
        return rc.status(f'{self.get_name()}: timing', level, msg, hardware_id=self.profile.name,
                         values={'rate': rate, 'sample_rate': self.sample_rate,
                                 'periods': st['periods'], 'exchanges': st['exchanges'],
                                 'missed_periods': st['missed_periods'],
                                 'exchange_mean_us': rtt * 1e6,
                                 'exchange_max_us': st['rtt_max'] * 1e6,
                                 # child -> this process, longest since the last status [ms]
                                 **({'delivery_max_ms': 1e3 * self.loop.take_delivery_max()}
                                    if self._process else {}), **sched})

    def publish_diagnostics(self):
        """Publish the link, valve and timing statuses on ``/diagnostics`` now."""
        arr = rc.diagnostic_array(self, [self._link_status(), self._valve_status(),
                                         self._timing_status()])
        try:
            self.pub_diag.publish(arr)
        except Exception:  # noqa: BLE001 - shutdown race
            if self.context.ok():
                raise

    def close(self):
        """Stop the loop; its last act writes the safe output (0 V) once and closes the link."""
        self.loop.stop()


def main(args=None):
    """Console entry point ``daq_bridge [--executor events|single] [--ros-args ...]``."""
    sys.exit(rc.main_with_executor('daq_bridge', lambda: DaqBridgeNode(), args=args,
                                   specs=SPECS, description=__doc__))


if __name__ == '__main__':
    main()
