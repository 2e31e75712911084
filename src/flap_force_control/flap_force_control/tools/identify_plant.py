"""``identify_plant``: fit the plant model of a cell to a recorded bag (commissioning).

Usage::

    identify_plant TRAIN_BAG [--validate BAG ...] --out plant.yaml --json report.json
        [--html report.html] [--base plant.yaml] [--params NAME,...] [--start S] [--end S]

The training bag is replayed through the plant model (its recorded ``valve_command`` from its
recorded initial state) and the parameters the bag can tell are fitted
(:mod:`flap_force_control.identify`). Outputs:

* ``--out``: the fitted :class:`~flap_force_sim.params.PlantParams` as a flat YAML mapping,
  a ``params_file`` for ``plant_sim`` and the ``--plant`` of ``tune_gains``; each fitted value
  carries its one-sigma uncertainty and verdict in a trailing comment (``PlantParams.from_yaml``
  refuses unknown keys, so the uncertainties cannot be keys of this file; they are in the JSON);
* ``--json``: ``train.rms_error``, ``validation.rms_error``, ``validation.nominal_rms_error``
  (the start model on the same bags), ``parameters`` ``{name: {value, uncertainty, unit}}`` in
  SI units, the identifiability report and the correlations;
* ``--html``: one self-contained page with the tables and plots (measured force against the
  start model and the fitted one, residuals, chamber pressure).

A progress line goes to stderr during the fit. Exit status 0 on success, 2 on bad input (not
a bag, a bag without the needed topics, too short, without excitation, a bad ``--base``) with
one line on stderr saying what to record or fix.
"""

from __future__ import annotations

import argparse
import html
import io
import json
import math
import sys
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

from flap_force_control import identify as ident
from flap_force_control.tools.analyze_bag import html_head, html_images
from flap_force_sim.params import PlantParams

__all__ = ['main', 'build_parser', 'plant_yaml', 'make_report']

PROG = 'identify_plant'


class _Progress:
    """One progress line on stderr, rewritten in place on a terminal, at most every 2 s."""

    def __init__(self, quiet: bool = False):
        self.quiet = quiet
        self.t0 = time.monotonic()
        self.last = -math.inf
        self.tty = sys.stderr.isatty()

    def __call__(self, replays: int, rms: float):
        now = time.monotonic()
        if self.quiet or now - self.last < 2.0:
            return
        self.last = now
        line = (f'{PROG}: fitting: {replays} model replays, force RMS {rms:.3g} N, '
                f'{now - self.t0:.0f} s')
        if self.tty:
            sys.stderr.write('\r' + line + '\x1b[K')
        else:
            sys.stderr.write(line + '\n')
        sys.stderr.flush()

    def done(self):
        if self.tty and not self.quiet and math.isfinite(self.last):
            sys.stderr.write('\n')


def _yaml_value(v) -> str:
    if isinstance(v, float):
        if math.isinf(v):
            return '.inf' if v > 0 else '-.inf'
        return repr(v)
    return repr(v)


def plant_yaml(res: ident.FitResult, bag: str) -> str:
    """Render the fitted plant as a ``params_file`` of plant_sim (flat, nested ``contact``)."""
    d = res.params.to_dict()
    notes = {}
    for n in res.names:
        v = res.verdicts[n]
        notes[n] = (f'fitted: +- {res.uncertainty[n]:.3g} {ident.unit_of(n)} (1 sigma), '
                    f'{v["verdict"]}')
    lines = [
        f'# Plant parameters identified by identify_plant from {bag}',
        f'# ({time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}). SI units. A params_file of',
        '# plant_sim and the --plant of tune_gains; the uncertainties are in the comments and in',
        '# the JSON report (parameters.<name>.uncertainty). Parameters without a "fitted" note',
        '# are those of the start model (--base or the defaults).',
        f'# force RMS error on the training bag: {res.rms_error:.3g} N '
        f'(start model {res.nominal_rms_error:.3g} N)',
    ]
    for k, v in d.items():
        if k == 'contact':
            lines.append('contact:')
            for ck, cv in v.items():
                note = notes.get(f'contact.{ck}')
                lines.append(f'  {ck}: {_yaml_value(cv)}' + (f'  # {note}' if note else ''))
            continue
        note = notes.get(k)
        if k == 'friction_static' and 'friction_coulomb' in res.names and k not in res.names:
            note = 'scaled with friction_coulomb (ratio of the start model)'
        lines.append(f'{k}: {_yaml_value(v)}' + (f'  # {note}' if note else ''))
    return '\n'.join(lines) + '\n'


