"""The survivor's gap after its peer is SIGKILLed: plant_sim after the controller, and the mirror.

Starts the installed ``plant_sim`` and ``controller`` (AFSMC) on a private ROS domain, loopback
only (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), with their output in log files (not a pipe
nobody reads); an observer node in this process publishes a 60 N setpoint (reliable, transient
local, as the tests do) and records the survivor's stream. Once the loop tracks, the victim is
SIGKILLed and the survivor is watched for ``--window`` seconds. Per repetition it prints

- ``gap``: the largest gap between consecutive header stamps of the survivor's stream as the
  observer received it (plant_sim: ``force``; controller: ``valve_command``), over the window
  from 0.5 s before the kill [ms], and the number of messages received in it;
- ``own``: the survivor's own counters on ``/diagnostics`` from the last report before the kill
  to the last one in the window (plant_sim's timing status: ``overruns``, ``late_ticks``; the
  controller's force loop: ``overruns``, ``max_period_s``), which do not depend on the observer
  receiving every best-effort sample;
- ``safe``: the survivor's safe state after the kill, measured on the survivor's own stamps:
  plant_sim's command timeout (diagnostics stamp minus the last valve_command's stamp, and its
  ``command_age``), the controller's first safe command minus the last force stamp.

``--dump``: within ``--dump-for`` s of the kill, whenever the survivor's stream has been silent for
0.2 s at the observer, ``py-spy dump --native`` of the survivor (all Python threads) and the
state of all its threads from /proc, every ``--dump-every`` s while the silence lasts; per dump it
prints what the main thread (the executor) and any busy thread were doing. A dump stops the
process while it runs (0.1-0.2 s), so the gap of those repetitions is longer than the stall.

``--transport udp`` runs the nodes with ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``, ``--transport
udp-subnet`` adds ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``: under LOCALHOST (this suite's setting)
rmw_fastrtps installs its own shared-memory and UDPv4 transports, so the variable has no effect;
each line says whether the survivor runs Fast DDS shared-memory threads (``dds.shm.*``).
``--env NAME=VALUE`` passes any other setting to the nodes (e.g.
``RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS``).
``--executor single`` runs the nodes with rclpy's SingleThreadedExecutor instead of the
EventsExecutor.

Usage (after ``source ros2_ws/env.sh``)::

    python benchmarks/kill_stall.py --victim controller -n 10
    python benchmarks/kill_stall.py --victim plant_sim -n 10 --transport udp
    python benchmarks/kill_stall.py --victim controller -n 3 --dump
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests'))
import ros_helpers  # noqa: E402

SETPOINT = 60.0
PKG = {'plant_sim': 'flap_force_sim', 'controller': 'flap_force_control',
       'daq_bridge': 'flap_force_sim', 'virtual_io': 'flap_force_sim'}


def pyspy() -> str:
    """Path of py-spy (the venv's, else /tmp/pyspy/bin/py-spy)."""
    found = shutil.which('py-spy')
    if found:
        return found
    alt = Path('/tmp/pyspy/bin/py-spy')
    if alt.exists():
        return str(alt)
    raise SystemExit('kill_stall: py-spy not found (pip install --target /tmp/pyspy py-spy)')


class Observer:
    """Test-side node: setpoint publisher and recorder of force, valve_command and /diagnostics."""

    def __init__(self, ctx):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        from flap_force_common import ros as rc
        from flap_force_msgs.msg import ForceSetpoint, ValveCommand

        self.rc = rc
        self.node = Node('kill_stall_observer', context=ctx)
        self.force, self.cmd, self.diag, self.applied, self.module = [], [], [], [], []
        n = self.node
        n.create_subscription(ValveCommand, 'valve_applied', self._on_applied, rc.SENSOR_QOS)
        n.create_subscription(WrenchStamped, 'force', self._on_force, rc.SENSOR_QOS)
        n.create_subscription(ValveCommand, 'valve_command', self._on_cmd, rc.SENSOR_QOS)
        n.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, rc.DIAGNOSTICS_QOS)
        self.sp_pub = n.create_publisher(ForceSetpoint, 'force_setpoint', rc.SETPOINT_QOS)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(n)

    def _on_force(self, m):
        self.force.append((self.rc.stamp_to_sec(m.header.stamp), time.time()))

    def _on_cmd(self, m):
        self.cmd.append((self.rc.stamp_to_sec(m.header.stamp), time.time(), bool(m.safe_state),
                         m.fault))

    def _on_applied(self, m):
        self.applied.append((self.rc.stamp_to_sec(m.header.stamp), time.time(),
                             bool(m.safe_state), m.fault))

    def _on_diag(self, arr):
        t = self.rc.stamp_to_sec(arr.header.stamp)
        for s in arr.status:
            vals = {kv.key: kv.value for kv in s.values}
            self.diag.append((t, s.name, s.message, vals))
            if s.name == 'virtual_io: module':
                self.module.append((t, time.time(), float(vals['output_voltage']),
                                    int(vals['watchdog_expiries']),
                                    float(vals.get('output_since', 'nan'))))

    def setpoint(self, force):
        self.sp_pub.publish(ros_helpers.flat_setpoint(self.node, force))

    def engage(self, stream, settle):
        """Publish the setpoint and wait until the loop is engaged; False if it never is.

        Engaged: the last 200 rows of ``stream`` (the safe flag third) not safe, within 40 s;
        then ``settle`` s more.
        """
        self.setpoint(SETPOINT)

        def tracking():
            recent = stream[-200:]
            return len(recent) == 200 and not any(r[2] for r in recent)

        if not self.spin(40.0, tracking):
            return False
        self.spin(settle)
        return True

    def spin(self, seconds, predicate=None):
        return ros_helpers.spin_until(self.ex, predicate or (lambda: False), seconds)

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()


