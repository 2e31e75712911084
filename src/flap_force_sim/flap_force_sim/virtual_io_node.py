"""``virtual_io`` node: a virtual analog I/O module on loopback, with the simulated cell behind it.

A pymodbus Modbus TCP server on ``host``:``port`` (127.0.0.1:5020 by default) serves the register
map of an I/O profile (``profile``, by default the one ``daq_bridge`` uses) as that module would:
input block, output block and its read-back, FC 23 only where the module has it, exception
responses for unmapped addresses, and the module's fieldbus watchdog (WAGO: on expiry the outputs
go to zero until the next request). Behind the registers the physics core
(:class:`flap_force_sim.plant.PneumaticPlant`) is stepped on the wall clock, as ``plant_sim`` steps
it: at every request and at least every ``step_period``, holding the output voltage; the force
sensor is sampled at ``sample_rate`` (the module's conversion) and encoded into counts with the
profile's scaling, resolution and status bits.

Each response is delayed by ``latency`` plus a uniform ``[-jitter, +jitter]``. Faults are injected
at run time with ``fault`` (``ros2 param set /virtual_io fault drop``): ``drop`` closes the listener
and every connection (the link is down until ``fault`` is cleared), ``freeze`` keeps the input
registers at their last values, ``exception`` answers every request with ``exception_code``,
``wire_break`` opens the loop of ``fault_channel`` (reads as 0 V / 0 mA at the terminals).

The module, its server and its physics run in a child process of their own (``io_process``,
default true; :mod:`flap_force_sim.virtual_cell`), as a real module runs apart from the cell
computer: a ROS process can stall for a second inside ``publish()`` (RELIABILITY.md, "The SIGKILL
stall"), and the module must go on answering, stepping its plant and running its fieldbus
watchdog meanwhile. This node then only holds the parameters and publishes the child's status
snapshots (every 10 ms) on ``/diagnostics``; ``output_since`` there is the module's own system-time
record of when its output took its present voltage.

With ``path_file`` the simulated contact takes the path's curvature at ``force_setpoint.arc_length``
(the setpoint generator stands in for the CNC's place along the path), averaged over the Hertz
contact patch (``contact_patch``), as ``plant_sim`` does; without it the plant's curvature radius
is fixed. ``rt_priority`` runs the module's process under ``SCHED_FIFO``
(:mod:`flap_force_common.realtime`).

With their defaults, ``virtual_io``, ``daq_bridge`` and ``controller`` started without arguments
run together as a cell.
"""
from __future__ import annotations

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from flap_force_common import ros as rc
from flap_force_common.params import ParamSpec
from flap_force_common.realtime import rt_priority_spec
from flap_force_msgs.msg import ForceSetpoint

from . import daq
from .contact_patch import PATCH_CHOICES
from .virtual_cell import FAULT_CHOICES, CellProcess, VirtualCell

__all__ = ['VirtualIoNode', 'SPECS', 'main', 'FAULT_CHOICES']

#: Parameters handed to the module at run time.
SETTINGS = ('latency', 'jitter', 'fault', 'fault_channel', 'exception_code')

