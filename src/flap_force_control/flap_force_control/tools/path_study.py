"""``path_study``: controllers along the blade path offline, with and without preview shaping.

Runs :func:`flap_force_control.harness.simulate_path` (no ROS; the setpoint generator's core,
the controller law and the plant model on the numba backend, curvature applied to the contact
as ``plant_sim`` does) for each controller, feed override and shaping, and prints one table row
each: tracking error against the published setpoint (RMS, max), process error against the
unshaped process target (RMS, max), safe-state events, contact losses (lift-offs the supervisor
re-approached, as in the controller node), and the feed override the path needs.

    python -m flap_force_control.tools.path_study --feeds 1 2 --json out/path_study.json
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

__all__ = ['build_parser', 'main', 'run_study']


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='path_study', description='Controllers along the sample blade path offline (no ROS): '
        'tracking and process error, safe-state events, feed override needed.')
    p.add_argument('--controllers', nargs='+', default=['afsmc', 'pid', 'adrc'],
                   help='control laws (default %(default)s; pid = the tuned PID, the node default)')
    p.add_argument('--feeds', nargs='+', type=float, default=[1.0, 2.0],
                   help='feed overrides (default %(default)s)')
    p.add_argument('--shaping', nargs='+', default=['filter', 'preview'],
                   choices=('filter', 'preview'), help='setpoint shaping (default %(default)s)')
    p.add_argument('--param', action='append', default=[], metavar='NAME=VALUE',
                   help='setpoint-generator parameter, e.g. shaping_margin=0.5 (repeatable)')
    p.add_argument('--contact-patch', nargs='+', default=['hertz'], choices=('hertz', 'point'),
                   help="the plant's contact: the curvature at the contact point or averaged over "
                   'the Hertz patch, as plant_sim with path_file (default %(default)s)')
    p.add_argument('--seed', type=int, default=0, help='sensor-noise seed (default %(default)s)')
    p.add_argument('--json', default='', help='write the rows to this JSON file')
    return p


def _parse_params(items) -> dict:
    import yaml

    out = {}
    for item in items:
        name, sep, text = item.partition('=')
        if not sep or not name:
            raise ValueError(f'--param {item!r}: expected NAME=VALUE')
        from flap_force_control.setpoint_runner import SPECS_BY_NAME
        if name not in SPECS_BY_NAME:
            raise ValueError(f'--param {item!r}: setpoint_generator has no parameter {name!r}')
        value = yaml.safe_load(text)
        if isinstance(SPECS_BY_NAME[name].default, float) and isinstance(value, int) \
                and not isinstance(value, bool):
            value = float(value)
        out[name] = value
    return out


def run_study(controllers, feeds, shapings, params=None, seed=0, progress=None,
              patches=('hertz',)) -> list:
    """Return one summary dict per (patch, controller, feed, shaping).

    Each is ``PathRunResult.summary`` with ``contact_patch`` and ``wall_s`` added.
    """
    from flap_force_control.harness import simulate_path

    rows = []
    for patch in patches:
        for name in controllers:
            for feed in feeds:
                for shaping in shapings:
                    t0 = time.perf_counter()
                    res = simulate_path(name, feed_override=feed, seed=seed,
                                        setpoint_values={**(params or {}), 'shaping': shaping},
                                        contact_patch=patch)
                    row = res.summary()
                    row['contact_patch'] = patch
                    row['wall_s'] = time.perf_counter() - t0
                    rows.append(row)
                    if progress:
                        progress(row)
    return rows


def _fmt(row) -> str:
    pe = row['process_error']
    return (f"| {row['contact_patch']} | {row['controller']} | {row['feed_override']:g} | "
            f"{row['shaping']} | "
            f"{row['rms_error']:.3f} | {row['max_abs_error']:.2f} | {pe['rms']:.2f} | "
            f"{pe['max']:.1f} | {row['safe_state_events']} | {row['contact_losses']} | "
            f"{row['feed_override_needed']:.3g} |")


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        params = _parse_params(args.param)
        from flap_force_control.controllers import CONTROLLER_NAMES
        bad = [c for c in args.controllers if c not in CONTROLLER_NAMES]
        if bad:
            raise ValueError(f'unknown controller(s) {", ".join(bad)}; choose from '
                             f'{", ".join(CONTROLLER_NAMES)}')
        if not all(math.isfinite(f) and f > 0 for f in args.feeds):
            raise ValueError(f'feed overrides must be finite and > 0, got {args.feeds}')
        print('| contact | controller | feed | shaping | RMS e [N] | max e [N] | process RMS [N] | '
              'process max [N] | safe-state events | contact losses | feed override needed |')
        print('| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |')
        rows = run_study(args.controllers, args.feeds, args.shaping, params, args.seed,
                         progress=lambda r: print(_fmt(r), flush=True),
                         patches=args.contact_patch)
    except ValueError as exc:
        print(f'path_study: {exc}', file=sys.stderr)
        return 2
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'params': params, 'seed': args.seed, 'rows': rows}, f, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