def start(name, domain_id, env, logdir, rep, executor, ros_args=(), exe=''):
    """Start an installed node (or ``exe`` instead of it) with its output in a log file."""
    log = open(Path(logdir) / f'{rep:02d}_{name}.log', 'w')
    args = ['--executor', executor] if executor != 'events' and name != 'virtual_io' else []
    if ros_args:
        args += ['--ros-args', *ros_args]
    if exe:
        return subprocess.Popen([exe, *args], env=env, stdout=log, stderr=subprocess.STDOUT), log
    return ros_helpers.start(PKG[name], name, domain_id, args=args, env=env, stdout=log,
                             stderr=subprocess.STDOUT), log


def task_states(pid):
    """``[(tid, name, state, wchan)]`` of every thread of ``pid`` from /proc (no ptrace)."""
    rows = []
    for task in sorted(Path(f'/proc/{pid}/task').iterdir(), key=lambda p: int(p.name)):
        try:
            name = (task / 'comm').read_text().strip()
            state = (task / 'stat').read_text().rsplit(')', 1)[1].split()[0]
            wchan = (task / 'wchan').read_text().strip()
        except OSError:
            continue
        rows.append((int(task.name), name, state, wchan))
    return rows


def dump_loop(pid, last_rx, t_end, every, out, trigger=0.2):
    """While the survivor's stream is silent for more than ``trigger`` s, dump it every ``every`` s.

    ``last_rx()`` is the observer's receive time of the survivor's latest message; the dump is
    ``py-spy dump --native`` (all Python threads) plus the state of every thread from /proc.
    """
    exe = pyspy()
    while time.time() < t_end:
        if time.time() - last_rx() < trigger:
            time.sleep(0.01)
            continue
        t0 = time.time()
        tasks = task_states(pid)
        r = subprocess.run([exe, 'dump', '--pid', str(pid), '--native'], capture_output=True,
                           text=True, timeout=10)
        procs = '\n'.join(f'  task {tid} {name:<16} {state} {wchan}' for tid, name, state, wchan
                          in tasks if state != 'S' or wchan not in ('', '0'))
        out.append((t0, time.time(), r.stdout + r.stderr + '\nthreads not idle (/proc):\n' + procs))
        time.sleep(max(0.0, every - (time.time() - t0)))


