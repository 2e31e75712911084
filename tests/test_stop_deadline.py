"""The stop deadline of every console script: a stop that hangs still ends the process.

``flap_force_common.ros.run`` gives a stop ``stop_timeout`` seconds after the first signal; a
Python watchdog thread then ends the process (status 1, a line on stderr). That thread cannot run
while another thread holds the GIL inside C (a Fast DDS publish blocked on a dead peer's
shared-memory lock: RELIABILITY.md "The SIGKILL stall") nor after the stop, while the interpreter
finalises; for those the first signal arms ``alarm()``, and the kernel ends the process by SIGALRM
``HARD_STOP_MARGIN`` s after the deadline (status -14), and halfway between the two the stacks of
every thread are dumped to stderr (faulthandler), so that the log says where the stop hung. A node
process here stops with a ``close()`` that hangs in each way (with ``stop_timeout`` 1 s), started as
a subprocess like the nodes.
"""
from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time

import pytest
import ros_helpers

pytestmark = pytest.mark.ros

SCRIPT = textwrap.dedent("""
    import atexit, ctypes, sys, time
    import rclpy
    from rclpy.node import Node
    from flap_force_common import ros as rc

    MODE = sys.argv[1]

    class Hang(Node):
        def __init__(self):
            super().__init__('stop_deadline_node')
            self.create_timer(0.05, lambda: None)
            print('ready', flush=True)

        def close(self):
            if MODE == 'python':
                time.sleep(60)
            elif MODE == 'gil':
                ctypes.PyDLL(None).sleep(60)        # libc sleep(), the GIL held throughout
            elif MODE == 'finalise':
                atexit.register(time.sleep, 60)     # after the stop, in the finalisation

    sys.exit(rc.main_with_executor('stop_deadline_node', Hang, args=['stop_deadline_node'],
                                   default=None, stop_timeout=1.0))
""")


@pytest.mark.parametrize('mode, code, lo, hi', [
    ('clean', 0, 0.0, 4.0),
    ('python', 1, 0.8, 4.0),                      # the watchdog thread at stop_timeout
    ('gil', -signal.SIGALRM, 5.5, 12.0),          # the alarm at stop_timeout + 5 s
    ('finalise', -signal.SIGALRM, 5.5, 12.0),
])
def test_a_hanging_stop_still_ends_the_process(mode, code, lo, hi, tmp_path, domain_id):
    p = subprocess.Popen([sys.executable, '-c', SCRIPT, mode], cwd=tmp_path,
                         env=ros_helpers.ros_env(domain_id), stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    try:
        assert p.stdout.readline().strip() == 'ready', p.stderr.read()
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        p.wait(timeout=30)
        took = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    err = p.stderr.read()
    assert p.returncode == code, (p.returncode, err[-2000:])
    assert lo <= took <= hi, (took, err[-2000:])
    if mode == 'python':
        assert 'stop not finished 1 s after the first signal' in err, err
    if code == -signal.SIGALRM:  # ended by the alarm: the stacks were dumped 2.5 s before it
        assert 'Timeout (0:00:03.5' in err and 'most recent call first' in err, err
        if mode == 'gil':  # the frame the stop hung in is named
            assert 'in close' in err, err
    else:
        assert 'Timeout (' not in err, err
    assert 'Traceback' not in err, err
