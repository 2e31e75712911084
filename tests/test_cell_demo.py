"""The main job end to end (shortened with a feed override): five processes, a bag, a report."""
from __future__ import annotations

import json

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
    assert pe['samples'] == te['samples'] and pe['rms'] > te['rms'], summary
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

    Stated bound: along the path at 1x feed the loop through Modbus TCP gave 0.36 N mean |e| with
    about 410 samples/s carried (the module's 1 ms latency; 2026-12-15, machine load 5-6). Before
    the AFSMC sigma-modification and the bridge's resync on a late answer it varied from 0.51 to
    7.5 N; 2 N leaves room for a loaded CI machine and catches that drift coming back (a broken
    chain gives tens of N). Runs with I/O stalls (each named by the bridge) get the looser 15 N.
    """
    out = tmp_path / 'demo_io'
    proc = ros_helpers.run('flap_force_control', 'cell_demo', domain_id,
                           ['--io', 'virtual', '--out', out, '--domain-id', domain_id,
                            '--timeout', '120'], timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['completed'] is True
    assert summary['samples'] > 1000
    bridge_log = (out / 'daq_bridge.log').read_text()
    stalls = bridge_log.count('timeout: no response within')
    if summary['safe_state_events'] == 0:
        assert summary['mean_abs_error'] < 2.0, summary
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
