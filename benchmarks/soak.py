"""Soak run of the whole loop: memory and CPU of each process over minutes, controller latency.

Starts the installed ``plant_sim``, ``controller`` (AFSMC), ``setpoint_generator`` (sine 70 +- 30 N
at 0.5 Hz, ``at_end`` = loop), ``metrics`` and ``recorder`` (bag in a temporary directory, removed
afterwards) on a private ROS domain, loopback only, for ``--minutes``, and every ``--interval``
seconds samples

- RSS [MB] (``VmRSS`` of /proc/<pid>/status) and CPU [% of one core over the interval]
  (/proc/<pid>/stat) of each process,
- the controller's latency p99 [ms], late commands and overruns (its /diagnostics),
- plant_sim's late ticks and overruns, and its valve watchdog's trips (its /diagnostics),
- the tracking: mean |e| of the engaged ``controller_state`` samples over the interval [N].

Prints a table per sample and a verdict: a process's memory growth from the first sample (after
start-up and a 20 s warm-up) to the last must stay below ``--bound-mb`` (20 MB) or
``--bound-pct`` (10 %) of its first RSS, whichever is larger; every interval's mean |e| must stay
below ``--bound-error`` (1 N: the loop must not degrade with time); every process must still be
running.
Everything is stopped with SIGINT at the end. Exit status 0 when the verdict is PASS.

Usage (after ``source ros2_ws/env.sh``)::

    python benchmarks/soak.py [--minutes 10] [--interval 10]
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests'))
import ros_helpers  # noqa: E402

NAMES = ('plant_sim', 'controller', 'setpoint_generator', 'metrics', 'recorder')


def cpu_seconds(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as fh:
        fields = fh.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def rss_mb(pid: int) -> float:
    with open(f'/proc/{pid}/status') as fh:
        for line in fh:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    return float('nan')


def dir_mb(path: str) -> float:
    total = 0
    for root, _, files in os.walk(path):
        for f in files:
            try:
                total += os.path.getsize(os.path.join(root, f))
            except OSError:
                pass
    return total / 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--minutes', type=float, default=10.0)
    ap.add_argument('--interval', type=float, default=10.0)
    ap.add_argument('--warmup', type=float, default=20.0)
    ap.add_argument('--bound-mb', type=float, default=20.0)
    ap.add_argument('--bound-pct', type=float, default=10.0)
    ap.add_argument('--bound-error', type=float, default=1.0,
                    help='largest mean |e| of any interval after warm-up [N] (default '
                         '%(default)s): a slow drift of the law (such as the AFSMC adaptation '
                         'drift that a memory-only soak missed) fails the soak')
    ap.add_argument('--controller-param', action='append', default=[], metavar='NAME:=VALUE',
                    help='a controller parameter for the run (repeatable), e.g. '
                         'afsmc.observer_bandwidth:=61.0')
    args = ap.parse_args(argv)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    ctrl_args = [x for p in args.controller_param for x in ('-p', p)]

    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from flap_force_common import ros as rc
    from flap_force_msgs.msg import ControllerState

    domain = ros_helpers.unique_domain_id()
    tmp = tempfile.mkdtemp(prefix='soak_')
    spec = [('plant_sim', 'flap_force_sim', []),
            ('controller', 'flap_force_control', ctrl_args),
            ('setpoint_generator', 'flap_force_control',
             ['-p', 'mode:=sine', '-p', 'sine.preload:=70.0', '-p', 'sine.amplitude:=30.0',
              '-p', 'sine.frequency:=0.5', '-p', 'at_end:=loop']),
            ('metrics', 'flap_force_control', []),
            ('recorder', 'flap_force_control', ['-p', f'output:={tmp}/bag'])]
    print(f'# soak.py  {time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}; {os.cpu_count()} '
          f'cores, Python {sys.version.split()[0]}; {args.minutes:g} min, sample every '
          f'{args.interval:g} s after {args.warmup:g} s warm-up; domain {domain}; 1-min load '
          f'{os.getloadavg()[0]:.2f} at start'
          + (f'; controller {" ".join(args.controller_param)}' if args.controller_param else ''))
    logs = {n: open(os.path.join(tmp, f'{n}.log'), 'w') for n, _, _ in spec}
    procs = {n: ros_helpers.start(pkg, n, domain, ['--ros-args', *a], stdout=logs[n])
             for n, pkg, a in spec}
    ctx = ros_helpers.make_context(domain)
    node = Node('soak', context=ctx)
    diag = {}
    node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: [
        diag.__setitem__(s.name, {kv.key: kv.value for kv in s.values}) for s in m.status], 50)
    err = [0.0, 0]     # sum of |e| [N] and count of engaged controller_state samples

    def on_state(m):
        if not m.safe_state and m.error == m.error:
            err[0] += abs(m.error)
            err[1] += 1
    node.create_subscription(ControllerState, 'controller_state', on_state, rc.SENSOR_QOS)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    rows = []
    exits = {}
    try:
        engaged = ros_helpers.spin_until(ex, lambda: diag.get(
            'controller: force loop', {}).get('mode') in ('approach', 'ramp', 'track'), 60)
        if not engaged:
            print('# the loop did not engage within 60 s')
        ros_helpers.spin_until(ex, lambda: False, args.warmup)
        t_start = time.monotonic()
        c_prev = {n: cpu_seconds(p.pid) for n, p in procs.items()}
        t_prev = t_start
        head = ('| t [s] | ' + ' | '.join(f'RSS {n} [MB]' for n in NAMES) + ' | '
                + ' | '.join(f'CPU {n} [%]' for n in NAMES)
                + ' | ctrl p99 [ms] | ctrl late | ctrl overruns | plant late | plant overruns '
                  '| bag [MB] | mean abs e [N] |')
        print(head)
        print('| ' + ' | '.join(['---'] * (2 * len(NAMES) + 8)) + ' |')

        def sample(t_now):
            nonlocal c_prev, t_prev
            c = {n: cpu_seconds(p.pid) for n, p in procs.items()}
            row = {'t': t_now - t_start,
                   'rss': {n: rss_mb(p.pid) for n, p in procs.items()},
                   'cpu': {n: 100.0 * (c[n] - c_prev[n]) / (t_now - t_prev) if t_now > t_prev
                           else float('nan') for n in procs}}
            c_prev, t_prev = c, t_now
            fl = diag.get('controller: force loop', {})
            tm = diag.get('plant_sim: timing', {})
            row['p99'] = fl.get('latency_p99_ms', 'nan')
            row['late'] = fl.get('late_commands', '?')
            row['overruns'] = fl.get('overruns', '?')
            row['plant_late'] = tm.get('late_ticks', '?')
            row['plant_overruns'] = tm.get('overruns', '?')
            # plant_sim's valve watchdog trips (a false one would be a safe blip in the loop)
            row['plant_timeouts'] = diag.get('plant_sim: valve', {}).get('timeouts', '?')
            row['bag'] = dir_mb(tmp)
            row['mae'] = err[0] / err[1] if err[1] else float('nan')
            row['mae_n'] = err[1]
            err[0], err[1] = 0.0, 0
            rows.append(row)
            print(f"| {row['t']:.0f} | " + ' | '.join(f"{row['rss'][n]:.1f}" for n in NAMES)
                  + ' | ' + ' | '.join(f"{row['cpu'][n]:.0f}" for n in NAMES)
                  + f" | {float(row['p99']):.2f} | {row['late']} | {row['overruns']} | "
                  f"{row['plant_late']} | {row['plant_overruns']} | {row['bag']:.0f} | "
                  f"{row['mae']:.3f} |",
                  flush=True)

        err[0], err[1] = 0.0, 0
        sample(t_start)
        end = t_start + 60.0 * args.minutes
        next_t = t_start + args.interval
        while next_t <= end + 1e-6:
            ros_helpers.spin_until(ex, lambda: False, max(next_t - time.monotonic(), 0.0),
                                   step=0.05)
            dead = [n for n, p in procs.items() if p.poll() is not None]
            if dead:
                print(f'# process(es) ended during the soak: {dead}')
                break
            sample(time.monotonic())
            next_t += args.interval
    finally:
        for n in reversed(NAMES):
            p = procs[n]
            if p.poll() is not None:
                exits[n] = f'ended early ({p.returncode})'
                continue
            p.send_signal(signal.SIGINT)
        for n, p in procs.items():
            try:
                rc = p.wait(timeout=60)
            except Exception:  # noqa: BLE001 - a stop that hangs is a finding, end it
                p.kill()
                rc = 'killed after 60 s'
            exits.setdefault(n, rc)
            logs[n].close()
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
        tracebacks = [n for n in NAMES
                      if 'Traceback' in open(os.path.join(tmp, f'{n}.log')).read()]
        shutil.rmtree(tmp, ignore_errors=True)

    ok = bool(rows) and not any(v != 0 for v in exits.values()) and not tracebacks
    print(f'# exit status after SIGINT: {exits}; tracebacks in: {tracebacks or "none"}')
    if len(rows) < 2:
        print('# verdict: FAIL (fewer than two samples)')
        return 1
    first, last = rows[0], rows[-1]
    hours = (last['t'] - first['t']) / 3600.0
    print(f'# memory growth over {last["t"] - first["t"]:.0f} s (bound: < max({args.bound_mb:g} '
          f'MB, {args.bound_pct:g} % of the first RSS) per process):')
    for n in NAMES:
        g = last['rss'][n] - first['rss'][n]
        peak = max(r['rss'][n] for r in rows)
        bound = max(args.bound_mb, args.bound_pct / 100.0 * first['rss'][n])
        cpu = [r['cpu'][n] for r in rows[1:]]
        good = g < bound
        ok = ok and good
        print(f'#   {n:<18} {first["rss"][n]:7.1f} -> {last["rss"][n]:7.1f} MB (peak {peak:.1f}), '
              f'growth {g:+6.1f} MB ({g / hours if hours else float("nan"):+.1f} MB/h), bound '
              f'{bound:.1f} MB: {"ok" if good else "EXCEEDED"}; CPU mean '
              f'{sum(cpu) / len(cpu):.0f} %')
    maes = [r['mae'] for r in rows[1:]]
    worst = max(maes) if maes else float('nan')
    track_ok = bool(maes) and all(m == m for m in maes) and worst < args.bound_error
    ok = ok and track_ok
    print(f'# tracking: mean |e| per interval {maes[0]:.3f} (first) -> {maes[-1]:.3f} (last), '
          f'worst {worst:.3f} N over {len(maes)} intervals (bound {args.bound_error:g} N): '
          f'{"ok" if track_ok else "EXCEEDED"}' if maes else '# tracking: no interval measured')
    print(f'# controller latency p99 {first["p99"]} -> {last["p99"]} ms; late commands '
          f'{first["late"]} -> {last["late"]}, overruns {first["overruns"]} -> {last["overruns"]}; '
          f'plant late ticks {first["plant_late"]} -> {last["plant_late"]}, overruns '
          f'{first["plant_overruns"]} -> {last["plant_overruns"]}, valve watchdog trips '
          f'{first["plant_timeouts"]} -> {last["plant_timeouts"]}; 1-min load '
          f'{os.getloadavg()[0]:.2f} at end')
    print(f'# verdict: {"PASS" if ok else "FAIL"}')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
