"""ROS 2 plumbing shared by every flap-force node: parameter declarations, QoS, diagnostics, main().

The algorithms stay ROS-free (plant, contact model, controllers, setpoints, metrics); this module is
the thin layer the nodes of both packages use to turn their frozen-dataclass configurations into
declared,
described and range-checked ROS parameters, and to refuse a bad runtime change with the core's
reason. It lives in ``flap_force_common`` because both sides of the loop need it: the plant side
(``flap_force_sim``: simulator, DAQ bridge) and the control side (``flap_force_control``), and
neither should reach into the other for plumbing. The ROS-free parts (parameter specifications, the
configuration base) are :mod:`flap_force_common.params` and :mod:`flap_force_common.config`.
"""
from __future__ import annotations

import faulthandler
import math
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Iterable, Mapping, Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy

# re-exported for the nodes (rc.ParamSpec, rc.changed_values, ...)
from .params import ParamSpec, changed_values, check_value, format_value  # noqa: F401

#: Sensor and command streams (force, pressure, valve command, controller state): keep last, best
#: effort, like ``qos_profile_sensor_data``. A late sample is worthless; a retransmission only adds
#: lag.
SENSOR_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=5,
                        reliability=QoSReliabilityPolicy.BEST_EFFORT,
                        durability=QoSDurabilityPolicy.VOLATILE)
#: Setpoints: reliable and transient local, so a controller that starts late still gets the last
#: one.
SETPOINT_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=1,
                          reliability=QoSReliabilityPolicy.RELIABLE,
                          durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
#: Metrics: reliable, volatile.
METRICS_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=10,
                         reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.VOLATILE)
#: /diagnostics as diagnostic_updater publishes it (reliable, volatile, depth 10).
DIAGNOSTICS_QOS = METRICS_QOS


