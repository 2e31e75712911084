"""ROS 2 plumbing shared by every flap-force node: parameter declarations, QoS, diagnostics, main().

The algorithms stay ROS-free (plant, contact model, controllers, setpoints, metrics); this module is the
thin layer the nodes of both packages use to turn their frozen-dataclass configurations into declared,
described and range-checked ROS parameters, and to refuse a bad runtime change with the core's reason.
It lives in ``flap_force_sim`` because ``flap_force_control`` depends on that package and not the reverse.
"""
from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping, Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter
from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy)

#: Sensor and command streams (force, pressure, valve command, controller state): keep last, best
#: effort, like ``qos_profile_sensor_data``. A late sample is worthless; a retransmission only adds lag.
SENSOR_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=5,
                        reliability=QoSReliabilityPolicy.BEST_EFFORT,
                        durability=QoSDurabilityPolicy.VOLATILE)
#: Setpoints: reliable and transient local, so a controller that starts late still gets the last one.
SETPOINT_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=1,
                          reliability=QoSReliabilityPolicy.RELIABLE,
                          durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
#: Metrics: reliable, volatile.
METRICS_QOS = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=10,
                         reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.VOLATILE)
#: /diagnostics as diagnostic_updater publishes it (reliable, volatile, depth 10).
DIAGNOSTICS_QOS = METRICS_QOS


@dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: name, default, description with unit, allowed range.

    Parameters
    ----------
    name : str
        Parameter name (dots group, e.g. ``afsmc.c1``).
    default : bool, int, float, str or list
        Default value; its Python type fixes the parameter type.
    description : str
        What the parameter does.
    unit : str
        Unit in brackets in the descriptor, ``'-'`` for dimensionless, ``''`` for none.
    min, max : float, optional
        Inclusive range, enforced by rclpy (``out of range``) for numbers.
    read_only : bool
        True where a change at run time makes no sense (topic names, rates fixed at start-up).
    choices : tuple of str, optional
        Allowed values of a string parameter (checked by :func:`check_choices`).
    field : str, optional
        Name of the configuration dataclass field this parameter maps to (defaults to the last part
        of ``name``).
    allow_inf : bool
        Accept +-inf (meaning "no limit"); such a parameter has no rclpy range.
    """

    name: str
    default: Any
    description: str
    unit: str = ''
    min: float | None = None
    max: float | None = None
    read_only: bool = False
    choices: tuple[str, ...] | None = None
    field: str | None = None
    allow_inf: bool = False

    @property
    def field_name(self) -> str:
        return self.field or self.name.rsplit('.', 1)[-1]

    def descriptor(self) -> ParameterDescriptor:
        """The ``ParameterDescriptor`` with description, unit and range."""
        text = self.description
        if self.unit:
            text += f' [{self.unit}]'
        if self.choices:
            text += ' One of: ' + ', '.join(self.choices) + '.'
        desc = ParameterDescriptor(description=text, read_only=self.read_only)
        if self.allow_inf:
            desc.additional_constraints = f'range [{self.min}, {self.max}], inf allowed'
        elif self.min is not None or self.max is not None:
            lo = -sys.float_info.max if self.min is None else self.min
            hi = sys.float_info.max if self.max is None else self.max
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                lo_i = -(2 ** 62) if self.min is None else int(self.min)
                hi_i = 2 ** 62 if self.max is None else int(self.max)
                desc.integer_range = [IntegerRange(from_value=lo_i, to_value=hi_i, step=0)]
            elif isinstance(self.default, float):
                desc.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                                to_value=float(hi), step=0.0)]
            desc.additional_constraints = f'range [{self.min}, {self.max}]'
        return desc


def declare(node, specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Declare every spec on ``node``; return ``{name: value}`` (overrides from the command line or
    ``parameter_overrides`` already applied). Raises ValueError naming a bad start-up value."""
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
    """Let ``-p rate:=1000`` (an integer on the command line) set a double parameter, as users
    expect; rclpy itself would refuse the declaration with a type error."""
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


def check_value(spec: ParamSpec, value) -> str | None:
    """Reason why ``value`` is not acceptable for ``spec`` (type, finiteness, range, choices), or None."""
    if isinstance(spec.default, bool):
        if not isinstance(value, bool):
            return f'expected a bool, got {value!r}'
        return None
    if isinstance(spec.default, (int, float)):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f'expected a number, got {value!r}'
        if isinstance(value, float) and math.isnan(value):
            return f'must be a number, got {value!r}'
        if isinstance(value, float) and math.isinf(value) and not spec.allow_inf:
            return f'must be finite, got {value!r}'
        if spec.min is not None and value < spec.min:
            return f'{value} is below the minimum {spec.min}'
        if spec.max is not None and value > spec.max:
            return f'{value} is above the maximum {spec.max}'
        return None
    if isinstance(spec.default, (list, tuple)) and spec.default and \
            all(isinstance(v, str) for v in spec.default):
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            return f'expected a list of strings, got {value!r}'
        return None
    if isinstance(spec.default, (list, tuple)):
        if not isinstance(value, (list, tuple)) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                for v in value):
            return f'expected a list of finite numbers, got {value!r}'
        if spec.min is not None and len(value) < spec.min:
            return f'needs at least {int(spec.min)} values, got {len(value)}'
        return None
    if spec.choices is not None and value not in spec.choices:
        return f'{value!r} is not one of {", ".join(spec.choices)}'
    return None