SPECS = [
    ParamSpec('profile', daq.DEFAULT_PROFILE, 'I/O profile whose module this server behaves '
              'like: a shipped name (' + ', '.join(daq.shipped_profiles()) + ') or a YAML path.',
              read_only=True),
    ParamSpec('host', '127.0.0.1', 'Address to listen on (loopback by default).', read_only=True),
    ParamSpec('port', 5020, 'Modbus TCP port to listen on (0: any free port, logged).', '-', 0,
              65535, read_only=True),
    ParamSpec('latency', 0.001, 'Response latency of the virtual module.', 's', 0.0, 1.0),
    ParamSpec('jitter', 0.0002, 'Half-width of the uniform jitter added to the latency.', 's',
              0.0, 1.0),
    ParamSpec('sample_rate', 5000.0, "The module's conversion rate: the force sensor's sample "
              'rate of the simulated cell.', 'Hz', 100.0, 20000.0, read_only=True),
    ParamSpec('step_period', 0.002, 'Longest interval between two steps of the physics when no '
              'request comes (the watchdog is checked then, too).', 's', 0.0005, 0.1,
              read_only=True),
    ParamSpec('max_catchup', 0.05, 'Longest wall-time interval one step integrates; the excess '
              'is dropped (counted as an overrun).', 's', 0.001, 1.0, read_only=True),
    ParamSpec('seed', 0, 'Seed of the sensor noise and of the jitter.', '-', 0, 2**31 - 1,
              read_only=True),
    ParamSpec('sensor_noise', 0.1, 'White noise on the force samples, RMS.', 'N', 0.0, 100.0,
              read_only=True),
    ParamSpec('fault', 'none', 'Injected fault (settable at run time).', choices=FAULT_CHOICES),
    ParamSpec('fault_channel', 'pressure', 'Channel of the wire_break fault.',
              choices=daq.QUANTITIES),
    ParamSpec('exception_code', 4, 'Modbus exception code of the exception fault (4: slave '
              'device failure, what a WAGO coupler answers after its watchdog expired).', '-',
              1, 11),
    ParamSpec('diagnostics_period', 1.0, 'Period of the /diagnostics output.', 's', 0.05, 60.0,
              read_only=True),
    ParamSpec('io_process', True, 'Run the module (server, physics, fieldbus watchdog) in a '
              'child process of its own, which goes on answering and zeroes its output on time '
              'whatever this ROS process does (a DDS publish blocked for a second on a killed '
              "peer's shared-memory lock stops every thread of this process); false: threads "
              'of this process.', read_only=True),
    ParamSpec('path_file', '', 'CNC path file (CSV, as the setpoint generator reads it) whose '
              'curvature the simulated contact takes at force_setpoint.arc_length, as plant_sim '
              "does with its path_file (give the generator's file); empty: the plant's fixed "
              'curvature radius.', read_only=True),
    ParamSpec('contact_patch', 'hertz', "With path_file: 'hertz' averages the path's curvature "
              "over the contact's Hertz patch, 'point' takes it at the contact point (as "
              "plant_sim's contact_patch).", choices=PATCH_CHOICES, read_only=True),
    rt_priority_spec("the module's process (its child with io_process, else this process)"),
]
SPECS_BY_NAME = {s.name: s for s in SPECS}


