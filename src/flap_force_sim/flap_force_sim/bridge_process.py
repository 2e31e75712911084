"""The bridge's Modbus loop and its command watchdog in a child process of their own (ROS-free).

Why: a ROS process can stall for whole seconds in a ``publish()`` (Fast DDS pushes a sample into
each reader's shared-memory port under a mutex that lives in shared memory; a reader SIGKILLed
while holding it leaves it locked, and the push waits out a 1 s lock timeout, one to three times),
and rclpy holds the GIL meanwhile, so every thread of that process stops, the Modbus loop
included: the output kept the last command (5.2 V seen) for 1.0-1.1 s after the controller died
(RELIABILITY.md, "The SIGKILL stall"). A module with a fieldbus watchdog zeroes the output by
itself; one without (the ADAM-6024 profile) cannot. In a child process that never imports rclpy
the loop keeps its period and the command watchdog keeps its promise whatever the ROS process
does.

:class:`LoopProcess` has the attributes of :class:`~flap_force_sim.modbus_io.BridgeLoop` the node
reads (``stats``, ``counts``, ``fault``, ``fault_detail``, ``written_volts``, ``written_fault``,
``backoff.current``, ``link.connected``), mirrored from the child, and calls ``on_sample`` and
``on_fault`` in a reader thread of the parent as the loop thread would. The command goes the other
way through shared memory: :meth:`LoopProcess.set_command` stores the voltage and its arrival
time (``time.monotonic``, one clock for all processes on Linux); the child writes the safe
voltage once the last command is older than ``command_timeout``, and stops, writing the safe
output once, when asked or when the parent process is gone (SIGKILL included).
"""
from __future__ import annotations

import math
import multiprocessing as mp
import signal
import threading
import time
from dataclasses import dataclass
from typing import Callable

from .child_process import read_until_stopped, stop_child

__all__ = ['LoopProcess', 'COMMAND_STATES']

#: Period of the child's status snapshots and of its check that the parent lives [s].
STATUS_PERIOD = 0.05
#: Valve states the parent hands over with a command (shared as their index).
COMMAND_STATES = ('active', 'commanded_safe', 'bad_command')


@dataclass
class _Mirror:
    connected: bool = False
    host: str = ''
    port: int = 0
    current: float = 0.0          # the backoff's current delay [s]


def _snapshot(loop, link) -> dict:
    return {'stats': dict(loop.stats), 'counts': dict(loop.counts), 'fault': loop.fault,
            'fault_detail': loop.fault_detail, 'connected': bool(link.connected),
            'backoff': float(loop.backoff.current)}


def _child(profile_spec, host, port, io_timeout, rate, loop_kwargs, cmd, timeout, u_safe, stop,
           out, rt_priority=0) -> None:
    """Run the loop until ``stop`` is set or the parent dies; then write safe once and close."""
    # the ROS process decides when this one stops: a terminal's or launch's SIGINT/SIGTERM to the
    # process group goes to the parent, which stops this child through ``stop``
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    from flap_force_common.realtime import set_realtime

    from . import daq
    from .modbus_io import BridgeLoop, ModbusLink

    # before the loop's thread starts, which inherits the policy
    sched = set_realtime(int(rt_priority))
    out.put(('scheduling', str(sched), sched.reason))

    profile = daq.load_profile(profile_spec)
    link = ModbusLink(profile, host, port, io_timeout)
    parent = mp.parent_process()

    decided = ['waiting']   # the valve state behind the voltage of this period's exchange

    def command() -> float:
        with cmd.get_lock():
            u, arrival, have, code = cmd[0], cmd[1], cmd[2], cmd[3]
        if not have:
            decided[0] = 'waiting'
            return u_safe
        if time.monotonic() - arrival > timeout.value:
            decided[0] = 'timeout'
            return u_safe
        decided[0] = COMMAND_STATES[int(code)]
        return u

    loop = None

    def on_sample(stamp_ns, decoded) -> None:
        out.put(('sample', stamp_ns, dict(decoded.values), dict(decoded.faults),
                 loop.written_volts, loop.written_fault, decided[0], time.monotonic()))

    def on_fault(name, detail) -> None:
        out.put(('fault', name, detail, _snapshot(loop, link)))

    loop = BridgeLoop(profile, link, rate, command, on_sample, on_fault, **loop_kwargs)
    loop.start()
    try:
        while not stop.wait(STATUS_PERIOD):
            out.put(('status', _snapshot(loop, link)))
            if parent is not None and not parent.is_alive():
                break
    finally:
        loop.stop()                  # writes the safe output once and closes the link
        out.put(('status', _snapshot(loop, link)))
        out.put(('stopped',))


