"""Stopping the whole cell by signals to its process group: every node exits 0.

The signals come as a supervisor, systemd, CI or ``ros2 launch`` plus a terminal's Ctrl-C send
them; every node exits 0 whatever number of signals arrives.

The five nodes run as installed executables in ONE new process group, stdin from /dev/null (no
terminal), on a private domain. Cases: (a) SIGINT to the group twice 50 ms apart (``ros2 launch``
signals each node and the terminal signals the group), (b) SIGTERM, (c) SIGINT then SIGTERM. Each:
exit status 0 everywhere, no traceback / FATAL / ``terminate called`` in any output, a readable bag,
and the controller's last valve_command has ``safe_state`` true (its ``close()``).
"""
from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest
import ros_helpers

pytestmark = pytest.mark.ros

NODES = [('flap_force_sim', 'plant_sim'), ('flap_force_control', 'controller'),
         ('flap_force_control', 'setpoint_generator'), ('flap_force_control', 'metrics'),
         ('flap_force_control', 'recorder')]
BAD = ('Traceback', 'FATAL', 'terminate called')

CASES = {
    'sigint_twice_50ms': [(signal.SIGINT, 0.05), (signal.SIGINT, 0.0)],
    'sigterm': [(signal.SIGTERM, 0.0)],
    'sigint_then_sigterm': [(signal.SIGINT, 0.05), (signal.SIGTERM, 0.0)],
}


@pytest.fixture
def watcher(ros_context):
    """Yield a test node (outside the group, never signalled) that keeps every valve_command."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy

    from flap_force_msgs.msg import ValveCommand

    node = Node('signals_watcher', context=ros_context)
    seen = []
    recorded = [0]   # the recorder's own 'received /valve_command' count, from its /diagnostics
    reporting = set()   # the nodes that have published /diagnostics: they are up and spinning

    def on_diag(arr):
        for st in arr.status:
            reporting.add(st.name.split(':')[0])
            if st.name.endswith(': recorder'):
                vals = {kv.key: kv.value for kv in st.values}
                recorded[0] = max(recorded[0], int(vals.get('received /valve_command', 0)))

    node.create_subscription(ValveCommand, 'valve_command', seen.append,
                             QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=100,
                                        reliability=QoSReliabilityPolicy.BEST_EFFORT))
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    yield ex, seen, recorded, reporting
    ex.shutdown()
    node.destroy_node()


def _start_group(tmp_path, domain_id):
    env = ros_helpers.ros_env(domain_id)
    procs = []
    pgid = 0
    for pkg, name in NODES:
        args = ['--ros-args', '-p', f'output:={tmp_path / "bag"}'] if name == 'recorder' else []
        log = open(tmp_path / f'{name}.log', 'w')
        p = subprocess.Popen([str(ros_helpers.executable(pkg, name)), *args], cwd=tmp_path, env=env,
                             stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                             process_group=pgid)
        log.close()
        pgid = pgid or p.pid  # the first one leads the new group; the others join it
        procs.append((name, p))
    return pgid, procs


@pytest.mark.parametrize('case', list(CASES))
def test_group_signals_stop_every_node_cleanly(case, tmp_path, domain_id, watcher):
    ex, seen, recorded, reporting = watcher
    pgid, procs = _start_group(tmp_path, domain_id)
    try:
        # The loop runs: the controller is past its wait (force and setpoint arrived) and commands.
        assert ros_helpers.spin_until(ex, lambda: any(not c.safe_state for c in seen), 30), \
            'the loop never closed: ' + ' | '.join(
                (tmp_path / f'{n}.log').read_text()[-800:] for n, _ in procs)
        assert all(p.poll() is None for _, p in procs), [(n, p.returncode) for n, p in procs]
        # the recorder has matched the controller's publisher and records its commands (its
        # diagnostics say so; a loaded machine can take a second or more to match one publisher
        # after it logged 'recording', while other topics already arrive)
        assert ros_helpers.spin_until(ex, lambda: recorded[0] >= 150, 20), recorded
        # every node is up: each has published its diagnostics (so a node that never came up
        # is named here, not later as a stop that failed)
        names = {n for n, _ in procs}
        assert ros_helpers.spin_until(ex, lambda: names <= reporting, 20), \
            f'never reported on /diagnostics: {sorted(names - reporting)}'
        t0 = time.monotonic()
        for sig, pause in CASES[case]:
            os.killpg(pgid, sig)
            if pause:
                time.sleep(pause)
        ended = {}   # when each process was seen gone [s after the first signal], for the report

        def all_ended():
            for n, p in procs:
                if n not in ended and p.poll() is not None:
                    ended[n] = round(time.monotonic() - t0, 2)
            return len(ended) == len(procs)

        # keep listening for the controller's last command while the group stops
        ros_helpers.spin_until(ex, all_ended, 20)
        ros_helpers.spin_until(ex, lambda: False, 0.2)
    finally:
        for _, p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)
    logs = {n: (tmp_path / f'{n}.log').read_text() for n, _ in procs}
    codes = {n: p.returncode for n, p in procs}
    assert codes == {n: 0 for n, _ in procs}, (codes, ended, {n: t[-1500:] for n, t in logs.items()
                                                              if codes[n] != 0})
    for name, text in logs.items():
        for bad in BAD:
            assert bad not in text, (name, bad, text[-2000:])
    assert seen and seen[-1].safe_state, (seen[-1] if seen else None)
    assert seen[-1].fault == 'controller_stopped'

    from flap_force_control.bagio import open_reader
    reader = open_reader(tmp_path / 'bag')
    try:
        topic = next(t for t in reader.topics if t.endswith('/valve_command'))
        conns = [c for c in reader.connections if c.topic == topic]
        assert sum(1 for _ in reader.messages(connections=conns)) > 100
    finally:
        reader.close()
