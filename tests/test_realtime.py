"""Real-time scheduling of a node's process (flap_force_common.realtime), ROS-free.

The policy is only ever changed in child processes here: a pytest process under SCHED_FIFO would
run every later test at real-time priority.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest
from ros_helpers import drop_sys_nice, fifo_allowed

from flap_force_common import realtime
from flap_force_common.realtime import PRIORITY_MAX, Scheduling, check_priority, set_realtime

CHILD = textwrap.dedent("""
    import json, os, sys, threading
    from flap_force_common.realtime import current, set_realtime
    stop = threading.Event()
    before = threading.Thread(target=stop.wait)
    before.start()
    sched = set_realtime(int(sys.argv[1]))
    after = threading.Thread(target=stop.wait)   # created by an RT thread: inherits the policy
    after.start()
    tids = sorted(int(t) for t in os.listdir('/proc/self/task'))
    out = {'str': str(sched), 'refused': sched.refused, 'reason': sched.reason,
           'threads': sched.threads, 'policies': [current(t) for t in tids]}
    stop.set()
    print(json.dumps(out))
""")


def run_child(priority: int, **kwargs) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    proc = subprocess.run([sys.executable, '-c', CHILD, str(priority)], capture_output=True,
                          text=True, env=env, timeout=60, **kwargs)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.parametrize('priority', [0, 1, 50, PRIORITY_MAX])
def test_usable_priorities_pass_the_check(priority):
    assert check_priority(priority) is None


@pytest.mark.parametrize('priority, words', [
    (-1, 'within [0, 98]'), (99, 'within [0, 98]'), (1.5, 'integer'), (True, 'integer'),
    ('50', 'integer'), (None, 'integer')])
def test_bad_priorities_are_refused_with_a_reason(priority, words):
    reason = check_priority(priority)
    assert reason is not None and 'rt_priority' in reason and words in reason
    with pytest.raises(ValueError, match='rt_priority'):
        set_realtime(priority)


def test_priority_zero_changes_nothing():
    before = realtime.current()
    s = set_realtime(0)
    assert not s.refused and s.threads == 0 and (s.policy, s.priority) == before
    assert realtime.current() == before


def test_every_thread_takes_the_policy_and_new_threads_inherit_it():
    """Granted: every thread, and later ones inherit it. Refused here: nothing changes."""
    out = run_child(7)
    if not fifo_allowed():   # the machine's answer, as a user without an rtprio limit gets it
        assert out['refused'] and out['threads'] == 0 and 'rtprio' in out['reason'], out
        assert all(p[0] != 'SCHED_FIFO' for p in out['policies']), out['policies']
        return
    assert not out['refused'] and out['str'].startswith('SCHED_FIFO 7 (')
    assert out['threads'] >= 2              # the main thread and the one started before
    # the threads present before the call, and the one created after it by an RT thread
    assert len(out['policies']) >= 3
    assert all(p == ['SCHED_FIFO', 7] for p in out['policies']), out['policies']


def test_without_the_right_nothing_changes_and_the_reason_says_how_to_grant_it():
    out = run_child(20, preexec_fn=drop_sys_nice)
    assert out['refused'] and out['threads'] == 0
    assert 'rtprio' in out['reason'] and 'CAP_SYS_NICE' in out['reason']
    assert 'rt_priority 20 refused' in out['str']
    assert all(p[0] != 'SCHED_FIFO' for p in out['policies']), out['policies']


def test_a_refusal_midway_undoes_the_threads_already_set(monkeypatch):
    calls = []

    def fake(tid, policy, param):
        calls.append((tid, policy, param.sched_priority))
        if policy == os.SCHED_FIFO and len(calls) == 2:
            raise PermissionError(1, 'Operation not permitted')

    monkeypatch.setattr(realtime, '_threads', lambda: [101, 102, 103])
    monkeypatch.setattr(os, 'sched_setscheduler', fake)
    s = set_realtime(30)
    assert s.refused and 'Operation not permitted' in s.reason and s.threads == 0
    assert calls == [(101, os.SCHED_FIFO, 30), (102, os.SCHED_FIFO, 30),
                     (101, os.SCHED_OTHER, 0)]


def test_a_thread_that_ended_meanwhile_is_skipped(monkeypatch):
    done = []

    def fake(tid, policy, param):
        if tid == 102:
            raise ProcessLookupError(3, 'No such process')
        done.append(tid)

    monkeypatch.setattr(realtime, '_threads', lambda: [101, 102, 103])
    monkeypatch.setattr(os, 'sched_setscheduler', fake)
    monkeypatch.setattr(realtime, 'current', lambda tid=0: ('SCHED_FIFO', 30))
    s = set_realtime(30)
    assert not s.refused and s.threads == 2 and done == [101, 103]
    assert str(s) == 'SCHED_FIFO 30 (2 threads)'


@pytest.mark.parametrize('sched, text', [
    (Scheduling(0, 'SCHED_OTHER', 0), 'SCHED_OTHER'),
    (Scheduling(50, 'SCHED_FIFO', 50, threads=1), 'SCHED_FIFO 50 (1 thread)'),
    (Scheduling(50, 'SCHED_OTHER', 0, reason='no right'),
     'SCHED_OTHER (rt_priority 50 refused: no right)'),
])
def test_scheduling_reads_as_what_the_process_got(sched, text):
    assert str(sched) == text


def test_the_parameter_is_read_only_and_bounded():
    spec = realtime.rt_priority_spec('the test')
    assert spec.name == 'rt_priority' and spec.default == 0 and spec.read_only
    assert (spec.min, spec.max) == (0, PRIORITY_MAX) and 'the test' in spec.description
