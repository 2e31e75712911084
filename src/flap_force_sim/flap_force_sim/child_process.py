"""What the parent side of a spawned I/O child does the same way for every child (ROS-free).

:class:`flap_force_sim.bridge_process.LoopProcess` (the bridge's Modbus loop) and
:class:`flap_force_sim.virtual_cell.CellProcess` (the virtual module) both run their loop in a
``multiprocessing`` child that sends tuples ``(kind, ...)`` back through a queue and ends with
``('stopped',)``; the parent reads them in a thread and stops the child through an event.
"""
from __future__ import annotations

import queue
from typing import Callable

__all__ = ['read_until_stopped', 'stop_child']


def read_until_stopped(out, proc, handle: Callable[[tuple], None], poll: float = 0.2) -> None:
    """Hand every message of ``out`` to ``handle`` until ``('stopped',)`` or the child is gone.

    Parameters
    ----------
    out : multiprocessing.Queue
        The child's messages.
    proc : multiprocessing.Process
        The child (checked every ``poll`` [s] while the queue is empty).
    handle : callable
        Called with each message other than ``('stopped',)``.
    """
    while True:
        try:
            msg = out.get(timeout=poll)
        except queue.Empty:
            if not proc.is_alive():
                return
            continue
        except (EOFError, OSError):
            return
        if msg[0] == 'stopped':
            return
        handle(msg)


def stop_child(proc, stop, reader, timeout: float) -> None:
    """Ask the child to stop (``stop.set()``), wait ``timeout`` [s], kill it if it is still alive.

    Then join the ``reader`` thread (None: not started).
    """
    stop.set()
    if proc.pid is not None:
        proc.join(timeout)
        if proc.is_alive():
            proc.kill()
            proc.join(1.0)
    if reader is not None:
        reader.join(timeout)
