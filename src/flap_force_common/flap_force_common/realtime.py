"""Real-time scheduling of a node's process: ``SCHED_FIFO`` at a stated priority (ROS-free, Linux).

Why: the force loop is a chain of processes (controller, ``daq_bridge`` and its I/O child, the
module), each woken by the one before. Under the default time-sharing policy (``SCHED_OTHER``)
every wake-up may wait behind whatever else runs on the core, and the waits add up along the
chain. Measured on the 2-core development machine with two CPU-bound processes beside the suite
(BENCHMARKS.md, "Real-time priority"): the loop through ``daq_bridge`` and ``virtual_io`` along the
sample path oscillated, 3.4-8.8 N mean |e| (about 0.5 N quiet); with its processes at
``SCHED_FIFO`` 50 it tracked within 0.16-0.86 N under the same load.

``SCHED_FIFO`` threads run before every time-shared thread and are not time-sliced among
themselves: they must block (as the nodes do, between messages) or they hold a core. The kernel's
real-time throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % by default) still leaves the
rest of the machine a share, and stops every real-time thread once their share is spent: give
the priority to the loop's nodes only (with the support nodes at ``SCHED_FIFO`` too, the 2-core
machine hit the limit and the loop went safe 22 times per run). The policy needs the right to
it: ``CAP_SYS_NICE`` (root), or an ``rtprio`` limit for the user
(``/etc/security/limits.conf``: ``@realtime - rtprio 98``, then log in again). Without that right
:func:`set_realtime` changes nothing and says why; the node runs on under ``SCHED_OTHER`` and
reports it.

On Linux :func:`os.sched_setscheduler` acts on one thread. :func:`set_realtime` sets every thread
the process has now (``/proc/self/task``: the DDS middleware's threads included); threads created
later inherit the policy of the thread that creates them.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

from .params import ParamSpec

__all__ = ['PRIORITY_MAX', 'Scheduling', 'check_priority', 'current', 'rt_priority_spec',
           'set_realtime']

#: Highest priority the nodes take (99 is left to the kernel's own watchdog threads).
PRIORITY_MAX = 98


def rt_priority_spec(what: str = "this node's process (every thread)") -> ParamSpec:
    """Return the ``rt_priority`` parameter of a node whose scheduling is ``what``."""
    return ParamSpec(
        'rt_priority', 0,
        f'SCHED_FIFO real-time priority of {what}, set at start-up; 0: the default '
        'time-sharing policy. Needs CAP_SYS_NICE or an rtprio limit (limits.conf); refused, the '
        'node runs on time-shared and says so on /diagnostics. On the cell computer give the '
        'loop (controller, daq_bridge) one priority, e.g. 50.', '-', 0, PRIORITY_MAX,
        read_only=True)


def check_priority(priority) -> str | None:
    """Return None for a usable priority (an integer in [0, :data:`PRIORITY_MAX`]), else why not."""
    if isinstance(priority, bool) or not isinstance(priority, int):
        return f'rt_priority must be an integer, got {priority!r}'
    if not 0 <= priority <= PRIORITY_MAX:
        return f'rt_priority must be within [0, {PRIORITY_MAX}], got {priority}'
    return None


@dataclass(frozen=True)
class Scheduling:
    """What :func:`set_realtime` did.

    Attributes
    ----------
    requested : int
        The priority asked for (0: none).
    policy : str
        The policy of the process's threads afterwards (``'SCHED_FIFO'``, ``'SCHED_OTHER'``, ...).
    priority : int
        Their static priority afterwards (0 under time-sharing).
    threads : int
        Threads set (0 when nothing was asked or it was refused).
    reason : str
        Why the request was refused; ``''`` when it was met or nothing was asked.
    """

    requested: int
    policy: str
    priority: int
    threads: int = 0
    reason: str = ''

    @property
    def refused(self) -> bool:
        """True when a priority was asked for and not given."""
        return bool(self.reason)

    def __str__(self) -> str:
        if self.refused:
            return f'{self.policy} (rt_priority {self.requested} refused: {self.reason})'
        if self.policy == 'SCHED_FIFO':
            n = self.threads
            return f'SCHED_FIFO {self.priority}' + (f' ({n} thread{"s" * (n != 1)})' if n else '')
        return self.policy


_POLICIES = {getattr(os, n): n for n in ('SCHED_OTHER', 'SCHED_FIFO', 'SCHED_RR', 'SCHED_BATCH',
                                          'SCHED_IDLE') if hasattr(os, n)}


def current(tid: int = 0) -> tuple[str, int]:
    """Return ``(policy name, priority)`` of thread ``tid`` (0: the calling thread)."""
    if not hasattr(os, 'sched_getscheduler'):
        return 'unknown', 0
    policy = os.sched_getscheduler(tid)
    return _POLICIES.get(policy, str(policy)), int(os.sched_getparam(tid).sched_priority)


def _threads() -> list[int]:
    try:
        return sorted(int(t) for t in os.listdir('/proc/self/task'))
    except OSError:
        return [0]


def set_realtime(priority: int) -> Scheduling:
    """Put every thread of this process under ``SCHED_FIFO`` at ``priority``.

    Parameters
    ----------
    priority : int
        1 to :data:`PRIORITY_MAX`; 0 changes nothing.

    Returns
    -------
    Scheduling
        The policy afterwards; ``reason`` says why a request was refused (no right to the policy,
        or no such policy on this platform). Refused, no thread is changed.

    Raises
    ------
    ValueError
        ``priority`` is not an integer in [0, :data:`PRIORITY_MAX`].
    """
    reason = check_priority(priority)
    if reason:
        raise ValueError(reason)
    if priority == 0:
        return Scheduling(0, *current())
    if not (hasattr(os, 'sched_setscheduler') and hasattr(os, 'SCHED_FIFO')):
        return Scheduling(priority, *current(),
                          reason='SCHED_FIFO is not available on this platform')
    param = os.sched_param(priority)
    done = []
    for tid in _threads():
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
        except ProcessLookupError:   # the thread ended meanwhile
            continue
        except PermissionError as exc:
            # same credentials for every thread: the first refusal is everyone's; undo the rest
            for t in done:
                try:
                    os.sched_setscheduler(t, os.SCHED_OTHER, os.sched_param(0))
                except OSError:
                    pass
            return Scheduling(priority, *current(), reason=(
                f'{exc.strerror or exc}: SCHED_FIFO needs CAP_SYS_NICE or an rtprio limit of '
                f'at least {priority} for this user (/etc/security/limits.conf: '
                f'"<user> - rtprio {priority}", then log in again); or set rt_priority 0'))
        done.append(tid)
    return Scheduling(priority, *current(), threads=len(done))
