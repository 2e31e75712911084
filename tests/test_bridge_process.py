"""The bridge's Modbus loop in a child process (ROS-free): its own watchdog, its own stop.

A virtual module (the profile's register model behind a Modbus TCP server on loopback, in this
process) stands in for the cell's I/O. The ADAM-6024 profile has no fieldbus watchdog, so a safe
output there is the child's doing alone; the WAGO profile is tried as well.

Must hold: commands handed over through shared memory are written; with no new command the child
writes the safe voltage within ``command_timeout`` (plus a scheduling margin), and says so with
each sample (``timeout``); when its parent is SIGKILLed the child notices within a few status
periods, writes the safe output and exits; :meth:`LoopProcess.stop` writes it once and ends the
reader.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from flap_force_sim import daq
from flap_force_sim import modbus_io as mb
from flap_force_sim.bridge_process import LoopProcess

PROFILES = ['adam_6024', 'wago_750_352']
TIMEOUT = 0.1       # the child's command watchdog [s]
MARGIN = 0.15       # scheduling margin on 2 shared cores [s]


@pytest.fixture(params=PROFILES)
def module(request):
    prof = daq.load_profile(request.param)
    mod = mb.VirtualModule(prof, lambda u: {'force': 42.0, 'pressure': 3e5, 'position': 0.02})
    srv = mb.VirtualServer(mod, port=0, latency=0.0, jitter=0.0)
    srv.start()
    yield request.param, prof, mod, srv
    srv.stop()


def _wait(predicate, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.002)
    return predicate()


def test_commands_are_written_and_the_childs_watchdog_zeroes_the_output(module):
    name, prof, mod, srv = module
    samples, faults = [], []
    lp = LoopProcess(name, '127.0.0.1', srv.port, 0.5, 200.0, TIMEOUT,
                     prof.output.safe_voltage,
                     lambda stamp, d: samples.append((time.monotonic(), stamp, d, lp.written_volts,
                                                      lp.written_state)),
                     lambda n, d: faults.append((n, d)), stale_after=0.0)   # constant inputs
    lp.start()
    try:
        assert _wait(lambda: lp.link.connected and samples, 15), (faults, lp.stats)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            lp.set_command(6.5)
            time.sleep(0.01)
        assert abs(mod.output_volts - 6.5) < 0.01
        recent = samples[-20:]
        assert all(abs(s[3] - 6.5) < 1e-9 and s[4] == 'active' for s in recent), recent[-3:]
        assert abs(recent[-1][2].values['force'] - 42.0) < 0.1
        # the parent falls silent: the child alone puts the output safe
        t_last = time.monotonic()
        assert _wait(lambda: mod.output_volts == prof.output.safe_voltage, 2.0)
        delay = time.monotonic() - t_last
        print(f'{name}: output safe {1000 * delay:.0f} ms after the last command '
              f'(command_timeout {1000 * TIMEOUT:.0f} ms)')
        assert delay < TIMEOUT + MARGIN, delay
        assert _wait(lambda: samples[-1][4] == 'timeout', 1.0)
        # a new command resumes
        lp.set_command(4.0)
        assert _wait(lambda: abs(mod.output_volts - 4.0) < 0.01, 1.0)
        # a commanded safe state is written as the safe voltage and named
        lp.set_command(prof.output.safe_voltage, state='commanded_safe')
        assert _wait(lambda: samples[-1][4] == 'commanded_safe'
                     and mod.output_volts == prof.output.safe_voltage, 1.0)
        assert lp.stats['exchanges'] > 50 and lp.stats['connects'] == 1
        # the hand-over time child -> parent is measured (what daq_bridge's timing status shows)
        d = lp.take_delivery_max()
        assert 0.0 < d < 1.0, d
        assert lp.delivery_max < d or lp.delivery_max == 0.0
    finally:
        lp.stop()
    assert lp.stopped.is_set()
    assert mod.output_volts == prof.output.safe_voltage


def test_refuses_an_unknown_state():
    lp = LoopProcess('adam_6024', '127.0.0.1', 1, 0.1, 100.0, TIMEOUT, 0.0, print, print)
    with pytest.raises(ValueError):
        lp.set_command(1.0, state='open')


def test_the_child_writes_safe_and_exits_when_its_parent_is_killed(module, tmp_path):
    name, prof, mod, srv = module
    # the parent: a process of its own that starts the child and commands 6.5 V, watchdog 30 s,
    # so only the parent's death can zero the output here
    script = tmp_path / 'parent.py'
    script.write_text(textwrap.dedent(f"""
        import sys, time
        from flap_force_sim.bridge_process import LoopProcess
        if __name__ == '__main__':
            lp = LoopProcess({name!r}, '127.0.0.1', {srv.port}, 0.5, 200.0, 30.0,
                             {prof.output.safe_voltage!r}, lambda s, d: None, lambda n, d: None,
                             stale_after=0.0)
            lp.start()
            print(lp.pid, flush=True)
            while True:
                lp.set_command(6.5)
                time.sleep(0.01)
    """))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        child_pid = int(parent.stdout.readline())
        assert _wait(lambda: abs(mod.output_volts - 6.5) < 0.01, 20), mod.output_volts
        t_kill = time.monotonic()
        parent.send_signal(signal.SIGKILL)
        parent.wait(5)
        assert _wait(lambda: mod.output_volts == prof.output.safe_voltage, 3.0)
        delay = time.monotonic() - t_kill
        print(f'{name}: output safe {1000 * delay:.0f} ms after the parent was SIGKILLed')
        assert delay < 0.5, delay

        def child_gone():
            try:
                os.kill(child_pid, 0)
            except ProcessLookupError:
                return True
            with open(f'/proc/{child_pid}/stat') as fh:      # a zombie until init reaps it
                return fh.read().rsplit(')', 1)[1].split()[0] == 'Z'
        assert _wait(child_gone, 5.0)
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait(5)
