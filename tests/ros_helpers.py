"""Shared helpers for launch-free ROS 2 tests: isolated domains, private contexts, spinning.

Every ROS test and every process it starts uses ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a
domain id of its own, so concurrent tests (or other users of this machine) cannot hear each other.
"""
from __future__ import annotations

import ctypes
import functools
import itertools
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WS = ROOT / 'ros2_ws'
INSTALL = WS / 'install'

_counter = itertools.count()


def unique_domain_id() -> int:
    """Return a domain id in [1, 100], different between tests of one run and parallel runs."""
    return 1 + (os.getpid() * 13 + next(_counter) * 7) % 100


def ros_env(domain_id: int, **extra: str) -> dict:
    """Environment for a subprocess on ``domain_id``, loopback discovery only, unbuffered output."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    env.update(extra)
    return env


def executable(package: str, name: str) -> Path:
    """Path of an installed console script, where ``ros2 run <package> <name>`` finds it."""
    path = INSTALL / package / 'lib' / package / name
    if not path.exists():
        raise FileNotFoundError(f'{path} is not installed: run ros2_ws/bootstrap')
    return path


def start(package: str, name: str, domain_id: int, args=(), **popen) -> subprocess.Popen:
    """Start an installed executable on ``domain_id`` (output to pipes unless overridden)."""
    popen.setdefault('stdout', subprocess.PIPE)
    popen.setdefault('stderr', subprocess.STDOUT)
    popen.setdefault('text', True)
    env = popen.pop('env', None) or ros_env(domain_id)
    return subprocess.Popen([str(executable(package, name)), *args], env=env, **popen)


def run(package: str, name: str, domain_id: int, args=(), timeout: float = 240.0):
    """Run an installed executable to its end on ``domain_id``; its CompletedProcess (text)."""
    return subprocess.run([str(executable(package, name)), *map(str, args)],
                          env=ros_env(domain_id), capture_output=True, text=True,
                          timeout=timeout)


#: ``rcl_interfaces/ParameterType`` constant and ``ParameterValue`` field of each value kind.
PARAMETER_KINDS = {
    'bool': ('PARAMETER_BOOL', 'bool_value'),
    'int': ('PARAMETER_INTEGER', 'integer_value'),
    'double': ('PARAMETER_DOUBLE', 'double_value'),
    'str': ('PARAMETER_STRING', 'string_value'),
    'bool[]': ('PARAMETER_BOOL_ARRAY', 'bool_array_value'),
    'int[]': ('PARAMETER_INTEGER_ARRAY', 'integer_array_value'),
    'double[]': ('PARAMETER_DOUBLE_ARRAY', 'double_array_value'),
    'str[]': ('PARAMETER_STRING_ARRAY', 'string_array_value'),
}


def parameter_value(v, kind: str | None = None):
    """Build the ``rcl_interfaces/ParameterValue`` ``ros2 param set`` builds for ``v``.

    ``kind`` (a key of :data:`PARAMETER_KINDS`) forces the type, e.g. a string for a number
    parameter; None takes it from ``v`` (bool, int, float, str, or a list of floats).
    """
    from rcl_interfaces.msg import ParameterType, ParameterValue
    if kind is None:
        if isinstance(v, list) and all(isinstance(x, float) for x in v):
            kind = 'double[]'
        else:   # bool before int: a bool is an int
            kind = next((k for t, k in ((bool, 'bool'), (int, 'int'), (float, 'double'),
                                        (str, 'str')) if isinstance(v, t)), None)
        if kind is None:
            raise TypeError(v)
    const, field = PARAMETER_KINDS[kind]
    return ParameterValue(type=getattr(ParameterType, const), **{field: v})


def stop(proc: subprocess.Popen, sig: int = 2, timeout: float = 10.0) -> str:
    """Send ``sig`` (SIGINT by default), wait, kill if needed; return what the process printed."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
    out = proc.stdout.read() if proc.stdout else ''
    return out or ''


PR_CAPBSET_DROP, CAP_SYS_NICE = 24, 23


def drop_sys_nice():
    """Drop CAP_SYS_NICE from the bounding set (a ``preexec_fn``).

    The program exec'd then has no CAP_SYS_NICE (root's capabilities are the bounding set), so
    SCHED_FIFO is refused to it as to a user without an rtprio limit.
    """
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_CAPBSET_DROP, CAP_SYS_NICE, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), 'prctl(PR_CAPBSET_DROP, CAP_SYS_NICE)')


@functools.cache
def fifo_allowed() -> bool:
    """Tell whether a child process of this one may take SCHED_FIFO (root, or an rtprio limit).

    Asked once per test run (a child process tries it), as the answer does not change.
    """
    if not hasattr(os, 'sched_setscheduler'):
        return False
    code = ('import os\ntry:\n    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))\n'
            'except PermissionError:\n    raise SystemExit(1)\n')
    return subprocess.run([sys.executable, '-c', code]).returncode == 0


#: SCHED_FIFO priority of the loop's processes in the tests that measure the loop through the I/O
#: chain, the one the README gives the cell computer ("Real-time priority for the loop").
LOOP_RT_PRIORITY = 50


def loop_rt_priority() -> int:
    """Return the priority the I/O chain's quality tests give the loop: 50, 0 where refused.

    Through daq_bridge and virtual_io the module's physics runs on the wall clock, so every
    scheduling wait is loop delay: time-shared on this 2-core machine with one CPU-bound process
    beside it the chain rang at 3-4 N mean |e| (max about 20 N) at 40 N, against 0.13-0.15 N at
    SCHED_FIFO 50 with one or two (2026-12-22). Run as the cell runs it, the measurement is the
    loop's, not the machine's load; where the priority is refused the tests run time-shared.
    """
    return LOOP_RT_PRIORITY if fifo_allowed() else 0


def rt_args(priority: int) -> list:
    """``-p rt_priority:=N`` for a node's ``--ros-args`` (nothing for 0, the default)."""
    return ['-p', f'rt_priority:={priority}'] if priority else []


def make_context(domain_id: int):
    """Return a private, initialised rclpy context on ``domain_id``.

    Shut it down with ``try_shutdown``.
    """
    import rclpy
    from rclpy.context import Context

    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    return context


def spin_until(executor, predicate, timeout: float, step: float = 0.01) -> bool:
    """Spin ``executor`` until ``predicate()`` is true or ``timeout`` seconds pass.

    Return the predicate's final value.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=step)
    return bool(predicate())


def flat_setpoint(node, force: float, rate: float = 0.0, accel: float = 0.0):
    """Return a ``ForceSetpoint`` stamped now on ``node``'s clock, flat surface (radius inf).

    ``force`` [N], ``rate`` [N/s], ``accel`` [N/s^2].
    """
    from flap_force_msgs.msg import ForceSetpoint

    m = ForceSetpoint()
    m.header.stamp = node.get_clock().now().to_msg()
    m.force = float(force)
    m.force_rate = float(rate)
    m.force_accel = float(accel)
    m.curvature_radius = float('inf')
    return m
