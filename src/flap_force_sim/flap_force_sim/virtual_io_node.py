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

With their defaults, ``virtual_io``, ``daq_bridge`` and ``controller`` started without arguments
run together as a cell.
"""
from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from flap_force_common import ros as rc
from flap_force_common.params import ParamSpec

from . import daq
from .modbus_io import VirtualModule, VirtualServer
from .params import PlantParams
from .plant import PneumaticPlant

__all__ = ['VirtualIoNode', 'SPECS', 'main', 'FAULT_CHOICES']

FAULT_CHOICES = ('none', 'drop', 'freeze', 'exception', 'wire_break')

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
]
SPECS_BY_NAME = {s.name: s for s in SPECS}


class VirtualIoNode(Node):
    """Virtual Modbus TCP I/O module with the pneumatic plant behind it.

    Raises
    ------
    ValueError
        A bad start-up parameter or profile; OSError when the port cannot be bound.
    """

    def __init__(self, **kwargs):
        super().__init__('virtual_io', **kwargs)
        self.values = rc.declare(self, SPECS)
        v = self.values
        self.profile = daq.load_profile(v['profile'])
        params = PlantParams(sensor_rate=v['sample_rate'], sensor_noise_rms=v['sensor_noise'])
        self.plant = PneumaticPlant(params, seed=v['seed'], dt_sim=1e-4)
        self.plant.reset(gap=0.0)
        self._last = time.monotonic()
        self.stats = {'steps': 0, 'overruns': 0, 'dropped_time': 0.0}
        self.module = VirtualModule(self.profile, self._refresh)
        self.server = VirtualServer(self.module, v['host'], v['port'], v['latency'], v['jitter'],
                                    seed=v['seed'])
        try:
            self.server.start()
        except OSError as exc:
            raise ValueError(f"cannot listen on {v['host']}:{v['port']}: {exc}") from None
        self.get_logger().info(f'{self.profile.module} (profile {self.profile.name}) on '
                               f'{v["host"]}:{self.server.port}')
        self._apply_fault()
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', rc.DIAGNOSTICS_QOS)
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)
        self.create_timer(v['step_period'], self._tick)
        self.create_timer(v['diagnostics_period'], self.publish_diagnostics)

    # ------------------------------------------------------------------ physics
    def _refresh(self, volts: float) -> dict:
        """Advance the plant to now holding ``volts``; the sensors' values (module lock held)."""
        now = time.monotonic()
        dt = now - self._last
        if dt > 1e-6:
            cap = self.values['max_catchup']
            if dt > cap:
                self.stats['overruns'] += 1
                self.stats['dropped_time'] += dt - cap
                dt = cap
            self.plant.step(volts, dt)
            self.stats['steps'] += 1
            self._last = now
            m = self.plant.sample()   # the module's inputs read now
        else:
            m = self.plant.measure()
        return {'force': float(m.force[0]), 'pressure': float(m.pressure[0]),
                'position': float(m.position[0])}

    def _tick(self):
        mod = self.module
        with mod.lock:
            mod.check_watchdog()
            if time.monotonic() - self._last >= self.values['step_period']:
                self._refresh(mod.output_volts)

    # ------------------------------------------------------------------ parameters
    def _on_set(self, params):
        _, reason = rc.changed_values(SPECS_BY_NAME, params)
        return rc.result(reason)

    def _post_set(self, params):
        changed, _ = rc.changed_values(SPECS_BY_NAME, params)
        self.values.update(changed)
        self.server.latency = self.values['latency']
        self.server.jitter = self.values['jitter']
        self._apply_fault()

    def _apply_fault(self):
        f = self.values['fault']
        mod = self.module
        with mod.lock:
            mod.freeze = f == 'freeze'
            mod.exception_code = self.values['exception_code'] if f == 'exception' else 0
            mod.wire_break = self.values['fault_channel'] if f == 'wire_break' else ''
        self.server.set_link(f != 'drop')
        if f != 'none':
            self.get_logger().warning(f'injected fault: {f}')

    # ------------------------------------------------------------------ diagnostics
    def publish_diagnostics(self):
        """Publish the module's status on ``/diagnostics`` now."""
        mod = self.module
        f = self.values['fault']
        level = rc.OK if f == 'none' else rc.WARN
        msg = (f'{self.profile.module} on {self.values["host"]}:{self.server.port}'
               + ('' if f == 'none' else f'; injected fault {f}'))
        if mod.wd_expired:
            level, msg = rc.WARN, msg + '; watchdog expired: outputs at zero'
        st = rc.status(f'{self.get_name()}: module', level, msg, hardware_id=self.profile.name,
                       values={'fault': f, 'listening': self.server.listening,
                               'requests': mod.requests, 'exceptions': mod.exceptions,
                               'watchdog_running': mod.wd_running,
                               'watchdog_expired': mod.wd_expired,
                               'watchdog_expiries': mod.watchdog_expiries,
                               'output_voltage': mod.output_volts,
                               'force': float(self.plant.true_force[0]),
                               'plant_time': self.plant.time, **self.stats})
        try:
            self.pub_diag.publish(rc.diagnostic_array(self, [st]))
        except Exception:  # noqa: BLE001 - shutdown race
            if self.context.ok():
                raise

    def close(self):
        """Stop the server (the link drops; a bridge then reports it)."""
        self.server.stop()


def main(args=None):
    """Console entry point ``virtual_io [--executor events|single] [--ros-args ...]``."""
    sys.exit(rc.main_with_executor('virtual_io', lambda: VirtualIoNode(), args=args,
                                   specs=SPECS, description=__doc__))


if __name__ == '__main__':
    main()
