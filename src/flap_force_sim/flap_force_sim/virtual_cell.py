"""The virtual I/O module with the simulated cell behind it (ROS-free), here or in a child process.

:class:`VirtualCell` is what ``virtual_io`` serves: the register model of an I/O profile's module
(:class:`~flap_force_sim.modbus_io.VirtualModule`), its pymodbus server
(:class:`~flap_force_sim.modbus_io.VirtualServer`) and the pneumatic plant behind the registers,
stepped on the wall clock at every request and at least every ``step_period`` (:meth:`tick`,
which also runs the module's fieldbus watchdog).

:class:`CellProcess` runs a :class:`VirtualCell` in a child process that never imports rclpy, as
:mod:`flap_force_sim.bridge_process` does for the bridge's loop. Why: a ROS process can stall for
whole seconds inside a ``publish()`` (Fast DDS's shared-memory port mutex left locked by a
SIGKILLed peer, 1000 ms per timed-out lock; rclpy holds the GIL meanwhile, so every thread of the
process stops). A real module does not stop with the cell computer's ROS processes; in its own
process the virtual one does not either: its server answers, its physics runs and its watchdog
zeroes the output on time while the ROS side (parameters, ``/diagnostics``) is held up
(RELIABILITY.md, "The SIGKILL stall"). Run-time settings go to the child through a queue; status
snapshots come back through another, every :data:`STATUS_PERIOD`.
"""
from __future__ import annotations

import math
import multiprocessing as mp
import queue
import signal
import threading
import time

from . import daq
from .child_process import read_until_stopped, stop_child
from .contact_patch import PATCH_CHOICES, ContactPatch, felt_radius
from .modbus_io import VirtualModule, VirtualServer
from .params import PlantParams
from .plant import PneumaticPlant

__all__ = ['VirtualCell', 'CellProcess', 'FAULT_CHOICES', 'STATUS_PERIOD']

#: Faults a :class:`VirtualCell` can be given (``settings['fault']``).
FAULT_CHOICES = ('none', 'drop', 'freeze', 'exception', 'wire_break')
#: Period of the child's status snapshots and of its check that the parent lives [s].
STATUS_PERIOD = 0.01
#: Run-time settings and their defaults.
DEFAULT_SETTINGS = {'latency': 0.001, 'jitter': 0.0002, 'fault': 'none',
                    'fault_channel': 'pressure', 'exception_code': 4}


