"""rt_priority of the loop's nodes, started as ``ros2 run`` starts them: granted, and refused.

Each installed executable is started with ``-p rt_priority:=N``. Granted (this machine lets a
child take SCHED_FIFO), every thread of the node's process is under SCHED_FIFO N, read from
outside through ``/proc``, and ``/diagnostics`` says so; virtual_io's module process takes it, its
ROS side stays time-shared. Refused (the program runs without CAP_SYS_NICE, as a user without an
rtprio limit does), the node runs on time-shared, keeps publishing, and its ``/diagnostics`` status
warns with ``rt_priority N refused`` and the reason.
"""
from __future__ import annotations

import os

import pytest
import ros_helpers

pytestmark = pytest.mark.ros

PRIORITY = 11

#: executable -> (package, name of the status that carries 'scheduling', extra arguments)
NODES = {
    'controller': ('flap_force_control', 'controller: force loop', []),
    'plant_sim': ('flap_force_sim', 'plant_sim: timing', ['-p', 'diagnostics_period:=0.2']),
    'virtual_io': ('flap_force_sim', 'virtual_io: module',
                   ['-p', 'port:=0', '-p', 'diagnostics_period:=0.2']),
    # nothing listens on that port: the link is down, the timing status is published regardless
    'daq_bridge': ('flap_force_sim', 'daq_bridge: timing',
                   ['-p', 'port:=1', '-p', 'diagnostics_period:=0.2']),
}


def thread_policies(pid: int) -> list[tuple[int, int]]:
    """``(policy, priority)`` of every thread of process ``pid``, read from outside."""
    out = []
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            out.append((os.sched_getscheduler(int(tid)),
                        os.sched_getparam(int(tid)).sched_priority))
        except ProcessLookupError:
            continue
    return out


def statuses_of(domain_id, proc, name, count, timeout=40.0):
    """Return the first ``count`` statuses called ``name`` (fewer by the deadline)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from flap_force_common import ros as rc

    context = ros_helpers.make_context(domain_id)
    got = []
    try:
        node = Node('rt_probe', context=context)
        node.create_subscription(
            DiagnosticArray, '/diagnostics',
            lambda m: got.extend(s for s in m.status if s.name == name), rc.DIAGNOSTICS_QOS)
        ex = SingleThreadedExecutor(context=context)
        ex.add_node(node)
        ros_helpers.spin_until(ex, lambda: len(got) >= count or proc.poll() is not None,
                               timeout)
        ex.shutdown()
        node.destroy_node()
    finally:
        context.try_shutdown()
    return got


def values(status) -> dict:
    return {kv.key: kv.value for kv in status.values}


@pytest.mark.parametrize('exe', list(NODES))
def test_granted_every_thread_runs_fifo_and_diagnostics_say_so(exe, domain_id):
    """With the right (root here): SCHED_FIFO everywhere; a machine without it: refused, named."""
    granted = ros_helpers.fifo_allowed()
    package, name, extra = NODES[exe]
    proc = ros_helpers.start(package, exe, domain_id,
                             ['--ros-args', *ros_helpers.rt_args(PRIORITY), *extra])
    try:
        got = statuses_of(domain_id, proc, name, 2)
        assert got, ros_helpers.stop(proc)[-3000:]
        v = values(got[-1])
        policies = thread_policies(proc.pid)
        key = 'io_scheduling' if exe == 'daq_bridge' else 'scheduling'
        if not granted:   # what a user without an rtprio limit gets: named, and time-shared
            assert 'refused' in v[key] and f'rt_priority {PRIORITY} refused' in got[-1].message
            assert all(p[0] != os.SCHED_FIFO for p in policies), policies
        elif exe == 'virtual_io':
            # the module's child process takes the priority; the ROS side (parameters,
            # diagnostics) stays time-shared
            assert v['scheduling'].startswith(f'SCHED_FIFO {PRIORITY}'), v
            assert all(p == (os.SCHED_OTHER, 0) for p in policies), policies
        else:
            assert v[key].startswith(f'SCHED_FIFO {PRIORITY}'), v
            assert v['scheduling'].startswith(f'SCHED_FIFO {PRIORITY}'), v
            assert policies and all(p == (os.SCHED_FIFO, PRIORITY) for p in policies), policies
        if granted:
            assert 'refused' not in got[-1].message
    finally:
        out = ros_helpers.stop(proc)
    assert 'Traceback' not in out, out[-3000:]
    if granted and exe != 'virtual_io':
        assert 'real-time scheduling of' in out and f'SCHED_FIFO {PRIORITY}' in out, out[-2000:]


@pytest.mark.parametrize('exe', list(NODES))
def test_refused_the_node_runs_time_shared_and_warns_with_the_reason(exe, domain_id):
    package, name, extra = NODES[exe]
    proc = ros_helpers.start(package, exe, domain_id,
                             ['--ros-args', *ros_helpers.rt_args(PRIORITY), *extra],
                             preexec_fn=ros_helpers.drop_sys_nice)
    try:
        got = statuses_of(domain_id, proc, name, 2)
        assert len(got) >= 2, ros_helpers.stop(proc)[-3000:]   # it runs on and keeps reporting
        st = got[-1]
        v = values(st)
        assert st.level >= b'\x01' and f'rt_priority {PRIORITY} refused' in st.message, (
            st.level, st.message)
        key = 'io_scheduling' if exe == 'daq_bridge' else 'scheduling'
        assert 'refused' in v[key] and 'rtprio' in v[key], v
        assert all(p[0] != os.SCHED_FIFO for p in thread_policies(proc.pid))
    finally:
        out = ros_helpers.stop(proc)
    assert 'Traceback' not in out, out[-3000:]
    assert 'refused, running time-shared' in out, out[-2000:]