def threads_of(text):
    """Split a py-spy dump into ``[(thread header, [frames])]``."""
    threads, cur = [], None
    for line in text.splitlines():
        if line.startswith('Thread '):
            cur = (line.strip(), [])
            threads.append(cur)
        elif cur is not None and line.startswith('    '):
            cur[1].append(line.strip())
    return threads


def summarise_dump(text, depth=12):
    """Return the main and busy Python threads' top frames and the /proc thread states."""
    lines = []
    for head, frames in threads_of(text):
        if 'MainThread' in head or '(idle)' not in head:
            lines.append(f'    {head}')
            named = [f for f in frames if not f.startswith('0x')]
            lines.extend(f'      {f}' for f in named[:depth])
    tail = text.split('threads not idle (/proc):', 1)
    if len(tail) == 2:
        lines.append('    threads not idle (/proc):' + tail[1].rstrip())
    return '\n'.join(lines)


def max_gap(stamps, t_lo, t_hi):
    s = np.sort(np.array([t for t in stamps if t_lo <= t <= t_hi]))
    if s.size < 2:
        return float('nan'), int(s.size), float('nan')
    d = np.diff(s)
    i = int(np.argmax(d))
    return float(d[i]), int(s.size), float(s[i])


def last_before(diag, name_end, t):
    rows = [d for d in diag if d[1].endswith(name_end) and d[0] <= t]
    return rows[-1] if rows else None


def one_run(rep, args, domain_id, env, logdir, ctx):
    survivor = 'plant_sim' if args.victim == 'controller' else 'controller'
    procs, logs = {}, []
    for name in ('plant_sim', 'controller'):
        procs[name], log = start(name, domain_id, env, logdir, rep, args.executor)
        logs.append(log)
    ob = Observer(ctx)
    res = {'rep': rep}
    try:
        if not ob.engage(ob.cmd, args.settle):
            res['error'] = 'the loop did not engage within 40 s'
            return res
        pid = procs[survivor].pid
        res['shm'] = any(name.startswith('dds.shm') for _, name, _, _ in task_states(pid))
        dumps = []
        t_kill = time.time()
        dumper = None
        if args.dump:
            stream = ob.force if survivor == 'plant_sim' else ob.cmd
            dumper = threading.Thread(target=dump_loop,
                                      args=(pid, lambda: stream[-1][1] if stream else t_kill,
                                            t_kill + args.dump_for, args.dump_every, dumps))
        procs[args.victim].send_signal(signal.SIGKILL)
        if dumper is not None:
            dumper.start()
        procs[args.victim].wait(timeout=10)
        ob.spin(args.window)
        if dumper is not None:
            dumper.join()
        res['alive'] = procs[survivor].poll() is None
        res['t_kill'] = t_kill
        lo, hi = t_kill - 0.5, t_kill + args.window
        if survivor == 'plant_sim':
            stream = [f[0] for f in ob.force]
            timing = ': timing'
            keys = ('overruns', 'late_ticks', 'dropped_time')
        else:
            stream = [c[0] for c in ob.cmd]
            timing = ': force loop'
            keys = ('overruns', 'late_commands', 'max_period_s')
        res['gap'], res['n'], res['gap_at'] = max_gap(stream, lo, hi)
        before = last_before(ob.diag, timing, t_kill)
        after = last_before(ob.diag, timing, hi)
        in_win = [d for d in ob.diag if d[1].endswith(timing) and t_kill < d[0] <= hi]
        res['own'] = {}
        for k in keys:
            try:
                if k == 'max_period_s':  # reset at each report: the largest after the kill
                    res['own'][k] = max(float(d[3][k]) for d in in_win) if in_win else np.nan
                else:
                    res['own'][k] = float(after[3][k]) - float(before[3][k])
            except (TypeError, KeyError, ValueError):
                res['own'][k] = float('nan')
        if survivor == 'plant_sim':
            last_cmd = max((c[0] for c in ob.cmd if c[0] <= t_kill + 0.5), default=np.nan)
            to = [d for d in ob.diag if d[1].endswith(': valve') and d[0] > t_kill - 0.5
                  and d[3].get('state') == 'timeout']
            res['safe'] = (to[0][0] - last_cmd) if to else float('nan')
            res['command_age'] = float(to[0][3]['command_age']) if to else float('nan')
            # what the simulated valve held on the simulation's clock (plant time)
            res['held'] = float(to[0][3].get('held_plant_time', 'nan')) if to else float('nan')
        else:
            last_force = max((f[0] for f in ob.force if f[0] <= t_kill + 0.5), default=np.nan)
            safe = [c for c in ob.cmd if c[0] > last_force and c[2]]
            res['safe'] = (safe[0][0] - last_force) if safe else float('nan')
        res['dumps'] = dumps
        return res
    finally:
        ob.close()
        for p in procs.values():
            if p.poll() is None:
                ros_helpers.stop(p)
        for log in logs:
            log.close()