def changed_values(specs_by_name: Mapping[str, ParamSpec],
                   params: Sequence[Parameter]) -> tuple[dict[str, Any], str | None]:
    """Convert a set-parameters request into ``{name: value}`` and a first refusal reason, if any."""
    out = {}
    for p in params:
        spec = specs_by_name.get(p.name)
        if spec is None:
            continue
        value = p.value
        if isinstance(spec.default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        reason = check_value(spec, value)
        if reason:
            return out, f'{p.name}: {reason}'
        out[p.name] = value
    return out, None


def config_from_values(config_cls, values: Mapping[str, Any], specs: Iterable[ParamSpec],
                       base=None, **extra):
    """Build a frozen dataclass config from parameter values (``field`` of each spec), raising the
    dataclass's ValueError when the combination is invalid."""
    kwargs = {}
    names = {f.name for f in dataclasses.fields(config_cls)}
    for spec in specs:
        if spec.name in values and spec.field_name in names:
            value = values[spec.name]
            if isinstance(value, list):
                value = tuple(value)
            kwargs[spec.field_name] = value
    kwargs.update(extra)
    if base is not None:
        return dataclasses.replace(base, **kwargs)
    return config_cls(**kwargs)


def result(reason: str | None) -> SetParametersResult:
    """``SetParametersResult`` that succeeds when ``reason`` is None and otherwise refuses with it."""
    if reason:
        return SetParametersResult(successful=False, reason=reason)
    return SetParametersResult(successful=True)


def status(name: str, level: int, message: str, hardware_id: str = '',
           values: Mapping[str, Any] | None = None) -> DiagnosticStatus:
    """A ``DiagnosticStatus`` (level: DiagnosticStatus.OK/WARN/ERROR/STALE as bytes or int)."""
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
    """A ``DiagnosticArray`` stamped with ``node``'s clock."""
    arr = DiagnosticArray()
    arr.header.stamp = node.get_clock().now().to_msg()
    arr.status = list(statuses)
    return arr


OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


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


def main_with_executor(prog: str, node_factory, args=None, default: str = 'events') -> int:
    """``main()`` of a node with an ``--executor events|single`` option before ``--ros-args``."""
    import argparse

    from rclpy.utilities import remove_ros_args

    argv = sys.argv if args is None else args
    ap = argparse.ArgumentParser(prog=prog)
    ap.add_argument('--executor', choices=('events', 'single'), default=default,
                    help=f'rclpy executor (default: {default})')
    opts = ap.parse_args(remove_ros_args(argv)[1:])
    return run(node_factory, args=argv, executor_factory=executor_factory(opts.executor))


def run(node_factory: Callable[..., Any], args=None, executor_factory=None, *,
        refused: tuple = (ValueError,), prog: str = 'error', second_signal_interrupts: bool = True) -> int:
    """Jazzy ``main()`` body: init, build the node, spin until SIGINT/SIGTERM, stop in order.

    rclpy's own signal handlers are replaced by ones that only set a flag: rclpy's would shut
    the context down, and raise KeyboardInterrupt, in the middle of whatever callback runs at
    that moment (at 1 kHz, usually one that is publishing), which the EventsExecutor reports as
    a FATAL "Exception in 'timers' callback". Here the running callback finishes, the executor
    (spun in steps of at most 0.1 s) stops, the node's ``close()`` runs (with the context still
    valid unless rclpy was shut down from outside: ``close()`` checks what it needs), then the
    node is destroyed and rclpy shut down. With ``second_signal_interrupts`` a second signal
    while stopping raises KeyboardInterrupt at once; without (the recorder, closing its bag) it
    is ignored. An external ``rclpy.shutdown`` also ends the loop.

    A node that refuses its start-up parameters (one of ``refused``) is reported in one line,
    ``<prog>: <reason>`` on stderr, and the status is 2.
    """
    import signal
    import threading

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()

    def on_signal(signum, frame):
        if stop.is_set() and second_signal_interrupts:
            raise KeyboardInterrupt
        stop.set()
    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    executor = None
    code = 0
    try:
        node = node_factory()
        executor = (executor_factory or SingleThreadedExecutor)()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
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
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    return code