def _series(params: PlantParams, d: ident.Prepared, window: float):
    try:
        F, P = ident.simulate(params, d, window)
    except FloatingPointError:
        F = np.full(d.ts.size, np.nan)
        P = np.full(d.ts.size, np.nan)
    return F, P


def _rms(a) -> float:
    a = np.asarray(a, float)
    return float(np.sqrt(np.mean(a ** 2))) if a.size else math.nan


def make_figures(runs: List[dict]) -> Dict[str, bytes]:
    """PNG images: force (measured, start model, fitted), residuals, pressure; one column a bag."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out: Dict[str, bytes] = {}
    n = len(runs)

    def save(name, fig):
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format='png', dpi=90)
        plt.close(fig)
        out[name] = buf.getvalue()

    def dec(a, k):
        return a[::k]

    rows = 3 if any(r['pressure'] is not None for r in runs) else 2
    fig, axes = plt.subplots(rows, n, figsize=(5.5 * n + 1, 2.8 * rows + 0.6), squeeze=False,
                             sharex='col')
    for j, r in enumerate(runs):
        d = r['data']
        k = max(1, d.ts.size // 8000)
        t = dec(d.ts, k)
        ax = axes[0, j]
        ax.plot(t, dec(d.force, k), 'k', lw=0.8, label='measured')
        ax.plot(t, dec(r['F_nominal'], k), lw=0.7, alpha=0.8,
                label=f'start model ({r["nominal_rms"]:.2g} N RMS)')
        ax.plot(t, dec(r['F_fit'], k), lw=0.7, label=f'fitted ({r["rms"]:.2g} N RMS)')
        ax.set_ylabel('force [N]')
        ax.set_title(f'{r["role"]}: {Path(d.rec.path).name}', fontsize=9)
        ax.legend(fontsize=7)
        ax = axes[1, j]
        ax.plot(t, dec(r['F_nominal'] - d.force, k), lw=0.6, alpha=0.7, label='start model')
        ax.plot(t, dec(r['F_fit'] - d.force, k), lw=0.6, label='fitted')
        ax.axhline(0.0, color='k', lw=0.5)
        ax.set_ylabel('model - measured [N]')
        ax.legend(fontsize=7)
        if rows == 3:
            ax = axes[2, j]
            if d.pressure is not None:
                ax.plot(t, dec(d.pressure, k) * 1e-5, 'k', lw=0.8, label='measured')
                ax.plot(t, dec(r['P_nominal'], k) * 1e-5, lw=0.7, alpha=0.8, label='start model')
                ax.plot(t, dec(r['P_fit'], k) * 1e-5, lw=0.7, label='fitted')
                ax.legend(fontsize=7)
            else:
                ax.text(0.5, 0.5, 'no chamber_pressure', ha='center', va='center',
                        transform=ax.transAxes)
            ax.set_ylabel('chamber pressure [bar abs]')
        axes[-1, j].set_xlabel('t [s]')
    save('force_fit', fig)
    return out


def _correlation_figure(names, corr) -> bytes:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(0.45 * len(names) + 3, 0.45 * len(names) + 2))
    im = ax.imshow(corr, vmin=-1, vmax=1, cmap='RdBu_r')
    ax.set_xticks(range(len(names)), names, rotation=70, fontsize=7)
    ax.set_yticks(range(len(names)), names, fontsize=7)
    fig.colorbar(im, ax=ax, label='correlation')
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=90)
    plt.close(fig)
    return buf.getvalue()


def make_report(report: dict, images: Dict[str, bytes]) -> str:
    """One self-contained HTML page: errors, parameters, identifiability, plots."""
    def esc(x):
        return html.escape(str(x))

    def fmt(v):
        return '' if v is None else (f'{v:.4g}' if isinstance(v, float) else str(v))

    tr, va = report['train'], report['validation']
    parts = [html_head('flap-force plant identification'),
             '<h1>Plant identification</h1>',
             '<table><tr><th>bag</th><th>role</th><th>force RMS error, fitted [N]</th>'
             '<th>start model [N]</th></tr>',
             f'<tr><td>{esc(tr["bag"])}</td><td>train</td><td>{fmt(tr["rms_error"])}</td>'
             f'<td>{fmt(tr["nominal_rms_error"])}</td></tr>']
    for b in va.get('bags', []):
        parts.append(f'<tr><td>{esc(b["bag"])}</td><td>validation</td>'
                     f'<td>{fmt(b["rms_error"])}</td><td>{fmt(b["nominal_rms_error"])}</td></tr>')
    parts.append('</table>')
    parts.append('<h2>Parameters</h2><table><tr><th>name</th><th>value</th><th>1 sigma</th>'
                 '<th>unit</th><th>start</th><th>verdict</th><th>what would help</th></tr>')
    for name, p in report['parameters'].items():
        idf = report['identifiability'].get(name, {})
        parts.append(f'<tr><td>{esc(name)}</td><td>{fmt(p["value"])}</td>'
                     f'<td>{fmt(p["uncertainty"])}</td><td>{esc(p["unit"])}</td>'
                     f'<td>{fmt(p["start"])}</td><td>{esc(idf.get("verdict", ""))}</td>'
                     f'<td>{esc(idf.get("help", ""))}</td></tr>')
    parts.append('</table>')
    if report.get('fixed'):
        parts.append('<p>Not fitted: ' + '; '.join(f'{esc(k)} ({esc(v)})'
                                                   for k, v in report['fixed'].items()) + '</p>')
    fit = report['fit']
    parts.append(f'<p>{fit["replays"]} model replays in {fit["wall_time_s"]:.1f} s; residual '
                 f'correlation time {fit["kappa"]:.3g} samples (the uncertainties include it); '
                 f'input {esc(fit.get("command_source", "valve_command"))}, '
                 + ("replayed over the valve side's own intervals"
                    if fit.get('replay') == 'exact' else
                    f'on a grid, its timing {fit["lead_periods"]:g} control periods')
                 + '; optimiser: '
                 f'{esc(fit["message"])}</p>')
    parts += html_images(images)
    parts.append('</body></html>')
    return '\n'.join(parts)


def build_parser() -> argparse.ArgumentParser:
    """Command-line options."""
    p = argparse.ArgumentParser(
        prog=PROG,
        description='Fit the plant model of a cell to a recorded bag (valve_command, force; '
                    'chamber_pressure and cylinder_state when recorded) and check it on others.')
    p.add_argument('train', metavar='TRAIN_BAG', help='bag to fit (directory or .mcap/.db3)')
    p.add_argument('--validate', nargs='+', default=[], metavar='BAG',
                   help='bags to check the fitted model on')
    p.add_argument('--out', required=True, metavar='PLANT_YAML',
                   help='write the fitted plant here (a params_file of plant_sim)')
    p.add_argument('--json', required=True, metavar='FILE', help='write the report as JSON')
    p.add_argument('--html', metavar='FILE', help='write a self-contained HTML report')
    p.add_argument('--base', metavar='PLANT_YAML',
                   help="start model: the cell's known parameters (bore, mass, tilt ...); "
                        'default the model defaults')
    p.add_argument('--params', metavar='NAME,...',
                   help='parameters to fit (default: all the bag can tell); known: '
                        + ', '.join(fp.name for fp in ident.FIT_PARAMS))
    p.add_argument('--namespace', default='', help='namespace of the contract topics')
    p.add_argument('--start', type=float, default=None,
                   help='use the training bag from this time [s from its first force sample]')
    p.add_argument('--end', type=float, default=None,
                   help='use the training bag up to this time [s]')
    p.add_argument('--max-iterations', type=int, default=60,
                   help='largest number of optimiser iterations (default 60)')
    p.add_argument('-q', '--quiet', action='store_true', help='no progress line')
    return p


def _fail(msg: str) -> int:
    print(f'{PROG}: {" ".join(str(msg).split())}', file=sys.stderr)
    return 2


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point; returns the exit status (0 ok, 2 bad input)."""
    args = build_parser().parse_args(argv)
    if args.max_iterations < 1:
        return _fail('--max-iterations must be >= 1')
    try:
        base = PlantParams.from_yaml(args.base) if args.base else PlantParams()
    except OSError as err:
        return _fail(f'--base: cannot read {args.base}: {err.strerror or err}')
    except ValueError as err:
        return _fail(f'--base: {err}')
    names = None
    if args.params:
        names = [n.strip() for n in args.params.split(',') if n.strip()]
    kw = dict(sensor_rate=base.sensor_rate, u_safe=base.u_min)
    try:
        train = ident.prepare(ident.load_bag(args.train, args.namespace), start=args.start,
                              end=args.end, **kw)
        ident.check_recording(train)
        vals = []
        for b in args.validate:
            v = ident.prepare(ident.load_bag(b, args.namespace), **kw)
            ident.check_recording(v)
            vals.append(v)
        prog = _Progress(args.quiet)
        res = ident.identify(train, base, names=names, max_nfev=args.max_iterations,
                             progress=prog)
        prog.done()
    except ident.IdentificationError as err:
        return _fail(err)
    fitted, lead, window = res.params, res.train.lead, res.window
    runs = []
    F_fit, P_fit = _series(fitted, res.train, window)
    F_nom, P_nom = _series(base, res.train, window)
    ok = res.train.valid
    runs.append(dict(role='train', data=res.train, F_fit=F_fit, P_fit=P_fit, F_nominal=F_nom,
                     P_nominal=P_nom, rms=_rms((F_fit - res.train.force)[ok]),
                     nominal_rms=_rms((F_nom - res.train.force)[ok]),
                     pressure=res.train.pressure))
    val_bags = []
    sq = sq_nom = 0.0
    count = 0
    for v in vals:
        if v.lead != lead:
            v = ident.prepare(v.rec, lead=lead, **v.options)
        F, P = _series(fitted, v, window)
        Fn, Pn = _series(base, v, window)
        e, en = (F - v.force)[v.valid], (Fn - v.force)[v.valid]
        runs.append(dict(role='validation', data=v, F_fit=F, P_fit=P, F_nominal=Fn,
                         P_nominal=Pn, rms=_rms(e), nominal_rms=_rms(en), pressure=v.pressure))
        val_bags.append({'bag': v.rec.path, 'duration_s': v.duration, 'rms_error': _rms(e),
                         'nominal_rms_error': _rms(en),
                         'samples_used': float(np.mean(v.valid))})
        sq += float(np.sum(e ** 2))
        sq_nom += float(np.sum(en ** 2))
        count += e.size

    def clean(x):
        return x if isinstance(x, float) and math.isfinite(x) else (
            x if not isinstance(x, float) else None)

    start_vals = {n: (ident._get(base, n) if n != 'friction_static' else base.friction_static)
                  for n in res.names}
    report = {
        'train': {'bag': res.train.rec.path, 'duration_s': res.train.duration,
                  'samples_used': float(np.mean(res.train.valid)),
                  'rms_error': res.rms_error, 'nominal_rms_error': res.nominal_rms_error,
                  'free_run_rms_error': clean(res.free_run_rms_error),
                  'topics': {'chamber_pressure': res.train.pressure is not None,
                             'cylinder_state': res.train.position is not None}},
        'validation': {'rms_error': clean(math.sqrt(sq / count)) if count else None,
                       'nominal_rms_error': clean(math.sqrt(sq_nom / count)) if count else None,
                       'bags': [{k: clean(x) if isinstance(x, float) else x
                                 for k, x in b.items()} for b in val_bags]},
        'parameters': {n: {'value': res.values[n], 'uncertainty': clean(res.uncertainty[n]),
                           'unit': ident.unit_of(n), 'start': start_vals[n]}
                       for n in res.names},
        'identifiability': res.verdicts,
        'correlation': {'names': res.names,
                        'matrix': [[round(float(x), 4) for x in row] for row in res.correlation]},
        'fixed': res.fixed,
        'fit': {'replays': res.nfev, 'wall_time_s': res.wall_time, 'message': res.message,
                'kappa': res.kappa, 'lead_periods': lead, 'window_s': window,
                'control_period_s': res.train.dt,
                'command_source': res.train.rec.command_source,
                'replay': 'exact' if res.train.exact else 'grid'},
    }
    try:
        Path(args.out).write_text(plant_yaml(res, args.train), encoding='utf-8')
        Path(args.json).write_text(json.dumps(report, indent=2, allow_nan=False) + '\n',
                                   encoding='utf-8')
        if args.html:
            images = make_figures(runs)
            images['correlation'] = _correlation_figure(res.names, res.correlation)
            Path(args.html).write_text(make_report(report, images), encoding='utf-8')
    except OSError as err:
        return _fail(f'cannot write output: {err}')
    if not args.quiet:
        line = (f'{PROG}: train RMS {res.rms_error:.3g} N (start model '
                f'{res.nominal_rms_error:.3g} N)')
        if count:
            line += (f', validation RMS {report["validation"]["rms_error"]:.3g} N (start model '
                     f'{report["validation"]["nominal_rms_error"]:.3g} N)')
        print(line)
    return 0


if __name__ == '__main__':
    sys.exit(main())
