"""Wall time of ``identify_plant`` on a 30-second bag, on one core.

A simulated cell whose parameters differ from the defaults (the hidden set of
``tests/test_identify.py``, seed 3) runs the suite's PID under the commissioning excitation
(``prbs``, 30 s about 60 N); the recording is written as a bag (force, valve_command,
chamber_pressure, cylinder_state at 1 kHz) and the installed ``identify_plant`` fits it, pinned
to one core with ``taskset -c 0`` where available. Prints the wall time, the model replays and
the fit's force RMS error against the default model's.

``--replay exact`` records with the valve side's ticks jittering (``--tick-jitter``, as plant_sim
on a busy machine) and writes ``valve_applied`` too, so the fit replays the ticks exactly;
``grid`` the same recording without ``valve_applied`` (the control-period grid, hold timing
chosen from the data); ``both`` runs the two on the same recording, one after the other::

    python benchmarks/bench_identify.py [--duration 30] [--replay grid|exact|both]
        [--tick-jitter 3e-4] [--out DIR]
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from flap_force_control.excitation import ExcitationProfile
from flap_force_control.identify import record_closed_loop, write_bag

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))

from test_identify import hidden_params  # noqa: E402  the tests' hidden cell (seed 3)

TOPICS = ('force', 'valve_command', 'chamber_pressure', 'cylinder_state')


def fit(exe: Path, bag: Path, out: Path, tag: str) -> int:
    """Run identify_plant on one bag and print its figures."""
    cmd = [str(exe), str(bag), '--out', str(out / f'plant_{tag}.yaml'), '--json',
           str(out / f'report_{tag}.json'), '-q']
    if shutil.which('taskset'):
        cmd = ['taskset', '-c', '0'] + cmd
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        print(proc.stderr, file=sys.stderr)
        return 1
    r = json.loads((out / f'report_{tag}.json').read_text())
    load = os.getloadavg()[0]
    print(f'identify_plant, {r["train"]["duration_s"]:.0f} s bag, replay {r["fit"]["replay"]}, '
          f'one core: wall {wall:.1f} s (fit {r["fit"]["wall_time_s"]:.1f} s, '
          f'{r["fit"]["replays"]} model replays), force RMS {r["train"]["rms_error"]:.3g} N '
          f'(default model {r["train"]["nominal_rms_error"]:.3g} N), load average {load:.1f}')
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=30.0, help='bag length [s]')
    ap.add_argument('--replay', choices=('grid', 'exact', 'both'), default='both')
    ap.add_argument('--tick-jitter', type=float, default=3e-4,
                    help="RMS jitter of the valve side's ticks [s] (0: a regular loop)")
    ap.add_argument('--out', help='keep bag and reports here (default: a temporary directory)')
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix='bench_identify_'))
    out.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    rec = record_closed_loop(hidden_params(3), ExcitationProfile(start_time=1.0,
                                                         duration=args.duration - 1.0),
                             args.duration, seed=1, tick_jitter=args.tick_jitter)
    print(f'# recorded a {args.duration:g} s simulated bag in {time.perf_counter() - t:.1f} s '
          f'(tick jitter {args.tick_jitter * 1e3:g} ms RMS)')
    exe = ROOT / 'ros2_ws/install/flap_force_control/lib/flap_force_control/identify_plant'
    status = 0
    for tag in (('grid', 'exact') if args.replay == 'both' else (args.replay,)):
        bag = out / f'train_{tag}'
        if bag.exists():
            shutil.rmtree(bag)
        write_bag(bag, rec, topics=TOPICS + (('valve_applied',) if tag == 'exact' else ()))
        status |= fit(exe, bag, out, tag)
    return status


if __name__ == '__main__':
    sys.exit(main())
