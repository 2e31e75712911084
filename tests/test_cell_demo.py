"""The main job end to end (shortened with a feed override): five processes, a bag, a report."""
from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest
import ros_helpers

pytestmark = pytest.mark.ros


def test_cell_demo_runs_the_path_and_reports(tmp_path, domain_id):
    out = tmp_path / 'demo'
    proc = ros_helpers.run('flap_force_control', 'cell_demo', domain_id,
                           ['--out', out, '--feed-override', '4', '--domain-id', domain_id,
                            '--timeout', '90'], timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['completed'] is True
    assert summary['samples'] > 1000
    # Stated bound for a 4x feed on a shared 2-core machine: 0.70 N (2026-12-21, plant_sim's
    # contact over its Hertz patch along the path, no contact loss; the 1x demo gives about
    # 0.3 N); a process stalled by other load for a second costs a few N; a broken loop gives
    # tens of N. With the point contact (--contact-patch point) the wheel bounces off the leading
    # edge once at 4x (re-approached softly): 0.94-0.99 N in 3 runs, and 3.9-5.1 N (max 97 N)
    # when the ramp after the bounce joined the setpoint at ramp_rate alone.
    assert summary['mean_abs_error'] < 5.0, summary
    assert summary['contact_patch'] == 'hertz', summary
    assert isinstance(summary['contact_losses'], int), summary   # read from /diagnostics
    # apart from the tracking error: the process error against the unshaped process target over
    # the path proper (the setpoint lags the leading edge's jumps: several N RMS, more than the
    # tracking error over the same samples), and the path's feasibility as the generator said it
    pe, te = summary['process_error'], summary['tracking_error_on_path']
    assert set(pe) == {'rms', 'max', 'mean_abs', 'samples'} and pe['samples'] > 1000, summary
    # the tracking errors hold the setpoints as the controller does (its setpoint_hold_max)
    assert summary['setpoint_hold_max'] == 0.02, summary
    assert pe['samples'] == te['samples'] and pe['rms'] > te['rms'], summary
    # the controller's own error over the same span, from its controller_state
    own = summary['controller_error_on_path']
    assert own['samples'] > 1000 and own['mean_abs'] < 5.0, summary
    assert summary['shaping'] == 'preview' and summary['path_feasible'] is False, summary
    assert 0.0 < summary['feed_override_needed'] < 4.0, summary
    assert summary['generator_feed_override_needed'] == pytest.approx(
        summary['feed_override_needed'], rel=1e-4), summary
    assert 'process error' in proc.stdout
    for name in ('reference_force.png', 'error.png', 'valve_command.png', 'report.html'):
        assert (out / name).stat().st_size > 1000, name
    assert (out / 'bag' / 'metadata.yaml').is_file()
    assert 'mean |e|' in proc.stdout and 'safe-state events' in proc.stdout
    for log in out.glob('*.log'):
        text = log.read_text()
        assert 'Traceback' not in text and '[FATAL]' not in text, (log.name, text[-2000:])


def test_cell_demo_through_daq_bridge_and_virtual_io(tmp_path, domain_id):
    """The hardware-in-the-loop chain along the sample path: controller, daq_bridge, virtual_io.

    At the cell's real-time priority (``--rt-priority 50``) where this machine grants it,
    time-shared where not (``ros_helpers.loop_rt_priority``). The module's physics runs on the
    wall clock
    whatever the cell computer does, so every scheduling wait along the chain (controller, the
    bridge's two processes, the module) is loop delay, and other load on the machine shows:
    along the path, quiet, 0.5-0.75 N mean |e|; with one or two CPU-bound processes beside the
    suite on this 2-core machine the chain oscillated, 3.4-8.8 N (a CI run gave 2.4 N, and failed
    the former 2 N bound); at rt_priority 50 0.16-0.86 N under that load (2026-12-22,
    BENCHMARKS.md "Real-time priority"; test_realtime_nodes.py tests the priority itself).

    Stated bounds: 5 N on the controller's own error along the path (its controller_state:
    reference and measurement of one step each, which gaps in the record cannot bias) and on the
    record's mean |e|. They catch a broken chain (tens of N) and AFSMC's adaptation drift coming
    back (7.5 N seen before the sigma-modification). Runs with I/O stalls (each named by the
    bridge) get the looser 15 N.
    """
    out = tmp_path / 'demo_io'
    prio = ros_helpers.loop_rt_priority()
    proc = ros_helpers.run('flap_force_control', 'cell_demo', domain_id,
                           ['--io', 'virtual', '--out', out, '--domain-id', domain_id,
                            '--timeout', '120', '--rt-priority', prio], timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['completed'] is True
    assert summary['samples'] > 1000
    assert summary['contact_patch'] == 'hertz', summary     # virtual_io follows the path
    assert summary['rt_priority'] == prio, summary
    want = f'SCHED_FIFO {prio}' if prio else 'SCHED_OTHER'
    assert summary['scheduling'] and all(
        v.startswith(want) for v in summary['scheduling'].values()), summary
    bridge_log = (out / 'daq_bridge.log').read_text()
    stalls = bridge_log.count('timeout: no response within')
    own = summary['controller_error_on_path']
    assert own['samples'] > 1000, summary
    print(f"through the I/O chain at rt_priority {prio}: the controller's own mean |e| "
          f'{own["mean_abs"]:.2f} N, the record\'s {summary["mean_abs_error"]:.2f} N')
    if summary['safe_state_events'] == 0:
        assert own['mean_abs'] < 5.0, summary
        assert summary['mean_abs_error'] < 5.0, summary
    else:
        # A starved machine (load 9 on 2 cores seen) stalls virtual_io beyond io_timeout: the
        # bridge names each stall, the controller goes safe and resumes. Then the tracking is
        # not the chain's; the run must still complete, every safe stretch must have a named
        # I/O stall behind it, and the loop must come back each time.
        assert stalls >= 1, (summary, bridge_log[-2000:])
        assert summary['mean_abs_error'] < 15.0, summary
        print(f'{summary["safe_state_events"]} safe-state events from {stalls} named I/O '
              f'stalls; mean |e| {summary["mean_abs_error"]:.2f} N')
    for log in out.glob('*.log'):
        text = log.read_text()
        assert 'Traceback' not in text and '[FATAL]' not in text, (log.name, text[-2000:])


def test_sigterm_stops_the_nodes_and_leaves_a_report(tmp_path, domain_id):
    """SIGTERM to the main job (a supervisor, systemd, a CI timeout): it stops as Ctrl-C does.

    Before, SIGTERM's default action ended cell_demo at once and left its five nodes running.
    """
    out = tmp_path / 'demo'
    proc = ros_helpers.start('flap_force_control', 'cell_demo', domain_id,
                             ['--out', str(out), '--domain-id', str(domain_id), '--timeout', '90'])
    children = Path(f'/proc/{proc.pid}/task/{proc.pid}/children')
    deadline = time.monotonic() + 60.0
    kids = []
    while time.monotonic() < deadline and len(kids) < 5 and proc.poll() is None:
        time.sleep(0.5)
        kids = children.read_text().split() if children.exists() else []
    assert len(kids) >= 5, ros_helpers.stop(proc)[-3000:]
    time.sleep(6.0)   # the path under way (it starts 2 s after the generator, and discovery)
    proc.send_signal(signal.SIGTERM)
    text = proc.communicate(timeout=120)[0]
    assert proc.returncode == 143, text[-3000:]
    assert 'interrupted (SIGTERM)' in text, text[-3000:]
    for pid in map(int, kids):
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert (out / 'bag' / 'metadata.yaml').is_file(), text[-3000:]   # the recorder closed it
    if (out / 'summary.json').is_file():
        summary = json.loads((out / 'summary.json').read_text())
        assert summary['completed'] is False and summary['samples'] > 100, summary
    else:   # stopped before the record held a setpoint: nothing to analyse, and it says so
        assert 'cannot analyse the run' in text, text[-3000:]
    for log in out.glob('*.log'):
        body = log.read_text()
        assert 'Traceback' not in body and '[FATAL]' not in body, (log.name, body[-2000:])


@pytest.mark.parametrize('file_value, param, expected', [
    (None, None, 0.02),                          # the controller's default
    (0.03, None, 0.03),                          # its --params-file
    (0.03, '0.05', 0.05),                        # --param wins over the file
    (None, '0', 0.0),                            # zero-order
    (None, '-1', 0.02),                          # refused by the controller: its default
])
def test_analysis_holds_setpoints_as_long_as_the_controller(tmp_path, file_value, param,
                                                            expected):
    """The report's errors carry the setpoints forward for the controller's setpoint_hold_max."""
    import argparse

    from flap_force_control.tools.cell_demo import _controller_hold_max

    files = []
    if file_value is not None:
        f = tmp_path / 'controller.yaml'
        f.write_text(f'/**:\n  ros__parameters:\n    setpoint_hold_max: {file_value}\n')
        files.append(f)
    params = ['setpoint_generator:setpoint_hold_max:=0.5']   # another node's: not the controller's
    if param is not None:
        params.append(f'controller:setpoint_hold_max:={param}')
    got = _controller_hold_max(argparse.Namespace(param=params), files)
    assert got == pytest.approx(expected)
