"""``tune_gains``: tune a controller's gains on a cell's plant file, write a ``--params-file``.

    tune_gains --plant plant.yaml [--report report.json] --controller afsmc --out gains.yaml
               [--json tune.json] [--samples N] [--seed S] [--quantile Q] [--model auto]
               [--rate HZ] [--delay S] [--maxiter N] [--maxfev N] [--quick]

``--plant`` is a ``plant_sim`` ``params_file`` (PlantParams with its ``contact:`` mapping, SI units;
``identify_plant`` writes one). The Monte Carlo set, the cost and the search are those of
:mod:`flap_force_control.tuning`: the plant and ``--samples - 1`` plants drawn around it (the
uncertainties of ``--report``'s ``parameters``, else 10 % on each group of
:data:`~flap_force_control.tuning.DEFAULT_GROUPS`), cost mean |e| of the step plus mean |e| of the
sine per plant, mean over the set (``--quantile``: that quantile), Nelder-Mead with
reproduce_paper's effort; the runs at ``--rate`` with a sample-to-command ``--delay`` (the cell's
timing from ``/diagnostics``; 1 kHz and none by default; the path check runs at 1 kHz without
delay). It prints the cost of the shipped defaults and of the result, and writes
the gains as a controller parameter file::

    ros2 run flap_force_control controller --ros-args --params-file gains.yaml
    ros2_ws/run_demo --params-file controller:gains.yaml

Progress goes to stderr, one line per cost evaluation. A user error (a missing or malformed file,
an unknown controller, a bad option) exits 2 with one line on stderr.
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import sys
from typing import Sequence

import numpy as np


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr (exit 2)."""

    def error(self, message):
        print(f'{self.prog}: error: {message}', file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    from flap_force_control.tuning import DEFAULT_SPREAD, LAWS, MODELS

    p = _Parser(prog='tune_gains', description="Tune a controller's gains on a cell's plant "
                'file, robustly over its uncertainty (Monte Carlo), and write them as a '
                'controller --params-file.')
    p.add_argument('--plant', required=True, metavar='PLANT_YAML',
                   help="the cell's plant: a plant_sim params_file (identify_plant --out)")
    p.add_argument('--report', metavar='REPORT_JSON',
                   help="identify_plant report: its parameters' uncertainties set the Monte Carlo "
                        f'spread (default: {100 * DEFAULT_SPREAD:g} %% on valve gain and lag, dead '
                        'band, dead volume, leakage, friction, supply pressure, contact stiffness)')
    p.add_argument('--min-spread', type=float, default=0.05, metavar='F',
                   help="floor on each --report parameter's relative standard deviation (default "
                        "0.05: a fit's statistical uncertainty is far below how much a cell "
                        'drifts between runs)')
    p.add_argument('--controller', required=True, choices=LAWS, metavar='LAW',
                   help='control law: ' + ', '.join(LAWS))
    p.add_argument('--out', required=True, metavar='GAINS_YAML',
                   help='controller parameter file to write (/**: ros__parameters:)')
    p.add_argument('--json', metavar='FILE', help='write the tuning record as JSON')
    p.add_argument('--samples', type=int, default=None, metavar='N',
                   help='plants in the Monte Carlo set, the plant itself included (default 16; '
                        '4 with --quick)')
    p.add_argument('--seed', type=int, default=0, metavar='S',
                   help='seed of the draws and of the sensor noise (default 0)')
    p.add_argument('--quantile', type=float, default=None, metavar='Q',
                   help='cost over the set: this quantile (e.g. 0.9) instead of the mean')
    p.add_argument('--chattering-weight', type=float, default=0.0, metavar='W',
                   help='add W N per V/s of valve-command total variation to the cost (default 0, '
                        "as reproduce_paper's tuning: tracking only)")
    p.add_argument('--rate', type=float, default=1000.0, metavar='HZ',
                   help="control rate of the cost's runs: the rate at which samples reach the "
                        "cell's controller (sample_rate on 'daq_bridge: timing'; default 1000)")
    p.add_argument('--delay', type=float, default=0.0, metavar='S',
                   help="sample-to-command delay of the cost's runs [s]: the cell's "
                        "latency_p50_ms on 'controller: force loop' in seconds (default 0); with "
                        "it AFSMC's loop-delay schedule sees about the cell's loop_delay_ms")
    p.add_argument('--model', choices=MODELS, default='auto',
                   help="the controllers' model (nominal.*, valve dead band): plant = the plant "
                        "file's, default = the node's defaults, auto = whichever gives the "
                        'defaults the lower cost (default auto)')
    p.add_argument('--maxiter', type=int, default=None, metavar='N',
                   help="Nelder-Mead iterations (default: reproduce_paper's, 60 for three gains)")
    p.add_argument('--maxfev', type=int, default=None, metavar='N',
                   help='Nelder-Mead cost evaluations (default: 70 for four gains; 12 with '
                        '--quick)')
    p.add_argument('--path', default='', metavar='PATH_CSV',
                   help='CNC path of the path check (default: the sample blade section)')
    p.add_argument('--no-path-check', action='store_true',
                   help='keep the best step + sine result without checking it along the path')
    p.add_argument('--quick', action='store_true',
                   help='short experiments (step 0.5 s, sine 1 s), 12 evaluations, no path '
                        'check: tests and smoke checks, not for a cell')
    return p


def _eprint(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _clean(o):
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, np.integer):
        return int(o)
    return o


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``tune_gains`` (see the module docstring)."""
    args = build_parser().parse_args(argv)
    from flap_force_control import tuning as tn

    try:
        if args.samples is not None and args.samples < 1:
            raise ValueError(f'--samples must be >= 1, got {args.samples}')
        if args.seed < 0:
            raise ValueError(f'--seed must be >= 0, got {args.seed}')
        plant = tn.load_plant(args.plant)
        if not 0.0 <= args.min_spread <= tn.MAX_RELATIVE_SD:
            raise ValueError(f'--min-spread must be in [0, {tn.MAX_RELATIVE_SD}], '
                             f'got {args.min_spread}')
        uncs = (tn.load_uncertainties(args.report, plant, args.min_spread) if args.report
                else tn.default_uncertainties())
        cfg = tn.TuneConfig(samples=args.samples or (4 if args.quick else 16), seed=args.seed,
                            quantile=args.quantile, model=args.model, maxiter=args.maxiter,
                            maxfev=args.maxfev, quick=args.quick,
                            path_check=not args.no_path_check, path_file=args.path,
                            chattering_weight=args.chattering_weight, rate=args.rate,
                            delay=args.delay)
        if args.path:
            from flap_force_control.path import PolishPath
            PolishPath.from_csv(args.path)  # refused here with file and line, not after tuning
        with open(args.out, 'a', encoding='utf-8'):
            pass  # can it be written? (before minutes of tuning)
    except (ValueError, OSError) as exc:
        text = ' '.join(str(exc).split())
        if isinstance(exc, OSError) and not isinstance(exc, ValueError):
            text = f'{getattr(exc, "filename", "") or args.out}: {exc.strerror or exc}'
        print(f'tune_gains: {text}', file=sys.stderr)
        return 2
    _eprint(f'tune_gains: {args.controller} on {args.plant}; {cfg.samples} plants '
            f'(uncertainty: {"report " + args.report if args.report else "default 10 %"}), '
            f'cost {cfg.aggregate} of mean|e| step + sine at {cfg.rate:g} Hz with '
            f'{1e3 * cfg.delay:g} ms delay, seed {cfg.seed}')
    res = tn.tune(args.controller, plant, uncs, cfg, progress=_eprint)
    header = (f'Gains of the {args.controller} controller tuned by tune_gains on {args.plant}\n'
              f'({datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M UTC}; '
              f'{cfg.samples} plants, seed {cfg.seed}, {cfg.rate:g} Hz, {1e3 * cfg.delay:g} ms '
              f'delay, cost = {cfg.aggregate} of mean|e| step + sine: defaults '
              f'{res.cost_before:.4f} N, tuned {res.cost_after:.4f} N'
              f'{"" if res.improved else ", the defaults kept"}).\n'
              'ros2 run flap_force_control controller --ros-args --params-file THIS_FILE\n'
              'model: ' + ("the plant file's state form at 60 N and dead band (nominal.*, "
                           'valve.*)' if res.nominal is not None else "the node's defaults"))
    try:
        tn.write_gains(args.out, args.controller, res.after, res.nominal, res.deadband, header)
        if args.json:
            rec = res.to_dict()
            rec.update(plant=args.plant, report=args.report, out=args.out)
            with open(args.json, 'w', encoding='utf-8') as fh:
                json.dump(_clean(rec), fh, indent=1)
    except OSError as exc:
        print(f'tune_gains: {exc.filename}: {exc.strerror or exc}', file=sys.stderr)
        return 2
    gains = ', '.join(f'{k} {v:.4g}' for k, v in res.tuned_gains().items())
    print(f'{args.controller}: cost before {res.cost_before:.4f} N (shipped defaults), '
          f'after {res.cost_after:.4f} N ({100 * (res.cost_after / res.cost_before - 1):+.1f} %) '
          f'after {res.evaluations} evaluations in {res.wall_time:.0f} s')
    if res.cost_defaults_model is not None:
        print(f"  defaults with the plant's model: {res.cost_defaults_model:.4f} N; model "
              + ('written: plant' if res.nominal is not None else "kept: the node's defaults"))
    if res.path is not None:
        kept = res.path['kept']
        print(f"  path check on the plant: defaults {res.path['defaults']:.4f} N mean|e| along the "
              'path, ' + (f'result {kept:.4f} N' if kept is not None else
                          f"{len(res.path['checked'])} candidate(s) worse: defaults kept"))
    print(f'  gains: {gains}' + ('' if res.improved else ' (the shipped defaults)'))
    print(f'  wrote {args.out}' + (f' and {args.json}' if args.json else ''))
    return 0


if __name__ == '__main__':
    sys.exit(main())