class VirtualIoNode(Node):
    """Virtual Modbus TCP I/O module with the pneumatic plant behind it.

    Attributes
    ----------
    cell : VirtualCell or CellProcess
        The module: in this process, or in a child (``io_process``).
    port : int
        The port listened on (the bound one with ``port`` 0).

    Raises
    ------
    ValueError
        A bad start-up parameter or profile, or a port that cannot be bound.
    """

    def __init__(self, **kwargs):
        super().__init__('virtual_io', **kwargs)
        self.values = rc.declare(self, SPECS)
        v = self.values
        self.profile = daq.load_profile(v['profile'])
        kw = dict(profile_spec=v['profile'], host=v['host'], port=v['port'],
                  sample_rate=v['sample_rate'], sensor_noise=v['sensor_noise'], seed=v['seed'],
                  step_period=v['step_period'], max_catchup=v['max_catchup'],
                  settings={k: v[k] for k in SETTINGS}, path_file=v['path_file'],
                  contact_patch=v['contact_patch'])
        self._process = bool(v['io_process'])
        if self._process:
            self.cell = CellProcess(rt_priority=v['rt_priority'], **kw)
            self.cell.start()
        else:
            self.cell = VirtualCell(**kw)
            self.cell.start()
            self.create_timer(v['step_period'], self.cell.tick)
            sched = rc.apply_rt_priority(self, v['rt_priority'])
            self.cell.scheduling, self.cell.scheduling_refused = str(sched), sched.reason
        refused = self.snapshot().get('scheduling_refused', '')
        if refused and self._process:
            self.get_logger().warning('real-time scheduling of the module process refused, '
                                      f'running time-shared: {refused}')
        elif v['rt_priority'] and self._process:
            self.get_logger().info('real-time scheduling of the module process: '
                                   f'{self.snapshot().get("scheduling")}')
        self.port = self.cell.port
        where = f'child process {self.cell.pid}' if self._process else 'this process'
        self.get_logger().info(f'{self.profile.module} (profile {self.profile.name}) on '
                               f'{v["host"]}:{self.port} ({where})')
        self._warn_fault()
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', rc.DIAGNOSTICS_QOS)
        self._input_warning = ''
        if v['path_file']:
            # the CNC's place along the path: the setpoint generator's arc length stands in
            self.create_subscription(ForceSetpoint, 'force_setpoint', self._on_setpoint,
                                     rc.SETPOINT_QOS)
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)
        self.create_timer(v['diagnostics_period'], self.publish_diagnostics)

    def _on_setpoint(self, msg):
        s_mm = msg.arc_length
        if not math.isfinite(s_mm):
            self._input_warning = f'force_setpoint.arc_length {s_mm!r} mm ignored'
            self.get_logger().warning(self._input_warning, throttle_duration_sec=5.0)
            return
        self.cell.set_arc_length(s_mm * 1e-3)

    # ------------------------------------------------------------------ parameters
    def _on_set(self, params):
        _, reason = rc.changed_values(SPECS_BY_NAME, params)
        return rc.result(reason)

    def _post_set(self, params):
        changed, _ = rc.changed_values(SPECS_BY_NAME, params)
        self.values.update(changed)
        self.cell.apply({k: self.values[k] for k in SETTINGS})
        self._warn_fault()

    def _warn_fault(self):
        f = self.values['fault']
        if f != 'none':
            self.get_logger().warning(f'injected fault: {f}')

    # ------------------------------------------------------------------ diagnostics
    def snapshot(self) -> dict:
        """Return the module's state: its child's latest snapshot, or one taken now."""
        return dict(self.cell.status) if self._process else self.cell.snapshot()

    def publish_diagnostics(self):
        """Publish the module's status on ``/diagnostics`` now."""
        snap = self.snapshot()
        f = self.values['fault']
        level = rc.OK if f == 'none' else rc.WARN
        msg = (f'{self.profile.module} on {self.values["host"]}:{self.port}'
               + ('' if f == 'none' else f'; injected fault {f}'))
        if snap.get('watchdog_expired'):
            level, msg = rc.WARN, msg + '; watchdog expired: outputs at zero'
        age = time.monotonic() - snap.get('taken', time.monotonic())
        if self._process:
            if self.cell.stopped.is_set():
                level, msg = rc.ERROR, msg + '; the module process has ended'
            elif self.cell.errors:
                level, msg = rc.ERROR, msg + '; ' + self.cell.errors[-1]
        if self._input_warning and level == rc.OK:
            level, msg = rc.WARN, msg + '; ' + self._input_warning
        if snap.get('scheduling_refused'):
            level = rc.WARN if level == rc.OK else level
            msg += f'; rt_priority {self.values["rt_priority"]} refused'
        values = {k: snap[k] for k in snap if k not in ('taken', 'port', 'fault',
                                                       'scheduling_refused')}
        if 'output_since' in values:   # system time: to the microsecond, not 6 digits
            values['output_since'] = f'{values["output_since"]:.6f}'
        st = rc.status(f'{self.get_name()}: module', level, msg, hardware_id=self.profile.name,
                       values={'fault': f, 'io_process': self._process, **values,
                               'status_age': age})
        try:
            self.pub_diag.publish(rc.diagnostic_array(self, [st]))
        except Exception:  # noqa: BLE001 - shutdown race
            if self.context.ok():
                raise

    def close(self):
        """Stop the module (the link drops; a bridge then reports it)."""
        if self._process:
            self.cell.stop()
        else:
            self.cell.close()


def main(args=None):
    """Console entry point ``virtual_io [--executor events|single] [--ros-args ...]``."""
    sys.exit(rc.main_with_executor('virtual_io', lambda: VirtualIoNode(), args=args,
                                   specs=SPECS, description=__doc__))


if __name__ == '__main__':
    main()