class VirtualCell:
    """A virtual Modbus TCP I/O module with the pneumatic plant behind its registers.

    Parameters
    ----------
    profile_spec : str
        I/O profile, a shipped name or a YAML path (:func:`flap_force_sim.daq.load_profile`).
    host : str
    port : int
        Where to listen (0: any free port, :attr:`port` after :meth:`start`).
    sample_rate : float
        The module's conversion rate, the force sensor's sample rate [Hz].
    sensor_noise : float
        White noise on the force samples, RMS [N].
    seed : int
        Seed of the sensor noise and of the response jitter.
    step_period : float
        Longest interval between two steps of the physics when no request comes [s].
    max_catchup : float
        Longest wall-time interval one step integrates; the excess is dropped and counted [s].
    settings : dict, optional
        Run-time settings (:data:`DEFAULT_SETTINGS` keys): ``latency`` and ``jitter`` [s] of the
        responses, ``fault`` (one of :data:`FAULT_CHOICES`), ``fault_channel`` (a quantity of
        :data:`flap_force_sim.daq.QUANTITIES`), ``exception_code`` (1-11).
    path_file : str
        CNC path file whose curvature the contact takes at the arc length given by
        :meth:`set_arc_length`, as plant_sim does with its ``path_file`` (``''``: the plant's
        fixed curvature radius).
    contact_patch : str
        With ``path_file``: ``'hertz'``, the curvature averaged over the contact's Hertz patch
        (:func:`flap_force_sim.contact_patch.patch_radius`), or ``'point'``.

    Raises
    ------
    ValueError
        A bad profile, setting or path file (the reason names the line), or contact_patch.
    """

    def __init__(self, profile_spec: str, host: str, port: int, sample_rate: float,
                 sensor_noise: float, seed: int, step_period: float, max_catchup: float,
                 settings: dict | None = None, path_file: str = '',
                 contact_patch: str = 'hertz'):
        if contact_patch not in PATCH_CHOICES:
            raise ValueError(f'contact_patch {contact_patch!r}: one of {", ".join(PATCH_CHOICES)}')
        self._patch = None
        if path_file:
            from flap_force_common.path import PolishPath
            self._patch = ContactPatch.from_path(PolishPath.from_csv(path_file))
        self.contact_patch = contact_patch
        self._half_width = 0.0     # of the patch last averaged over [m]
        self._arc = math.nan       # arc length the curvature was last taken at [m]
        self.profile = daq.load_profile(profile_spec)
        self.host = host
        self.step_period = float(step_period)
        self.max_catchup = float(max_catchup)
        params = PlantParams(sensor_rate=sample_rate, sensor_noise_rms=sensor_noise)
        self.plant = PneumaticPlant(params, seed=seed, dt_sim=1e-4)
        self.plant.reset(gap=0.0)
        self._last = time.monotonic()
        self.stats = {'steps': 0, 'overruns': 0, 'dropped_time': 0.0, 'curvature_refused': 0}
        self.module = VirtualModule(self.profile, self._refresh)
        s = dict(DEFAULT_SETTINGS, **(settings or {}))
        self.server = VirtualServer(self.module, host, port, s['latency'], s['jitter'], seed=seed)
        self.settings = {}
        self._check(s)
        self.settings = s
        #: Scheduling of the process serving it, as text (:mod:`flap_force_common.realtime`).
        self.scheduling = ''
        #: Why a real-time priority was refused there (``''``: not refused).
        self.scheduling_refused = ''

    @staticmethod
    def _check(s: dict) -> None:
        unknown = set(s) - set(DEFAULT_SETTINGS)
        if unknown:
            raise ValueError(f'unknown setting(s): {", ".join(sorted(unknown))}')
        for k in ('latency', 'jitter'):
            if not (math.isfinite(s[k]) and 0.0 <= s[k] <= 1.0):
                raise ValueError(f'{k} {s[k]!r} s: must be within [0, 1] s')
        if s['fault'] not in FAULT_CHOICES:
            raise ValueError(f'fault {s["fault"]!r}: one of {", ".join(FAULT_CHOICES)}')
        if s['fault_channel'] not in daq.QUANTITIES:
            raise ValueError(f'fault_channel {s["fault_channel"]!r}: one of '
                             f'{", ".join(daq.QUANTITIES)}')
        if not 1 <= int(s['exception_code']) <= 11:
            raise ValueError(f'exception_code {s["exception_code"]!r}: within [1, 11]')

    @property
    def port(self) -> int:
        """The port listened on (the bound one after :meth:`start` with port 0)."""
        return self.server.port

    def start(self) -> None:
        """Listen and apply the settings; ValueError when the port cannot be bound."""
        try:
            self.server.start()
        except (OSError, RuntimeError) as exc:   # pymodbus: RuntimeError for a port in use
            self.server.stop()
            raise ValueError(f'cannot listen on {self.host}:{self.server.port}: {exc}') from None
        self.apply(self.settings)

    def close(self) -> None:
        """Stop the server (the link drops; a bridge then reports it)."""
        self.server.stop()

    # ------------------------------------------------------------------ physics
    def _refresh(self, volts: float) -> dict:
        """Advance the plant to now holding ``volts``; the sensors' values (module lock held)."""
        now = time.monotonic()
        dt = now - self._last
        if dt > 1e-6:
            if dt > self.max_catchup:
                self.stats['overruns'] += 1
                self.stats['dropped_time'] += dt - self.max_catchup
                dt = self.max_catchup
            self.plant.step(volts, dt)
            self.stats['steps'] += 1
            self._last = now
            m = self.plant.sample()   # the module's inputs read now
        else:
            m = self.plant.measure()
        return {'force': float(m.force[0]), 'pressure': float(m.pressure[0]),
                'position': float(m.position[0])}

    def set_arc_length(self, s: float) -> None:
        """Put the contact at arc length ``s`` [m] of the path (no-op without ``path_file``).

        The contact then takes the path's curvature there, over its Hertz patch at the present
        interference with ``contact_patch`` ``'hertz'``; a radius the contact model refuses is
        counted (``curvature_refused``) and the previous one kept.
        """
        if self._patch is None or not math.isfinite(s):
            return
        with self.module.lock:
            self._arc = float(s)
            radius, self._half_width = felt_radius(
                self._patch, self._arc, self.plant.contact_models[0],
                float(self.plant.deformation[0]), self._half_width, self.contact_patch)
            if radius != float(self.plant.curvature_radius[0]):
                try:
                    self.plant.set_curvature_radius(radius)
                except ValueError:
                    self.stats['curvature_refused'] += 1

    def tick(self) -> None:
        """Run the module's watchdog, and the physics when no request stepped it for a period."""
        mod = self.module
        with mod.lock:
            mod.check_watchdog()
            if time.monotonic() - self._last >= self.step_period:
                self._refresh(mod.output_volts)

    # ------------------------------------------------------------------ settings
    def apply(self, settings: dict) -> None:
        """Apply run-time settings (a subset of :data:`DEFAULT_SETTINGS`); ValueError if bad."""
        s = dict(self.settings, **settings)
        self._check(s)
        self.settings = s
        self.server.latency = float(s['latency'])
        self.server.jitter = float(s['jitter'])
        f = s['fault']
        mod = self.module
        with mod.lock:
            mod.freeze = f == 'freeze'
            mod.exception_code = int(s['exception_code']) if f == 'exception' else 0
            mod.wire_break = s['fault_channel'] if f == 'wire_break' else ''
        self.server.set_link(f != 'drop')

    def snapshot(self) -> dict:
        """Return the module's and the plant's state now (plain values, picklable)."""
        mod = self.module
        with mod.lock:
            return {'port': int(self.server.port), 'listening': bool(self.server.listening),
                    'requests': mod.requests, 'exceptions': mod.exceptions,
                    'watchdog_running': mod.wd_running, 'watchdog_expired': mod.wd_expired,
                    'watchdog_expiries': mod.watchdog_expiries,
                    'output_voltage': float(mod.output_volts),
                    'output_since': float(mod.output_since),
                    'force': float(self.plant.true_force[0]), 'plant_time': self.plant.time,
                    'fault': self.settings['fault'], 'scheduling': self.scheduling,
                    'curvature_radius_mm': float(self.plant.curvature_radius[0]) * 1e3,
                    'patch_half_width_mm': self._half_width * 1e3,
                    'arc_length_mm': self._arc * 1e3,
                    'scheduling_refused': self.scheduling_refused,
                    'taken': time.monotonic(), **self.stats}


