"""The loop along the sample path, time-shared against SCHED_FIFO, with CPU-bound load beside it.

Runs the installed ``cell_demo`` (the main job) with ``--io virtual`` (controller, daq_bridge and
its I/O child, virtual_io's module: the chain a real cell runs, where the physics does not wait for
the cell computer) or ``--io sim`` (plant_sim), alternately without and with ``--rt-priority``,
while ``--busy`` processes of this script spin on the CPU (time-shared, as other work on a cell
computer would). Each run has a ROS domain of its own, loopback only
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``). Per run it prints the summary's mean |e| (the whole
path as the metrics report it), the tracking error over the path proper (RMS, max), the samples the
recorder kept and over how long, the controller's own error over the same span (from its
``controller_state``: reference and measurement of each step, so gaps in the record cannot bias
it), safe-state events and what scheduling each node of the loop reported.

The recorder is not given the priority (README, "Real-time priority"): under load it keeps fewer
of the best-effort samples than the loop ran on, so ``samples`` is the record's count, not the
loop's rate; when it was starved so far that its bag lacks the path's setpoints the run is
reported as "record incomplete" (the loop itself ran).

Usage (after ``source ros2_ws/env.sh``)::

    python benchmarks/bench_rt_priority.py --busy 2 --pairs 2
    python benchmarks/bench_rt_priority.py --busy 0 --pairs 1 --io sim
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests'))
import ros_helpers  # noqa: E402


def run_once(out: Path, io: str, priority: int, domain: int, timeout: float) -> dict:
    args = ['--out', str(out), '--io', io, '--domain-id', str(domain), '--timeout', str(timeout)]
    if priority:
        args += ['--rt-priority', str(priority)]
    t0 = time.monotonic()
    proc = ros_helpers.run('flap_force_control', 'cell_demo', domain, args, timeout=timeout + 180)
    wall = time.monotonic() - t0
    if proc.returncode != 0 or not (out / 'summary.json').is_file():
        return {'error': f'exit {proc.returncode}: {proc.stderr[-300:]}', 'wall': wall}
    s = json.loads((out / 'summary.json').read_text())
    s['wall'] = wall
    te = s.get('tracking_error_on_path') or {}
    if s.get('mean_abs_error') is None or not te.get('samples') \
            or not (s.get('controller_error_on_path') or {}).get('samples'):
        # the recorder (time-shared) was starved: its bag lacks the path's setpoints
        return {'error': f'record incomplete: {s.get("samples")} force samples over '
                         f'{s.get("duration_s") or 0:.1f} s, {te.get("samples", 0)} on the path '
                         f'(completed {s.get("completed")}); see {out}', 'wall': wall}
    return s


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--busy', type=int, default=2, help='CPU-bound processes beside the suite')
    ap.add_argument('--pairs', type=int, default=2, help='time-shared/SCHED_FIFO pairs')
    ap.add_argument('--priority', type=int, default=50, help='the --rt-priority of the RT runs')
    ap.add_argument('--io', default='virtual', choices=('virtual', 'sim'))
    ap.add_argument('--timeout', type=float, default=120.0)
    ap.add_argument('--out', default='', help="keep each run's output under this folder "
                    '(default: a temporary folder, removed)')
    a = ap.parse_args(argv)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if a.priority and not ros_helpers.fifo_allowed():
        print('note: this machine refuses SCHED_FIFO; the RT runs will report it refused')
    busy = [subprocess.Popen([sys.executable, '-c',
                              'while True:\n    pass\n']) for _ in range(a.busy)]
    rows = []
    load0 = os.getloadavg()[0]
    try:
        with tempfile.TemporaryDirectory(prefix='bench_rt_') as tmp:
            tmp = a.out or tmp
            for k in range(a.pairs):
                for prio in (0, a.priority):
                    domain = ros_helpers.unique_domain_id()
                    s = run_once(Path(tmp) / f'run{k}_{prio}', a.io, prio, domain, a.timeout)
                    rows.append((k, prio, s))
                    te = s.get('tracking_error_on_path') or {}
                    ce = s.get('controller_error_on_path') or {}
                    sched = s.get('scheduling') or {}
                    print(f'pair {k} rt_priority {prio:2d}: '
                          + (s['error'] if 'error' in s else
                             f"mean|e| {s['mean_abs_error']:.3f} N, path RMS "
                             f"{te.get('rms', float('nan')):.3f} N max "
                             f"{te.get('max', float('nan')):.2f} N, samples {s['samples']} "
                             f"({s['duration_s']:.1f} s, {te.get('samples')} on the path), "
                             f"controller's own mean|e| {ce.get('mean_abs', float('nan')):.3f} "
                             f"RMS {ce.get('rms', float('nan')):.3f} max "
                             f"{ce.get('max', float('nan')):.2f} N, "
                             f"events {s['safe_state_events']}, "
                             f"load {os.getloadavg()[0]:.1f}; "
                             + '; '.join(f'{n} {v}' for n, v in sched.items())), flush=True)
    finally:
        for p in busy:
            p.kill()
    print(f'# io {a.io}, {a.busy} busy processes, {os.cpu_count()} cores, 1-min load average '
          f'{load0:.2f} at start, {os.getloadavg()[0]:.2f} at end')
    print(f'{"rt_priority":>11} {"mean|e| N":>10} {"path RMS N":>11} {"path max N":>11} '
          f'{"samples":>8} {"path s":>7} {"own mean|e| N":>14} {"own RMS N":>10} '
          f'{"own max N":>10} {"events":>7}')
    for _, prio, s in rows:
        if 'error' in s:
            print(f'{prio:>11} {"(record incomplete or run failed: see above)":>10}')
            continue
        te = s.get('tracking_error_on_path') or {}
        ce = s.get('controller_error_on_path') or {}
        print(f"{prio:>11} {s['mean_abs_error']:>10.3f} {te.get('rms', float('nan')):>11.3f} "
              f"{te.get('max', float('nan')):>11.2f} {s['samples']:>8} "
              f"{s['duration_s']:>7.1f} {ce.get('mean_abs', float('nan')):>14.3f} "
              f"{ce.get('rms', float('nan')):>10.3f} {ce.get('max', float('nan')):>10.2f} "
              f"{s['safe_state_events']:>7}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