def declare(node, specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Declare every spec on ``node``; return ``{name: value}``.

    Overrides from the command line or ``parameter_overrides`` are already applied. Raises
    ValueError naming a bad start-up value.
    """
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    values = {}
    overrides = getattr(node, '_parameter_overrides', {})
    for spec in specs:
        _coerce_override(overrides, spec)
        try:
            param = node.declare_parameter(spec.name, spec.default, spec.descriptor())
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            raise ValueError(f'parameter {spec.name}: {exc}') from None
        value = param.value
        reason = check_value(spec, value)
        if reason:
            raise ValueError(f'parameter {spec.name}: {reason}')
        values[spec.name] = value
    return values


def _coerce_override(overrides: dict, spec: ParamSpec) -> None:
    """Let ``-p rate:=1000`` (an integer on the command line) set a double parameter.

    As users expect; rclpy itself would refuse the declaration with a type error.
    """
    p = overrides.get(spec.name)
    if p is None or isinstance(spec.default, bool):
        return
    if isinstance(spec.default, float) and p.type_ == Parameter.Type.INTEGER:
        overrides[spec.name] = Parameter(spec.name, Parameter.Type.DOUBLE, float(p.value))
    elif (isinstance(spec.default, (list, tuple)) and spec.default
          and all(isinstance(v, float) for v in spec.default)
          and p.type_ == Parameter.Type.INTEGER_ARRAY):
        overrides[spec.name] = Parameter(spec.name, Parameter.Type.DOUBLE_ARRAY,
                                         [float(v) for v in p.value])


def result(reason: str | None) -> SetParametersResult:
    """Return a ``SetParametersResult``: success when ``reason`` is None, else refused with it."""
    if reason:
        return SetParametersResult(successful=False, reason=reason)
    return SetParametersResult(successful=True)


def status(name: str, level: int, message: str, hardware_id: str = '',
           values: Mapping[str, Any] | None = None) -> DiagnosticStatus:
    """Build a ``DiagnosticStatus`` (level: DiagnosticStatus.OK/WARN/ERROR/STALE, bytes or int)."""
    st = DiagnosticStatus()
    st.level = level if isinstance(level, bytes) else bytes([int(level)])
    st.name = name
    st.message = message
    st.hardware_id = hardware_id
    for k, v in (values or {}).items():
        st.values.append(KeyValue(key=str(k), value=_fmt(v)))
    return st


def _fmt(v) -> str:
    if isinstance(v, float):
        return f'{v:.6g}'
    return str(v)


def diagnostic_array(node, statuses: Sequence[DiagnosticStatus]) -> DiagnosticArray:
    """Build a ``DiagnosticArray`` stamped with ``node``'s clock."""
    arr = DiagnosticArray()
    arr.header.stamp = node.get_clock().now().to_msg()
    arr.status = list(statuses)
    return arr


OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


def apply_rt_priority(node, priority: int, what: str = 'this process'):
    """Put ``what`` (every thread of this process) under ``SCHED_FIFO`` ``priority``; log it.

    :func:`flap_force_common.realtime.set_realtime`; a refusal is logged as a warning with its
    reason and the node runs on time-shared. Returns the
    :class:`~flap_force_common.realtime.Scheduling` (for ``/diagnostics``).
    """
    from .realtime import set_realtime

    sched = set_realtime(int(priority))
    log = node.get_logger()
    if sched.refused:
        log.warning(f'real-time scheduling of {what} refused, running time-shared: '
                    f'{sched.reason}')
    elif priority:
        log.info(f'real-time scheduling of {what}: {sched}')
    return sched


def stamp_to_sec(stamp) -> float:
    """``builtin_interfaces/Time`` to seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


class EventsLoop:
    """rclpy's EventsExecutor with the ``spin_once`` / ``shutdown`` interface :func:`run` uses.

    The EventsExecutor costs about half the CPU per 1 kHz tick of the SingleThreadedExecutor
    (docs/plant_sim.md). :func:`run` spins it in steps of at most 0.1 s (``EventsExecutor.spin()``
    of rclpy 7.1 (Jazzy) does not return on a signal).
    """

    def __init__(self):
        from rclpy.experimental import EventsExecutor
        self._ex = EventsExecutor()

    def add_node(self, node):
        self._ex.add_node(node)

    def spin_once(self, timeout_sec=None):
        self._ex.spin_once(timeout_sec=timeout_sec)

    def shutdown(self):
        self._ex.shutdown()


def executor_factory(kind: str):
    """``'events'`` (default of the fast nodes) or ``'single'`` (SingleThreadedExecutor)."""
    if kind == 'single':
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor
    if kind == 'events':
        return EventsLoop
    raise ValueError(f"executor must be 'events' or 'single', got {kind!r}")


def _type_name(default) -> str:
    if isinstance(default, bool):
        return 'bool'
    if isinstance(default, int):
        return 'integer'
    if isinstance(default, float):
        return 'double'
    if isinstance(default, str):
        return 'string'
    if isinstance(default, (list, tuple)):
        inner = {_type_name(v) for v in default}
        return (inner.pop() if len(inner) == 1 else 'string') + '[]'
    return type(default).__name__


def params_help(specs: Iterable[ParamSpec], width: int = 100) -> str:
    """Render the parameter part of a node's ``--help``.

    Per spec its name, type and default, unit, range or choices, whether it is read-only, and its
    description (generated from the specs, ROS-free).
    """
    import textwrap

    specs = list(specs)
    if not specs:
        return ''
    lines = ['parameters (set with --ros-args -p NAME:=VALUE or --ros-args --params-file FILE):']
    for s in specs:
        facts = [f'{_type_name(s.default)}, default {format_value(s.default)}']
        if s.unit and s.unit != '-':
            facts.append(f'unit {s.unit}')
        if s.choices:
            facts.append('one of ' + ', '.join(s.choices))
        elif s.min is not None or s.max is not None:
            lo = '' if s.min is None else format_value(s.min)
            hi = '' if s.max is None else format_value(s.max)
            facts.append(f'range [{lo}, {hi}]' + (', inf allowed' if s.allow_inf else ''))
        if s.read_only:
            facts.append('read-only')
        lines.append(f'  {s.name}  ({"; ".join(facts)})')
        lines.extend(textwrap.wrap(' '.join(s.description.split()), width=width,
                                   initial_indent='      ', subsequent_indent='      '))
    return '\n'.join(lines)


def _summary(description: str | None) -> str | None:
    """First paragraph of a module docstring (the ``--help`` description)."""
    if not description:
        return None
    import textwrap
    return textwrap.dedent(description).strip().split('\n\n', 1)[0]


def node_arg_parser(prog: str, specs: Iterable[ParamSpec] = (), description: str | None = None,
                    executor_default: str | None = 'events'):
    """Build the ``argparse`` parser of a node's own options (``-h/--help``, ``--executor``).

    Its help lists the node's parameters from ``specs``. ROS arguments (``--ros-args ...``) are not
    its business: strip them with ``rclpy.utilities.remove_ros_args`` before parsing.
    """
    import argparse
    import textwrap

    usage = f'{prog} [-h]' + (' [--executor {events,single}]' if executor_default else '') + \
        ' [--ros-args [-p NAME:=VALUE ...] [--params-file FILE] [-r FROM:=TO ...]]'
    epilog = params_help(specs)
    epilog += ('\n\n' if epilog else '') + textwrap.fill(
        'stopping: SIGINT or SIGTERM (any number, from anyone) stops the node in order and it '
        'exits 0; a stop that does not finish within its deadline ends the process with a '
        'message and status 1.', width=100)
    ap = argparse.ArgumentParser(prog=prog, usage=usage, description=_summary(description),
                                 epilog=epilog,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    if executor_default:
        ap.add_argument('--executor', choices=('events', 'single'), default=executor_default,
                        help=f'rclpy executor (default: {executor_default}; '
                             'events costs about half the CPU per tick, see docs/plant_sim.md)')
    return ap


def main_with_executor(prog: str, node_factory, args=None, default: str = 'events', *,
                       specs: Iterable[ParamSpec] = (), description: str | None = None,
                       **run_options) -> int:
    """Run ``main()`` of a node: ``prog [-h] [--executor events|single] [--ros-args ...]``.

    ``-h``/``--help`` prints the usage and the parameters (from ``specs``) and returns 0 before
    anything starts (no ``rclpy.init``, no node, no file); a bad option returns 2. Otherwise the
    node
    runs under :func:`run` (``run_options``: ``refused``, ``stop_timeout``, ``force_after``) with
    the
    chosen executor; ``default=None`` offers no ``--executor`` option and uses the EventsExecutor.
    After the stop the process ignores SIGINT and SIGTERM while it exits (see :func:`run`).
    """
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if args is None else args)
    ap = node_arg_parser(prog, specs, description, default)
    try:
        opts = ap.parse_args(remove_ros_args(argv)[1:])
    except SystemExit as exc:  # --help (0) or a usage error (2): nothing was started
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    kind = getattr(opts, 'executor', None) or 'events'
    run_options.setdefault('prog', prog)
    run_options.setdefault('restore_signals', False)
    return run(node_factory, args=argv, executor_factory=executor_factory(kind), **run_options)


#: Seconds after ``stop_timeout`` at which a console script still alive is ended by SIGALRM's
#: default action (:class:`_StopRequest`).
HARD_STOP_MARGIN = 5.0


class _StopRequest:
    """Signal handler that only records the stop request (SIGINT, SIGTERM, any number).

    The first signal sets :attr:`event`; later ones are counted and otherwise ignored while the stop
    proceeds in order: never raise from a handler, since Python runs it in the main thread between
    bytecodes, which during the stop is inside rclpy (a KeyboardInterrupt raised in an executor's or
    entity's shutdown aborts the process with ``terminate called ... KeyboardInterrupt``, exit -6).
    Bounded escalation: a stop that is not done ``stop_timeout`` s after the first signal is ended
    by
    the watchdog thread (message on stderr, status 1); with ``force_after`` set, a further signal at
    least that long after the first ends it at once in the same way.

    The watchdog is a Python thread: it cannot run while another thread holds the GIL inside C
    (a Fast DDS publish blocked on a shared-memory lock, RELIABILITY.md "The SIGKILL stall"), nor
    once the interpreter finalises after the stop. With ``hard`` (console scripts, whose process
    ends with the stop) the first signal also arms ``alarm(stop_timeout + HARD_STOP_MARGIN)``:
    the kernel then ends a process still alive by SIGALRM's default action (status -14, 142
    from a shell) with no Python code needed. Halfway between the two deadlines
    :func:`faulthandler.dump_traceback_later` writes every thread's Python stack to stderr
    (``Timeout (0:00:12.500000)!`` and the frames; its thread is in C and needs no GIL), so a
    stop that ends by the alarm says where it hung. Neither is armed in-process (``hard``
    false), where the alarm would end the host and the dump would replace pytest's own.
    """

    def __init__(self, prog: str, stop_timeout: float | None, force_after: float | None,
                 hard: bool = False):
        self.prog = prog
        self.stop_timeout = stop_timeout
        self.force_after = force_after
        self.hard = hard and stop_timeout is not None and hasattr(signal, 'alarm')
        self.event = threading.Event()
        self.done = threading.Event()
        self.first = None
        self.count = 0
        self._watchdog = None
        if stop_timeout is not None:
            self._watchdog = threading.Thread(target=self._watch, name='stop_watchdog', daemon=True)
            self._watchdog.start()

    def __call__(self, signum, frame):
        self.count += 1
        now = time.monotonic()
        if self.first is None:
            self.first = now
            if self.hard:
                # the stacks, halfway between the watchdog and the alarm (see the docstring)
                faulthandler.dump_traceback_later(self.stop_timeout + HARD_STOP_MARGIN / 2.0,
                                                  file=sys.__stderr__)
                signal.alarm(max(1, int(math.ceil(self.stop_timeout + HARD_STOP_MARGIN))))
            self.event.set()
            return
        if (self.force_after is not None and not self.done.is_set()
                and now - self.first >= self.force_after):
            self._force(f'signal {signum} {now - self.first:.1f} s after the first, '
                        'stop not finished')

    def _watch(self):
        self.event.wait()
        if not self.done.wait(self.stop_timeout):
            self._force(f'stop not finished {self.stop_timeout:g} s after the first signal')

    def _force(self, why: str):
        if self.done.is_set():
            return
        try:
            os.write(2, f'{self.prog}: {why}; exiting now without a clean stop\n'.encode())
        finally:
            os._exit(1)

    def finish(self):
        self.done.set()
        self.event.set()  # releases the watchdog when no signal came


def run(node_factory: Callable[..., Any], args=None, executor_factory=None, *,
        refused: tuple = (ValueError,), prog: str = 'error', second_signal_interrupts: bool = False,
        stop_timeout: float | None = 10.0, force_after: float | None = None,
        restore_signals: bool = True) -> int:
    """Jazzy ``main()`` body: init, build the node, spin until SIGINT/SIGTERM, stop in order.

    rclpy's own signal handlers are replaced by ones that only set a flag: rclpy's would shut
    the context down, and raise KeyboardInterrupt, in the middle of whatever callback runs at
    that moment (at 1 kHz, usually one that is publishing), which the EventsExecutor reports as
    a FATAL "Exception in 'timers' callback". Here the running callback finishes, the executor
    (spun in steps of at most 0.1 s) stops, the node's ``close()`` runs (with the context still
    valid unless rclpy was shut down from outside: ``close()`` checks what it needs), then the
    node is destroyed and rclpy shut down. An external ``rclpy.shutdown`` also ends the loop.

    Any number of signals, SIGINT or SIGTERM, from anyone (``ros2 launch`` signals each node and
    the terminal's Ctrl-C signals the whole group too: two signals) gives this same stop and status
    0; a signal never raises (see :class:`_StopRequest`). Bounded escalation: a stop not done
    ``stop_timeout`` seconds after the first signal (None: no deadline) ends the process with a
    message on stderr and status 1; with ``force_after`` (seconds, None: never) a further signal
    that late does so at once. With ``restore_signals`` False (console scripts) a process still
    alive :data:`HARD_STOP_MARGIN` s after that deadline, where no Python code could run (a C
    call holding the GIL, the interpreter's finalisation), is ended by SIGALRM (status -14).
    ``second_signal_interrupts=True`` is the former option: it now means ``force_after=2.0``.
    The handlers are installed before ``rclpy.init`` (a signal during start-up stops cleanly
    too); with ``restore_signals`` False (console scripts) SIGINT and SIGTERM are ignored after
    the stop, so a late one cannot kill the exiting process with its default action (which
    Python's finalisation would otherwise reinstate for a Python-level handler).

    A node that refuses its start-up parameters (one of ``refused``) is reported in one line,
    ``<prog>: <reason>`` on stderr, and the status is 2.
    """
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    if second_signal_interrupts and force_after is None:
        force_after = 2.0
    stop = _StopRequest(prog, stop_timeout, force_after, hard=not restore_signals)
    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    executor = None
    code = 0
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        node = node_factory()
        executor = (executor_factory or SingleThreadedExecutor)()
        executor.add_node(node)
        while not stop.event.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except refused as exc:
        print(f'{prog}: {" ".join(str(exc).split())}', file=sys.stderr, flush=True)
        code = 2
    except Exception:  # noqa: BLE001
        if rclpy.ok():
            raise
        # an rclpy error caused by an external shutdown: nothing to report
    finally:
        try:
            if node is not None:
                close = getattr(node, 'close', None)
                if close is not None:
                    close()
                node.destroy_node()
            if executor is not None:
                executor.shutdown()
            rclpy.try_shutdown()
        finally:
            stop.finish()
            for sig, handler in previous.items():
                # Not restored: ignored from here on. Python's finalisation resets a Python-level
                # handler to SIG_DFL (it leaves SIG_IGN alone), and the default action of a second
                # signal arriving while the process exits would kill it with status -2/-15.
                signal.signal(sig, handler if restore_signals else signal.SIG_IGN)
    return code