def _child(cell_kwargs: dict, ctl, out, stop, status_period: float, rt_priority: int = 0,
           arc=None) -> None:
    """Run a VirtualCell until ``stop`` is set or the parent dies; then close its server."""
    # the ROS process decides when this one stops (launch's and a terminal's SIGINT/SIGTERM go to
    # the whole process group): it stops this child through ``stop``
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    from flap_force_common.realtime import set_realtime

    try:
        cell = VirtualCell(**cell_kwargs)
        cell.start()
    except (ValueError, OSError) as exc:
        out.put(('error', str(exc)))
        return
    # after the plant's set-up (numba's cache load) and with the server's thread running
    sched = set_realtime(int(rt_priority))
    cell.scheduling, cell.scheduling_refused = str(sched), sched.reason
    out.put(('status', cell.snapshot()))
    parent = mp.parent_process()
    next_status = time.monotonic() + status_period
    last_arc = math.nan
    try:
        while not stop.wait(cell.step_period):
            if arc is not None:
                a = arc.value
                if a != last_arc and math.isfinite(a):
                    cell.set_arc_length(a)
                    last_arc = a
            cell.tick()
            while True:
                try:
                    settings = ctl.get_nowait()
                except queue.Empty:
                    break
                try:
                    cell.apply(settings)
                except ValueError as exc:   # the node checked them: a programming error
                    out.put(('error', f'setting refused by the virtual module: {exc}'))
            now = time.monotonic()
            if now >= next_status:
                out.put(('status', cell.snapshot()))
                next_status = now + status_period
                if parent is not None and not parent.is_alive():
                    break
    finally:
        cell.close()
        out.put(('status', cell.snapshot()))
        out.put(('stopped',))