def one_bridge_run(rep, args, domain_id, env, logdir, ctx):
    """virtual_io + daq_bridge + controller; the controller is killed; both survivors watched."""
    from flap_force_sim.modbus_io import free_port

    port = free_port()
    procs, logs = {}, []
    for name, ros_args in (('virtual_io', [f'port:={port}', 'latency:=0.0005',
                                           'diagnostics_period:=0.05']),
                           ('daq_bridge', [f'port:={port}', 'rate:=500.0']),
                           ('controller', ['rate:=500.0'])):
        pairs = [x for a in ros_args for x in ('-p', a)]
        exe = args.bridge_exe if name == 'daq_bridge' else ''
        procs[name], log = start(name, domain_id, env, logdir, rep, args.executor, pairs, exe)
        logs.append(log)
    ob = Observer(ctx)
    res = {'rep': rep}
    try:
        if not ob.engage(ob.applied, args.settle):
            res['error'] = 'the loop did not engage within 40 s'
            return res
        dumps = {'daq_bridge': [], 'virtual_io': []}
        streams = {'daq_bridge': ob.applied, 'virtual_io': ob.module}
        t_kill = time.time()
        dumpers = []
        if args.dump:
            for name in dumps:
                st = streams[name]
                dumpers.append(threading.Thread(
                    target=dump_loop, args=(procs[name].pid,
                                            lambda st=st: st[-1][1] if st else t_kill,
                                            t_kill + args.dump_for, args.dump_every,
                                            dumps[name])))
        procs['controller'].send_signal(signal.SIGKILL)
        for d in dumpers:
            d.start()
        procs['controller'].wait(timeout=10)
        ob.spin(args.window)
        for d in dumpers:
            d.join()
        res['t_kill'] = t_kill
        res['alive'] = all(procs[n].poll() is None for n in dumps)
        lo, hi = t_kill - 0.5, t_kill + args.window
        last_cmd = max((c[0] for c in ob.cmd if c[0] <= t_kill + 0.5), default=np.nan)
        res['bridge_gap'], _, at = max_gap([a[0] for a in ob.applied], lo, hi)
        res['bridge_gap_at'] = at - t_kill
        res['bridge_rx_gap'], _, _ = max_gap([a[1] for a in ob.applied], lo, hi)
        res['module_gap'], _, at = max_gap([m[0] for m in ob.module], lo, hi)
        res['module_gap_at'] = at - t_kill
        safe = [a for a in ob.applied if a[0] > last_cmd and a[2]]
        res['safe'] = (safe[0][0] - last_cmd) if safe else float('nan')
        zero = [m for m in ob.module if m[0] > last_cmd and m[2] == 0.0]
        res['output_zero'] = (zero[0][0] - last_cmd) if zero else float('nan')
        # the module's own record of when its output went to 0 V (virtual_io's output_since)
        res['output_zero_at'] = (zero[-1][4] - last_cmd) if zero else float('nan')
        before = [m for m in ob.module if m[0] <= last_cmd]
        res['expiries'] = (zero[0][3] - before[-1][3]) if zero and before else -1
        res['dumps'] = [(name, d) for name, ds in dumps.items() for d in ds]
        return res
    finally:
        ob.close()
        for p in procs.values():
            if p.poll() is None:
                ros_helpers.stop(p)
        for log in logs:
            log.close()