class LoopProcess:
    """:class:`~flap_force_sim.modbus_io.BridgeLoop` in a child process, the watchdog there too.

    Parameters
    ----------
    profile_spec : str
        I/O profile, a shipped name or a path (:func:`flap_force_sim.daq.load_profile`).
    host : str
    port : int
    io_timeout : float
        Modbus transaction timeout [s].
    rate : float
        Loop rate [Hz].
    command_timeout : float
        The child writes ``u_safe`` once the last command is older than this [s].
    u_safe : float
        The output's safe voltage [V].
    on_sample, on_fault : callable
        As for BridgeLoop; called from a reader thread of this process.
    backoff_initial, backoff_max, stale_after : float
        As for BridgeLoop [s]; stamps are ``time.time_ns`` (the system clock).
    rt_priority : int
        ``SCHED_FIFO`` priority of the child (0: time-shared;
        :func:`flap_force_common.realtime.set_realtime`), reported in :attr:`scheduling`.
    """

    def __init__(self, profile_spec: str, host: str, port: int, io_timeout: float, rate: float,
                 command_timeout: float, u_safe: float, on_sample: Callable,
                 on_fault: Callable, backoff_initial: float = 0.05, backoff_max: float = 2.0,
                 stale_after: float = 0.25, rt_priority: int = 0):
        ctx = mp.get_context('spawn')    # never fork a process that runs DDS threads
        # voltage [V], arrival [s monotonic], have (0/1), state (index in COMMAND_STATES)
        self._cmd = ctx.Array('d', [u_safe, 0.0, 0.0, 0.0])
        self._timeout = ctx.Value('d', float(command_timeout))
        self._stop = ctx.Event()
        self._out = ctx.Queue()
        loop_kwargs = dict(backoff_initial=backoff_initial, backoff_max=backoff_max,
                           stale_after=stale_after)
        self._proc = ctx.Process(
            target=_child, name='daq_bridge_io', daemon=True,
            args=(profile_spec, host, int(port), float(io_timeout), float(rate), loop_kwargs,
                  self._cmd, self._timeout, float(u_safe), self._stop, self._out,
                  int(rt_priority)))
        self.on_sample, self.on_fault = on_sample, on_fault
        self.period = 1.0 / float(rate)
        self.stats = {'periods': 0, 'exchanges': 0, 'missed_periods': 0, 'reconnects': 0,
                      'connects': 0, 'safe_writes': 0, 'resyncs': 0, 'rtt_sum': 0.0,
                      'rtt_max': 0.0}
        self.counts = {}
        self.fault = ''
        self.fault_detail = ''
        self.written_volts = math.nan
        self.written_fault = ''
        self.written_state = 'waiting'   # the child's valve state behind written_volts
        #: The child's scheduling (:class:`flap_force_common.realtime.Scheduling` as text) and
        #: the reason a real-time priority was refused there (``''``: not refused).
        self.scheduling, self.scheduling_refused = '', ''
        #: Longest time from the child's sample to its hand-over here since the last
        #: :meth:`take_delivery_max` [s] (a late one means this ROS process was held up).
        self.delivery_max = 0.0
        self.link = _Mirror(host=host, port=int(port))
        self.backoff = self.link           # ``backoff.current`` as BridgeLoop's
        self.stopped = threading.Event()   # the child has stopped (after writing safe)
        self._reader = None

    # ----------------------------------------------------------------------- control
    @property
    def pid(self):
        """Process id of the child (None before :meth:`start`)."""
        return self._proc.pid

    def set_command(self, volts: float, arrival: float | None = None,
                    state: str = 'active') -> None:
        """Hand the child the voltage to write, when its command arrived and the valve state.

        ``volts`` [V], ``arrival`` [s, ``time.monotonic``], ``state`` one of
        :data:`COMMAND_STATES` (the safe ones come with the safe voltage).
        """
        code = float(COMMAND_STATES.index(state))
        with self._cmd.get_lock():
            self._cmd[0] = float(volts)
            self._cmd[1] = time.monotonic() if arrival is None else float(arrival)
            self._cmd[2] = 1.0
            self._cmd[3] = code

    def set_command_timeout(self, seconds: float) -> None:
        """Change the child's command watchdog [s]."""
        self._timeout.value = float(seconds)

    def start(self) -> None:
        """Start the child process and the reader thread."""
        self._proc.start()
        self._reader = threading.Thread(target=self._read, name='daq_bridge_io_reader',
                                        daemon=True)
        self._reader.start()

    def stop(self, timeout: float = 3.0) -> None:
        """Stop the child (it writes the safe output once and closes the link) and the reader."""
        stop_child(self._proc, self._stop, self._reader, timeout)

    def take_delivery_max(self) -> float:
        """Return :attr:`delivery_max` [s] and start a new window."""
        d, self.delivery_max = self.delivery_max, 0.0
        return d

    # ----------------------------------------------------------------------- mirror
    def _status(self, snap: dict) -> None:
        self.stats.update(snap['stats'])
        self.counts = snap['counts']
        self.fault, self.fault_detail = snap['fault'], snap['fault_detail']
        self.link.connected = snap['connected']
        self.link.current = snap['backoff']

    def _handle(self, msg: tuple) -> None:
        from .daq import Decoded

        kind = msg[0]
        if kind == 'sample':
            (_, stamp, values, faults, self.written_volts, self.written_fault,
             self.written_state, sent) = msg
            delay = time.monotonic() - sent
            if delay > self.delivery_max:
                self.delivery_max = delay
            self.on_sample(stamp, Decoded(values, faults))
        elif kind == 'fault':
            self._status(msg[3])
            self.on_fault(msg[1], msg[2])
        elif kind == 'status':
            self._status(msg[1])
        elif kind == 'scheduling':
            self.scheduling, self.scheduling_refused = msg[1], msg[2]

    def _read(self) -> None:
        read_until_stopped(self._out, self._proc, self._handle)
        self.stopped.set()