class CellProcess:
    """A :class:`VirtualCell` in a child process of its own (spawned; it never imports rclpy).

    Parameters
    ----------
    status_period : float
        Period of the child's snapshots [s].
    rt_priority : int
        ``SCHED_FIFO`` priority of the child (0: time-shared;
        :func:`flap_force_common.realtime.set_realtime`); the snapshots' ``scheduling`` says
        what it got and ``scheduling_refused`` why a priority was refused.
    **cell_kwargs
        As for :class:`VirtualCell`.

    Attributes
    ----------
    status : dict
        The latest snapshot (:meth:`VirtualCell.snapshot`), ``taken`` on the child's
        ``time.monotonic`` (one clock for all processes on Linux).
    stopped : threading.Event
        Set once the child has closed its server and ended.
    """

    def __init__(self, status_period: float = STATUS_PERIOD, rt_priority: int = 0,
                 **cell_kwargs):
        VirtualCell._check(dict(DEFAULT_SETTINGS, **(cell_kwargs.get('settings') or {})))
        ctx = mp.get_context('spawn')    # never fork a process that runs DDS threads
        self._ctl = ctx.Queue()
        self._out = ctx.Queue()
        self._stop = ctx.Event()
        self._arc = ctx.Value('d', math.nan, lock=False)   # latest arc length [m], one writer
        self._proc = ctx.Process(target=_child, name='virtual_io_cell', daemon=True,
                                 args=(cell_kwargs, self._ctl, self._out, self._stop,
                                       float(status_period), int(rt_priority), self._arc))
        self.status = {}
        self.errors = []
        self.stopped = threading.Event()
        self._reader = None

    @property
    def pid(self):
        """Process id of the child (None before :meth:`start`)."""
        return self._proc.pid

    @property
    def port(self) -> int:
        """The port the child listens on (known after :meth:`start`)."""
        return int(self.status.get('port', 0))

    def start(self, timeout: float = 30.0) -> None:
        """Start the child and wait for its first snapshot; ValueError with its reason if not."""
        self._proc.start()
        deadline = time.monotonic() + timeout
        while True:
            try:
                msg = self._out.get(timeout=0.2)
            except queue.Empty:
                if not self._proc.is_alive():
                    raise ValueError('the virtual module process ended before it '
                                     f'listened (exit code {self._proc.exitcode})') from None
                if time.monotonic() > deadline:
                    self.stop()
                    raise ValueError(f'the virtual module process did not start within '
                                     f'{timeout} s') from None
                continue
            if msg[0] == 'error':
                self._proc.join(5.0)
                raise ValueError(msg[1])
            if msg[0] == 'status':
                self.status = msg[1]
                break
        self._reader = threading.Thread(target=self._read, name='virtual_io_reader', daemon=True)
        self._reader.start()

    def set_arc_length(self, s: float) -> None:
        """Hand the contact's arc length [m] to the child (:meth:`VirtualCell.set_arc_length`)."""
        self._arc.value = float(s)

    def apply(self, settings: dict) -> None:
        """Hand run-time settings to the child (checked here first; ValueError if bad)."""
        VirtualCell._check(dict(DEFAULT_SETTINGS, **settings))
        self._ctl.put(dict(settings))

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the child (it closes its server) and the reader."""
        stop_child(self._proc, self._stop, self._reader, timeout)
        self.stopped.set()

    def _handle(self, msg: tuple) -> None:
        if msg[0] == 'status':
            self.status = msg[1]
        elif msg[0] == 'error':
            self.errors.append(msg[1])

    def _read(self) -> None:
        read_until_stopped(self._out, self._proc, self._handle)
        self.stopped.set()
