"""Modbus TCP side of the DAQ bridge and of ``virtual_io``, ROS-free (pymodbus 3.16).

* :class:`ModbusLink`: the bridge's sync pymodbus client for one :class:`~.daq.IoProfile`: connect
  (TCP_NODELAY) and set the module's fieldbus watchdog, one period's exchange (FC 23, or a FC 16
  write then a FC 3/4 read), a best-effort safe write; every failure is a :class:`LinkFault` with a
  fault name of :data:`~.daq.FAULTS`.
* :class:`BridgeLoop`: the bridge's loop in its own thread, which is the cell's clock: absolute
  deadlines at the rate, one exchange per period (an exchange that overruns its period is followed
  at once by the next: the module's answer sets the pace), missed periods counted, the output
  driven safe on any fault while the link allows, one late answer swallowed on the same
  connection (``resyncs``), reconnection with bounded exponential backoff otherwise.
* :class:`VirtualModule` and :class:`VirtualServer`: a register model that behaves like a profile's
  module (input block, output block with read-back, WAGO alternative watchdog, exception responses
  for unmapped addresses and unsupported function codes) with injectable faults, served by a
  pymodbus ``ModbusTcpServer`` in an asyncio thread with a response latency and jitter.
"""
from __future__ import annotations

import asyncio
import logging
import math
import random
import socket
import threading
import time
from typing import Callable

from .daq import IoProfile

__all__ = ['LinkFault', 'ModbusLink', 'Backoff', 'BridgeLoop', 'VirtualModule', 'VirtualServer',
           'EXCEPTION_NAMES', 'free_port', 'quiet_pymodbus']

#: Modbus exception codes by name, as the diagnostics print them.
EXCEPTION_NAMES = {1: 'illegal function', 2: 'illegal data address', 3: 'illegal data value',
                   4: 'slave device failure', 5: 'acknowledge', 6: 'slave device busy',
                   10: 'gateway path unavailable', 11: 'gateway target failed to respond'}


def quiet_pymodbus(level: int = logging.CRITICAL) -> None:
    """Keep pymodbus' own logging (per-frame debug, every refused request) off the console.

    The bridge and virtual_io report faults themselves, with names and counts.
    """
    for name in ('pymodbus', 'pymodbus.logging'):
        logging.getLogger(name).setLevel(level)


