"""Wall time of ``tune_gains`` for AFSMC on one core, default budget (prints, asserts nothing).

Usage (from the repository root, after ``source ros2_ws/env.sh``)::

    python benchmarks/bench_tune.py [--controller afsmc] [--seed 5] [--spread 0.35]

Draws a "hidden" cell (the default plant with every uncertain group of
:data:`flap_force_control.tuning.DEFAULT_GROUPS` moved by a truncated normal factor of
``--spread`` relative SD, draw ``--seed``), writes it as a plant file, and runs the installed
``tune_gains`` on it with its defaults (16 plants, Nelder-Mead ``maxfev`` 70 for AFSMC's four
gains, path check on) pinned to one core (``taskset -c 0``, numba/BLAS threads 1). Prints the
command, the CPU time of the process (user + system: the wall time on a free core) and its wall
time (longer when other work shares core 0), and tune_gains' own summary.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

import yaml


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--controller', default='afsmc')
    ap.add_argument('--seed', type=int, default=5, help='draw of the hidden plant (default 5)')
    ap.add_argument('--spread', type=float, default=0.35,
                    help='relative SD of the hidden plant about the defaults (default 0.35)')
    args = ap.parse_args()

    from flap_force_control import tuning as tn
    from flap_force_sim.params import PlantParams

    plants, factors = tn.draw_plants(PlantParams(), tn.default_uncertainties(args.spread), 2,
                                     seed=args.seed)
    tmp = Path(tempfile.mkdtemp(prefix='bench_tune_'))
    plant = tmp / 'plant.yaml'
    plant.write_text(yaml.safe_dump(plants[1].to_dict()), encoding='utf-8')
    exe = shutil.which('tune_gains') or 'tune_gains'
    cmd = [exe, '--plant', str(plant), '--controller', args.controller, '--out',
           str(tmp / 'gains.yaml'), '--json', str(tmp / 'tune.json')]
    if shutil.which('taskset'):
        cmd = ['taskset', '-c', '0', *cmd]
    env = dict(os.environ, NUMBA_NUM_THREADS='1', OMP_NUM_THREADS='1', OPENBLAS_NUM_THREADS='1',
               MKL_NUM_THREADS='1')
    load0 = os.getloadavg()[0]
    print(f'# bench_tune.py  {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC')
    print(f'# {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; '
          f'1-min load average {load0:.2f} at start')
    groups = ', '.join(f'{u.name} x{f:.3f}'
                       for u, f in zip(tn.default_uncertainties(), factors[1], strict=True))
    print(f'# hidden plant (draw seed {args.seed}, spread {args.spread}): {groups}')
    print('# command: ' + ' '.join(Path(c).name if c.startswith(str(tmp)) or c == exe else c
                                   for c in cmd))
    t0 = time.perf_counter()
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    if proc.returncode != 0:
        print(proc.stderr[-3000:], file=sys.stderr)
        raise SystemExit(proc.returncode)
    rec = json.loads((tmp / 'tune.json').read_text())
    print(f'# 1-min load average {os.getloadavg()[0]:.2f} at end')
    print(proc.stdout.rstrip())
    path = rec.get('path_check') or {}
    print(f'CPU time {cpu:.1f} s (what one free core needs), wall time {wall:.1f} s on core 0 '
          f'shared with the load above ({rec["evaluations"]} cost evaluations of '
          f'{rec["samples"]} plants x (3 s step + 4 s sine), '
          f'{len(path.get("checked", []))} path check(s) of the 24 s sample path; '
          f'tuning core {rec["wall_time"]:.1f} s)')
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == '__main__':
    main()
