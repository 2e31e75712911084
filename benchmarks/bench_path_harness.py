"""Wall time of one offline run along the sample blade path (``harness.simulate_path``).

Run: python benchmarks/bench_path_harness.py   (prints a Markdown table; BENCHMARKS.md,
"## Offline path runs"). Each row: the best of ``--repeats`` runs after one warm-up (numba's
cached kernels loaded), per controller, feed override and backend; the path lasts 24.2 s at the
file's feed. ``supervisor`` yes: the controller node's supervisor between setpoint and law (the
default); no: the law alone (``supervisor=False``), timed in the same run for the ratio.
``contact`` hertz: the plant's contact over its Hertz patch along the path (the default); point:
at the contact point (``--contact point hertz`` times both in one run).
"""

from __future__ import annotations

import argparse
import platform
import time

from flap_force_control.harness import simulate_path
from flap_force_sim.plant import numba_available


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--repeats', type=int, default=3)
    p.add_argument('--controllers', nargs='+', default=['afsmc', 'pid', 'adrc'])
    p.add_argument('--python', action='store_true', help='also the Python backend (slow)')
    p.add_argument('--contact', nargs='+', default=['hertz'], choices=('hertz', 'point'),
                   help="the plant's contact (default %(default)s)")
    p.add_argument('--no-compare-supervisor', action='store_true',
                   help='only with the supervisor (the default loop)')
    args = p.parse_args()
    backends = ['numba'] if numba_available() else []
    if args.python or not backends:
        backends.append('python')
    print(f'machine: {platform.processor() or platform.machine()}, Python '
          f'{platform.python_version()}')
    print('| controller | feed | backend | contact | supervisor | path time [s] | wall [s] | '
          'real time factor |')
    print('| --- | --- | --- | --- | --- | --- | --- | --- |')
    sups = (True,) if args.no_compare_supervisor else (True, False)
    for backend in backends:
        for name in args.controllers:
            for feed in (1.0, 2.0):
                for contact in args.contact:
                    for sup in sups:
                        kw = dict(feed_override=feed, backend=backend, supervisor=sup,
                                  contact_patch=contact)
                        simulate_path(name, **kw)    # warm-up
                        best = float('inf')
                        for _ in range(args.repeats):
                            t0 = time.perf_counter()
                            res = simulate_path(name, **kw)
                            best = min(best, time.perf_counter() - t0)
                        sim = float(res.t[-1])
                        print(f'| {name} | {feed:g}x | {backend} | {contact} | '
                              f'{"yes" if sup else "no"} | {sim:.1f} | {best:.2f} | '
                              f'{sim / best:.0f} |', flush=True)


if __name__ == '__main__':
    main()