def free_port(host: str = '127.0.0.1') -> int:
    """Return a TCP port that was free a moment ago (bind to port 0)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class LinkFault(Exception):
    """A failed exchange: ``name`` is one of :data:`~.daq.FAULTS`, ``detail`` says what."""

    def __init__(self, name: str, detail: str, link_up: bool = False):
        super().__init__(f'{name}: {detail}')
        self.name = name
        self.detail = detail
        self.link_up = link_up   # the connection still answers (exception response, bad data)


class ModbusLink:
    """The bridge's pymodbus sync client for one profile.

    Parameters
    ----------
    profile : IoProfile
    host, port : str, int
        The module's address.
    timeout : float
        Connect and response timeout [s].
    """

    def __init__(self, profile: IoProfile, host: str, port: int, timeout: float):
        self.profile = profile
        self.host = host
        self.port = int(port)
        self.timeout = float(timeout)
        self.client = None

    @property
    def connected(self) -> bool:
        """A connection is open."""
        return self.client is not None

    def connect(self) -> None:
        """Open the connection and set the watchdog; raise :class:`LinkFault` on failure."""
        from pymodbus.client import ModbusTcpClient

        quiet_pymodbus()
        self.close()
        client = ModbusTcpClient(self.host, port=self.port, timeout=self.timeout, retries=0)
        try:
            ok = client.connect()
        except Exception as exc:  # noqa: BLE001 - pymodbus/OS errors: all mean "no link"
            ok, why = False, str(exc)
        else:
            why = 'connection refused or timed out'
        if not ok:
            client.close()
            raise LinkFault('link_down', f'cannot connect to {self.host}:{self.port} ({why})')
        sock = getattr(client, 'socket', None)
        if sock is not None:
            try:
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            except OSError:
                pass
        self.client = client
        try:
            self.setup_watchdog()
        except LinkFault as exc:
            self.close()
            raise LinkFault('watchdog_setup', exc.detail) from None

    def setup_watchdog(self) -> None:
        """Set the module's fieldbus watchdog as the profile states (nothing for ``none``)."""
        wd = self.profile.watchdog
        if wd.kind != 'wago_alternative':
            return
        dev = self.profile.device_id
        for reg, value in ((wd.stop_register, 0xAA55), (wd.time_register, wd.counts),
                           (wd.mode_register, 1)):
            self._check(self._call(self.client.write_register, reg, value, device_id=dev),
                        f'watchdog register 0x{reg:04X} := 0x{value:04X}')
        rr = self._call(self.client.read_holding_registers, wd.time_register, count=1,
                        device_id=dev)
        self._check(rr, f'read back of watchdog register 0x{wd.time_register:04X}')
        if list(rr.registers) != [wd.counts]:
            raise LinkFault('watchdog_setup', f'watchdog time reads {list(rr.registers)}, '
                            f'wrote {wd.counts}', link_up=True)

    def _call(self, fn, *args, **kwargs):
        from pymodbus.exceptions import ConnectionException, ModbusIOException

        if self.client is None:
            raise LinkFault('link_down', 'not connected')
        try:
            return fn(*args, **kwargs)
        except ConnectionException as exc:
            text = ' '.join(str(exc).split())
            raise LinkFault('link_down', f'connection lost ({text})') from None
        except ModbusIOException as exc:
            text = ' '.join(str(exc).split())
            if 'closed' in text.lower() or 'connection' in text.lower():
                raise LinkFault('link_down', f'connection lost ({text})') from None
            raise LinkFault('timeout', f'no response within {self.timeout * 1e3:.0f} ms '
                            f'({text})') from None
        except OSError as exc:
            raise LinkFault('link_down', f'socket error ({exc})') from None
        except Exception as exc:  # noqa: BLE001 - a malformed frame and the like
            raise LinkFault('bad_response', f'{type(exc).__name__}: {exc}') from None

    @staticmethod
    def _check(resp, what: str):
        if resp is None:
            raise LinkFault('bad_response', f'{what}: no response object')
        if resp.isError():
            code = getattr(resp, 'exception_code', None)
            raise LinkFault('exception_response',
                            f'{what}: exception {code} ({EXCEPTION_NAMES.get(code, "unknown")})',
                            link_up=True)

    def exchange(self, block: list[int]) -> list[int]:
        """Write the output ``block`` and read the input block: one period's I/O."""
        p = self.profile
        dev = p.device_id
        c = self.client
        if p.transaction == 'fc23':
            rr = self._call(c.readwrite_registers, read_address=p.input_address,
                            read_count=p.input_count, write_address=p.output_address,
                            values=block, device_id=dev)
            self._check(rr, 'FC 23 read/write')
        else:
            wr = self._call(c.write_registers, p.output_address, block, device_id=dev)
            self._check(wr, 'FC 16 write')
            read = c.read_input_registers if p.read_function == 4 else c.read_holding_registers
            rr = self._call(read, p.input_address, count=p.input_count, device_id=dev)
            self._check(rr, f'FC {p.read_function} read')
        regs = list(getattr(rr, 'registers', None) or [])
        if len(regs) != p.input_count:
            raise LinkFault('bad_response', f'expected {p.input_count} registers, got '
                            f'{len(regs)}', link_up=True)
        return regs

    def resync(self, wait: float) -> bool:
        """After a timeout: swallow the late answer so the next request pairs with its own.

        Waits up to ``wait`` [s] for the late response, discards every byte that comes (then
        until the socket has been quiet for 2 ms) and returns True; False when nothing came
        (the module or the link is gone: reconnect). A Modbus TCP master that reconnects on
        every late answer loses the watchdog set-up and a backoff each time; one that does not
        resynchronise pairs each request with the previous one's answer.
        """
        import select

        sock = getattr(self.client, 'socket', None) if self.client is not None else None
        if sock is None:
            return False
        got = False
        deadline = time.monotonic() + float(wait)
        try:
            while True:
                left = deadline - time.monotonic() if not got else 0.002
                if left <= 0.0:
                    return got
                ready, _, _ = select.select([sock], [], [], left)
                if not ready:
                    return got
                data = sock.recv(4096)
                if not data:          # orderly close by the module
                    return False
                got = True
        except (OSError, ValueError):
            return False

    def write_safe(self) -> bool:
        """Write the safe output once, best effort; True when the module acknowledged it."""
        if self.client is None:
            return False
        p = self.profile
        try:
            r = self._call(self.client.write_registers, p.output_address, p.safe_block,
                           device_id=p.device_id)
            return r is not None and not r.isError()
        except LinkFault:
            return False

    def close(self) -> None:
        """Close the connection (idempotent)."""
        c, self.client = self.client, None
        if c is not None:
            try:
                c.close()
            except Exception:  # noqa: BLE001 - closing a broken socket
                pass