def report_bridge(res):
    if 'error' in res:
        return f'{res["rep"]:>3}  {res["error"]}'
    return (f'{res["rep"]:>3}  bridge: largest valve_applied gap {1e3 * res["bridge_gap"]:7.1f} ms '
            f'at kill{res["bridge_gap_at"]:+.3f} s (received {1e3 * res["bridge_rx_gap"]:.0f} ms), '
            f'safe write {1e3 * res["safe"]:7.1f} ms after '
            f'the last command; virtual_io: largest report gap {1e3 * res["module_gap"]:6.1f} ms '
            f'at kill{res["module_gap_at"]:+.3f} s, output 0 V reported '
            f'{1e3 * res["output_zero"]:7.1f} ms after it (0 V since '
            f'{1e3 * res["output_zero_at"]:7.1f} ms by the module), watchdog expiries '
            f'{res["expiries"]}; '
            f'alive {res["alive"]}')


def report(res, survivor, dumping):
    if 'error' in res:
        return f'{res["rep"]:>3}  {res["error"]}'
    own = ', '.join(f'{k} {v:g}' for k, v in res['own'].items())
    extra = (f', command_age {res["command_age"]:.3f} s, held {1e3 * res["held"]:.1f} ms of '
             f'plant time' if 'command_age' in res else '')
    at = res['gap_at'] - res['t_kill']
    line = (f'{res["rep"]:>3}  gap {1e3 * res["gap"]:7.1f} ms at kill{at:+.3f} s'
            f' ({res["n"]} msgs)  own: {own}  safe {1e3 * res["safe"]:7.1f} ms{extra}'
            f'  survivor alive {res["alive"]}, SHM transport {"on" if res["shm"] else "off"}')
    if dumping:
        line += '  (dumped: timing disturbed by the dumps)'
    return line


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--cell', choices=('sim', 'bridge'), default='sim',
                    help='sim: plant_sim + controller; bridge: virtual_io + daq_bridge + '
                         'controller (the controller is the victim)')
    ap.add_argument('--bridge-exe', default='', metavar='PATH',
                    help='with --cell bridge: run this executable instead of the installed '
                         'daq_bridge (to try a change to it)')
    ap.add_argument('--victim', choices=('controller', 'plant_sim'), default='controller')
    ap.add_argument('-n', type=int, default=10, help='repetitions (default 10)')
    ap.add_argument('--window', type=float, default=4.0, help='seconds watched after the kill')
    ap.add_argument('--settle', type=float, default=1.5, help='seconds tracking before the kill')
    ap.add_argument('--transport', choices=('default', 'udp', 'udp-subnet'), default='default')
    ap.add_argument('--executor', choices=('events', 'single'), default='events')
    ap.add_argument('--dump', action='store_true', help='py-spy dumps of the survivor')
    ap.add_argument('--dump-every', type=float, default=0.1)
    ap.add_argument('--dump-for', type=float, default=4.0)
    ap.add_argument('--keep', default='', help='directory to keep the logs and dumps in')
    ap.add_argument('--domain', type=int, default=0, help='ROS domain id (default: derived)')
    ap.add_argument('--env', action='append', default=[], metavar='NAME=VALUE',
                    help='extra environment for the nodes (repeatable)')
    args = ap.parse_args(argv)

    domain_id = args.domain or (ros_helpers.unique_domain_id() + 100) % 230 + 1
    extra = {}
    if args.transport in ('udp', 'udp-subnet'):
        extra['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
    if args.transport == 'udp-subnet':
        extra['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
    for kv in args.env:
        k, _, v = kv.partition('=')
        extra[k] = v
    os.environ.update(extra)   # the observer too (its discovery range stays LOCALHOST)
    env = ros_helpers.ros_env(domain_id, **extra)
    logdir = args.keep or tempfile.mkdtemp(prefix='kill_stall_')
    Path(logdir).mkdir(parents=True, exist_ok=True)
    survivor = 'plant_sim' if args.victim == 'controller' else 'controller'
    if args.cell == 'bridge':
        args.victim, survivor = 'controller', 'daq_bridge and virtual_io'
    print(f'cell {args.cell}, victim {args.victim}, survivor {survivor}, transport '
          f'{args.transport}, executor {args.executor}, domain {domain_id}, load average '
          f'{os.getloadavg()}, extra env {extra or "-"}', flush=True)
    ctx = ros_helpers.make_context(domain_id)
    results = []
    try:
        for rep in range(args.n):
            if args.cell == 'bridge':
                res = one_bridge_run(rep, args, domain_id, env, logdir, ctx)
                print(report_bridge(res), flush=True)
            else:
                res = one_run(rep, args, domain_id, env, logdir, ctx)
                print(report(res, survivor, args.dump), flush=True)
            results.append(res)
            dumps = res.get('dumps', [])
            for i, item in enumerate(dumps):
                who, (t0, t1, text) = item if args.cell == 'bridge' else (survivor, item)
                dump_file = Path(logdir) / f'{rep:02d}_dump_{i:02d}_{who}.txt'
                dump_file.write_text(text)
                print(f'  dump {i} of {who} at kill+{t0 - res["t_kill"]:.3f} s '
                      f'(took {t1 - t0:.3f} s):')
                print(summarise_dump(text))
    finally:
        import rclpy
        rclpy.try_shutdown(context=ctx)
    ok = [r for r in results if 'error' not in r]
    if ok and args.cell == 'bridge':
        for key, what in (('safe', "the bridge's safe write"),
                          ('output_zero', 'output 0 V reported by the module'),
                          ('output_zero_at', "output 0 V by the module's own record")):
            v = np.array([r[key] for r in ok]) * 1e3
            print(f'{what} after the last command [ms] over {len(ok)} kills: min '
                  f'{np.nanmin(v):.1f}, median {np.nanmedian(v):.1f}, max {np.nanmax(v):.1f}; '
                  f'over 300 ms: {int(np.sum(v > 300))}')
    elif ok and not args.dump:
        gaps = np.array([r['gap'] for r in ok]) * 1e3
        safe = np.array([r['safe'] for r in ok]) * 1e3
        print(f'survivor gap [ms] over {len(ok)} runs: min {gaps.min():.1f}, median '
              f'{np.median(gaps):.1f}, max {gaps.max():.1f}; runs with a gap > 300 ms: '
              f'{int(np.sum(gaps > 300))}')
        print(f'safe state after the kill [ms]: min {np.nanmin(safe):.1f}, median '
              f'{np.nanmedian(safe):.1f}, max {np.nanmax(safe):.1f}')
        if 'held' in ok[0]:
            held = np.array([r['held'] for r in ok]) * 1e3
            print(f'plant time the last command acted for [ms]: min {np.nanmin(held):.1f}, '
                  f'median {np.nanmedian(held):.1f}, max {np.nanmax(held):.1f}')
        for k in ok[0]['own']:
            v = np.array([r['own'][k] for r in ok])
            print(f'survivor own {k}: {", ".join(f"{x:g}" for x in v)}')
    print(f'load average at the end {os.getloadavg()}; logs in {logdir}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