class Backoff:
    """Bounded exponential backoff: ``initial``, doubling, at most ``maximum`` [s]."""

    def __init__(self, initial: float, maximum: float):
        self.initial = float(initial)
        self.maximum = float(maximum)
        self.current = 0.0

    def next(self) -> float:
        """Return the next delay [s] and double it."""
        self.current = self.initial if self.current == 0.0 else min(2 * self.current,
                                                                    self.maximum)
        return self.current

    def reset(self) -> None:
        """Start again at ``initial`` (after a successful connection)."""
        self.current = 0.0


class BridgeLoop:
    """The bridge's loop: one exchange per period in a thread of its own.

    Parameters
    ----------
    profile : IoProfile
    link : ModbusLink
    rate : float
        Loop rate [Hz].
    command : callable
        ``command() -> float``: the valve voltage to write this period (the node resolves safe
        state, bad commands and its command watchdog into it).
    on_sample : callable
        ``on_sample(stamp_ns, decoded)`` for each read that came back (faulted channels are in
        ``decoded.faults`` and have no value).
    on_fault : callable
        ``on_fault(name, detail)`` when a fault starts (a link fault, a channel fault, frozen
        inputs); ``on_fault('', '')`` when the loop is healthy again.
    clock_ns : callable
        The time stamps' clock [ns] (the node's ROS clock).
    backoff_initial, backoff_max : float
        Reconnect delays [s].
    stale_after : float
        Inputs bit-identical for longer than this are ``frozen_inputs`` [s] (0: off).
    """

    def __init__(self, profile: IoProfile, link: ModbusLink, rate: float,
                 command: Callable[[], float], on_sample: Callable, on_fault: Callable,
                 clock_ns: Callable[[], int] = time.time_ns, backoff_initial: float = 0.05,
                 backoff_max: float = 2.0, stale_after: float = 0.25):
        self.profile = profile
        self.link = link
        self.period = 1.0 / float(rate)
        self.command = command
        self.on_sample = on_sample
        self.on_fault = on_fault
        self.clock_ns = clock_ns
        self.backoff = Backoff(backoff_initial, backoff_max)
        self.stale_after = float(stale_after)
        self._stop = threading.Event()
        self._thread = None
        self.fault = ''              # active fault name ('' healthy)
        self.fault_detail = ''
        self.counts = {}             # fault name -> occurrences (starts of a fault and samples)
        self.stats = {'periods': 0, 'exchanges': 0, 'missed_periods': 0, 'reconnects': 0,
                      'connects': 0, 'safe_writes': 0, 'resyncs': 0, 'rtt_sum': 0.0,
                      'rtt_max': 0.0}
        self.next_retry = 0.0        # monotonic time of the next connection attempt
        self._last_raw = None
        self._raw_since = 0.0
        self.written_volts = math.nan  # voltage of the last exchange that came back [V]
        self.written_fault = ''         # link fault that held that output safe ('' none)

    # ----------------------------------------------------------------------- control
    def start(self) -> None:
        """Start the loop thread."""
        self._thread = threading.Thread(target=self._run, name='daq_bridge_loop', daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the loop, write the safe output once and close the link."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        if self.link.connected:
            if self.link.write_safe():
                self.stats['safe_writes'] += 1
        self.link.close()

    def _set_fault(self, name: str, detail: str) -> None:
        self.counts[name] = self.counts.get(name, 0) + 1
        if name != self.fault:
            self.fault, self.fault_detail = name, detail
            self.on_fault(name, detail)
        else:
            self.fault_detail = detail

    def _clear_fault(self) -> None:
        if self.fault:
            self.fault, self.fault_detail = '', ''
            self.on_fault('', '')

    # ----------------------------------------------------------------------- loop
    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if not self.link.connected:
                if now < self.next_retry:
                    self._stop.wait(min(self.next_retry - now, 0.05))
                    next_t = time.monotonic()
                    continue
                try:
                    self.link.connect()
                    self.backoff.reset()
                    self.stats['connects'] += 1
                    if self.stats['connects'] > 1:
                        self.stats['reconnects'] += 1
                    self._last_raw = None
                except LinkFault as exc:
                    self._set_fault(exc.name, exc.detail)
                    self.next_retry = time.monotonic() + self.backoff.next()
                    continue
                next_t = time.monotonic()
            self._period()
            self.stats['periods'] += 1
            next_t += self.period
            now = time.monotonic()
            if now > next_t:
                # the exchange overran its period (a slow module): count the periods it covered
                # and go again at once: waiting for the next period boundary would add up to a
                # period of dead time to every sample; the module's answer sets the pace
                missed = int((now - next_t) / self.period)
                self.stats['missed_periods'] += missed
                next_t = now
                continue
            delay = next_t - time.monotonic()
            if delay > 0:
                self._stop.wait(delay) if delay > 0.002 else time.sleep(delay)

    def _period(self) -> None:
        volts = self.command()
        written_fault = self.fault   # the output is held safe for this link fault ('' none)
        if written_fault:
            volts = self.profile.output.safe_voltage
        block = self.profile.output_block(volts)
        t0 = self.clock_ns()
        m0 = time.perf_counter()
        try:
            regs = self.link.exchange(block)
        except LinkFault as exc:
            self._set_fault(exc.name, exc.detail)
            if exc.link_up:
                if self.link.write_safe():
                    self.stats['safe_writes'] += 1
                return
            # a timeout: wait once more for the late answer and discard it; when it came, the
            # connection is in step again and keeps its watchdog (one safe write checks that the
            # module answers its own request). Nothing came, or a lost connection: reconnect
            # from scratch (a late answer must never be taken for a later period's).
            if exc.name == 'timeout' and self.link.resync(self.link.timeout):
                self.stats['resyncs'] += 1
                if self.link.write_safe():
                    self.stats['safe_writes'] += 1
                    return
            self.link.close()
            self.next_retry = time.monotonic() + self.backoff.next()
            return
        rtt = time.perf_counter() - m0
        self.written_volts = volts
        self.written_fault = written_fault
        st = self.stats
        st['exchanges'] += 1
        st['rtt_sum'] += rtt
        if rtt > st['rtt_max']:
            st['rtt_max'] = rtt
        stamp = t0 + int(rtt * 0.5e9)    # the sample is taken between request and response
        decoded = self.profile.decode(regs)
        now = time.monotonic()
        if self.stale_after > 0.0:
            if regs != self._last_raw:
                self._last_raw = regs
                self._raw_since = now
            elif now - self._raw_since > self.stale_after:
                decoded = type(decoded)({}, {q: ('frozen_inputs', f'every input register '
                                                 f'unchanged for {now - self._raw_since:.3f} s')
                                             for q in decoded.values | decoded.faults})
        if decoded.faults:
            q, (name, detail) = next(iter(decoded.faults.items()))
            self._set_fault(name, detail)
        else:
            self._clear_fault()
        self.on_sample(stamp, decoded)


# ================================================================================ virtual module
class VirtualModule:
    """Register model of a profile's module, with the physics behind it and injectable faults.

    Parameters
    ----------
    profile : IoProfile
    refresh : callable
        ``refresh(volts) -> dict``: advance the cell to now holding the output ``volts`` and return
        the engineering values by quantity (called under the module's lock at every request).

    Attributes
    ----------
    freeze : bool
        Input registers keep their last values.
    exception_code : int
        Non-zero: every request is answered with this Modbus exception.
    wire_break : str
        A quantity whose loop is open (reads as 0 V / 0 mA at the terminals).
    output_since : float
        System time (``time.time``) at which the valve output took its present voltage [s]: the
        module's own record of the instant, whoever reads it later and however late.
    """

    def __init__(self, profile: IoProfile, refresh: Callable[[float], dict]):
        self.profile = profile
        self.refresh = refresh
        self.lock = threading.Lock()
        self.inputs = [0] * profile.input_count
        self.outputs = profile.safe_block
        self.freeze = False
        self.exception_code = 0
        self.wire_break = ''
        wd = profile.watchdog
        self.wd_regs = {}
        if wd.kind == 'wago_alternative':
            self.wd_regs = {wd.time_register: 0, wd.stop_register: 0, wd.mode_register: 0}
        self.wd_running = False
        self.wd_expired = False
        self.last_request = time.monotonic()
        self.requests = 0
        self.exceptions = 0
        self.watchdog_expiries = 0
        self._volts_noted = self.output_volts
        self.output_since = time.time()

    # ------------------------------------------------------------------ state
    @property
    def output_volts(self) -> float:
        """Voltage the valve output drives now [V] (0 V while the watchdog has expired)."""
        o = self.profile.output
        if self.wd_expired:
            return o.signal_min if o.signal_min >= 0.0 else 0.0
        return o.decode(self.outputs[o.word])

    def check_watchdog(self, now: float | None = None) -> None:
        """Expire the watchdog when no request came for its time (outputs to zero)."""
        if not self.wd_running or self.wd_expired:
            return
        wd = self.profile.watchdog
        t = self.wd_regs.get(wd.time_register, 0) * wd.time_unit
        now = time.monotonic() if now is None else now
        if t > 0.0 and now - self.last_request > t:
            self.wd_expired = True
            self.watchdog_expiries += 1
            self.outputs = [0] * len(self.outputs)
            self._note_output()

    def _note_output(self) -> None:
        """Stamp :attr:`output_since` when the output's voltage has changed."""
        v = self.output_volts
        if v != self._volts_noted:
            self._volts_noted = v
            self.output_since = time.time()

    def _update_inputs(self) -> None:
        values = self.refresh(self.output_volts)
        if self.freeze:
            return
        for c in self.profile.channels:
            self.inputs[c.word] = c.encode(values.get(c.quantity, math.nan),
                                           wire_break=(self.wire_break == c.quantity))

    def _kick(self) -> None:
        """Run at every request: watchdog bookkeeping, then the physics up to now."""
        now = time.monotonic()
        self.check_watchdog(now)
        self.requests += 1
        self.last_request = now
        wd = self.profile.watchdog
        if self.wd_regs and self.wd_regs.get(wd.mode_register) == 1 and \
                self.wd_regs.get(wd.time_register, 0) > 0:
            if self.wd_expired:   # communication re-established: the outputs work again
                self.wd_expired = False
                self._note_output()
            self.wd_running = True

    # ------------------------------------------------------------------ Modbus access
    def _read_word(self, fc: int, addr: int):
        p = self.profile
        if fc in (3, 4, 23) and p.input_address <= addr < p.input_address + p.input_count:
            return self.inputs[addr - p.input_address]
        rb = p.output.readback_address
        if fc in (3, 4, 23) and rb <= addr < rb + len(self.outputs):
            return self.outputs[addr - rb]
        if fc in (3, 6) and addr in self.wd_regs:
            return self.wd_regs[addr]
        if fc == 6:     # FC 6 echoes the register it wrote
            if p.output_address <= addr < p.output_address + len(self.outputs):
                return self.outputs[addr - p.output_address]
            if rb <= addr < rb + len(self.outputs):
                return self.outputs[addr - rb]
        return None

    def get(self, fc: int, addr: int, count: int):
        """Serve a read: the words, or a Modbus exception code (int)."""
        with self.lock:
            if fc not in (6, 23):   # the write of FC 6 / FC 23 came first and was checked
                bad = self._refuse(fc)
                if bad:
                    return bad
            if fc != 6:
                self._update_inputs()
            out = []
            for a in range(addr, addr + count):
                w = self._read_word(fc, a)
                if w is None:
                    self.exceptions += 1
                    return 2
                out.append(w)
            return out

    def set(self, fc: int, addr: int, values) -> int:
        """Serve a write: 0, or a Modbus exception code."""
        with self.lock:
            bad = self._refuse(fc)
            if bad:
                return bad
            p = self.profile
            wd = p.watchdog
            new = list(self.outputs)
            n = len(new)
            rb = p.output.readback_address
            for i, v in enumerate(values):
                a = addr + i
                if p.output_address <= a < p.output_address + n:
                    new[a - p.output_address] = int(v)
                elif rb <= a < rb + n:
                    new[a - rb] = int(v)
                elif a in self.wd_regs and fc in (6, 16):
                    if a == wd.stop_register and int(v) in (0xAA55, 0x55AA):
                        self.wd_running = False
                        self.wd_expired = False
                        self.wd_regs[wd.mode_register] = 0
                    elif a in (wd.time_register, wd.mode_register) and self.wd_running:
                        self.exceptions += 1
                        return 3   # the time cannot be changed while the watchdog runs
                    else:
                        self.wd_regs[a] = int(v)
                else:
                    self.exceptions += 1
                    return 2
            if not self.wd_expired:
                if new != self.outputs:
                    # the physics up to this instant held the old output: a new value acts
                    # from its write on (FC 23 writes before it reads, and the read must not
                    # see the new output integrated back over the time since the last refresh)
                    self.refresh(self.output_volts)
                self.outputs = new
            self._note_output()
            return 0

    def _refuse(self, fc: int) -> int:
        self._kick()
        if self.exception_code:
            self.exceptions += 1
            return int(self.exception_code)
        if fc == 23 and self.profile.transaction != 'fc23':
            self.exceptions += 1
            return 1
        if fc not in (3, 4, 6, 16, 23):
            self.exceptions += 1
            return 1
        return 0


class _ContextBase:
    """What the pymodbus server asks of a datastore context, handed to a :class:`VirtualModule`."""

    def __init__(self, server: 'VirtualServer'):
        # ModbusServerContext.__init__ is not called (its datastore classes are deprecated and
        # warn): the server only needs these attributes and the coroutines below.
        self.server = server
        self.simdevices = []
        self.old_simulator = True

    async def _delay(self):
        d = self.server.response_delay()
        if d > 0.005:
            await asyncio.sleep(d)
        elif d > 0.0:
            # asyncio timers round to the millisecond (epoll); a short delay blocks the loop
            # instead, with the microsecond precision of time.sleep: one module, one master
            time.sleep(d)

    async def async_getValues(self, device_id, func_code, address, count=1):
        from pymodbus.constants import ExcCodes

        if func_code != 23:
            await self._delay()
        res = self.server.module.get(func_code, address, count)
        return ExcCodes(res) if isinstance(res, int) else res

    async def async_setValues(self, device_id, func_code, address, values):
        from pymodbus.constants import ExcCodes

        await self._delay()
        rc = self.server.module.set(func_code, address, values)
        return ExcCodes(rc) if rc else None

    def device_ids(self):
        return [self.server.module.profile.device_id]


def _context(server: 'VirtualServer'):
    """Return a datastore context for ``server`` that pymodbus accepts (a ModbusServerContext)."""
    from pymodbus.datastore import ModbusServerContext

    cls = type('VirtualContext', (_ContextBase, ModbusServerContext), {})
    return cls(server)


class VirtualServer:
    """A pymodbus Modbus TCP server for a :class:`VirtualModule`, in an asyncio thread.

    Parameters
    ----------
    module : VirtualModule
    host, port : str, int
        Where to listen (port 0: any free port, see :attr:`port` after :meth:`start`).
    latency, jitter : float
        Response delay [s]: ``latency`` plus a uniform ``[-jitter, +jitter]``, at least 0.
    """

    def __init__(self, module: VirtualModule, host: str = '127.0.0.1', port: int = 5020,
                 latency: float = 0.001, jitter: float = 0.0002, seed: int | None = 0):
        self.module = module
        self.host = host
        self.port = int(port)
        self.latency = float(latency)
        self.jitter = float(jitter)
        self._rng = random.Random(seed)
        self._loop = None
        self._thread = None
        self._server = None
        self.listening = False
        self.drops = 0

    def response_delay(self) -> float:
        """Return the delay of the next response [s]."""
        d = self.latency
        if self.jitter > 0.0:
            d += self._rng.uniform(-self.jitter, self.jitter)
        return max(d, 0.0)

    def start(self, timeout: float = 5.0) -> None:
        """Start the thread and listen; raise OSError when the port cannot be bound."""
        ready = threading.Event()
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._run, args=(ready,), name='virtual_io_server',
                                        daemon=True)
        self._thread.start()
        ready.wait(timeout)
        fut = asyncio.run_coroutine_threadsafe(self._listen(), self._loop)
        fut.result(timeout)

    def _run(self, ready):
        asyncio.set_event_loop(self._loop)
        ready.set()
        self._loop.run_forever()

    async def _listen(self):
        from pymodbus.server import ModbusTcpServer

        quiet_pymodbus()
        self._server = ModbusTcpServer(_context(self), address=(self.host, self.port))
        await self._server.serve_forever(background=True)
        sockets = getattr(self._server.transport, 'sockets', None)
        if sockets:
            self.port = sockets[0].getsockname()[1]
        self.listening = True

    async def _close(self):
        if self._server is not None:
            self._server.close()
            self._server = None
        self.listening = False

    def set_link(self, up: bool, timeout: float = 5.0) -> None:
        """Drop the link (close the listener and every connection) or bring it back."""
        if up == self.listening or self._loop is None:
            return
        coro = self._listen() if up else self._close()
        if not up:
            self.drops += 1
        asyncio.run_coroutine_threadsafe(coro, self._loop).result(timeout)

    def stop(self, timeout: float = 5.0) -> None:
        """Close the server and end the thread."""
        if self._loop is None:
            return
        try:
            asyncio.run_coroutine_threadsafe(self._close(), self._loop).result(timeout)
        except Exception:  # noqa: BLE001 - the loop may be gone already
            pass
        self._loop.call_soon_threadsafe(self._loop.stop)
        if self._thread is not None:
            self._thread.join(timeout)
        self._loop = None
