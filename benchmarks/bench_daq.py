"""DAQ bridge rate: controller -> daq_bridge -> Modbus TCP -> virtual_io, closed loop.

At 250, 500 and 1000 Hz with 0, 1 and 2 ms module latency (5 s each, after the loop tracks a 40 N
setpoint).

Prints per case the achieved sample rate of the bridge, the missed periods, the mean exchange time
and the tracking mean |e| of the published force against the setpoint. Run from a sourced
workspace: ``python benchmarks/bench_daq.py [--seconds 5]``. Processes run on a private domain,
loopback only.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests'))

import ros_helpers as rh  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=5.0)
    ap.add_argument('--rates', type=float, nargs='+', default=[250.0, 500.0, 1000.0])
    ap.add_argument('--latencies', type=float, nargs='+', default=[0.0, 0.001, 0.002])
    ap.add_argument('--bridge-executor', default='events', choices=('events', 'single'),
                    help="daq_bridge's executor (default %(default)s)")
    ap.add_argument('--io-process', default='true', choices=('true', 'false', 'both'),
                    help="daq_bridge's io_process: its Modbus loop in a child process (true, the "
                         'default), in a thread (false), or both, case by case in one run')
    args = ap.parse_args(argv)
    modes = ['true', 'false'] if args.io_process == 'both' else [args.io_process]

    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from flap_force_common import ros as rc
    from flap_force_msgs.msg import ForceSetpoint
    from flap_force_sim.modbus_io import free_port

    domain = 1 + (os.getpid() * 7) % 100
    ctx = rh.make_context(domain)
    node = Node('bench_daq', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    force, diag = [], {}
    node.create_subscription(WrenchStamped, 'force', lambda m: force.append(
        (time.monotonic(), m.wrench.force.z)), rc.SENSOR_QOS)

    def on_diag(msg):
        for st in msg.status:
            diag[st.name] = {k.key: k.value for k in st.values}
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, rc.DIAGNOSTICS_QOS)
    pub = node.create_publisher(ForceSetpoint, 'force_setpoint', rc.SETPOINT_QOS)

    def spin(seconds, until=None):
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            if until is not None and until():
                return True
            ex.spin_once(timeout_sec=0.02)
        return until() if until else True

    print(f'{"io_process":>10} {"rate Hz":>8} {"latency ms":>10} {"achieved Hz":>11} '
          f'{"missed":>7} {"exchange us":>11} {"mean |e| N":>10}  link faults in the window')
    for rate, mode in [(r, m) for r in args.rates for m in modes]:
        diag.clear()   # statuses of the previous case's processes must not count for this one
        port = free_port()
        procs = [rh.start('flap_force_sim', 'virtual_io', domain,
                          ['--ros-args', '-p', f'port:={port}', '-p', 'latency:=0.0'],
                          stdout=open(os.devnull, 'w')),
                 rh.start('flap_force_sim', 'daq_bridge', domain,
                          ['--executor', args.bridge_executor, '--ros-args', '-p',
                           f'port:={port}', '-p', f'rate:={rate}', '-p', f'io_process:={mode}'],
                          stdout=open(os.devnull, 'w')),
                 rh.start('flap_force_control', 'controller', domain,
                          ['--ros-args', '-p', f'rate:={rate}'], stdout=open(os.devnull, 'w'))]
        try:
            client = AsyncParameterClient(node, 'virtual_io')
            client.wait_for_services(timeout_sec=20.0)
            spin(20.0, lambda: len(force) > 20)
            sp = ForceSetpoint()
            sp.force = 40.0
            sp.curvature_radius = math.inf
            pub.publish(sp)
            spin(20.0, lambda: diag.get('controller: force loop', {}).get('mode') == 'track')
            for lat in args.latencies:
                fut = client.set_parameters([Parameter('latency', value=float(lat))])
                spin(5.0, fut.done)
                spin(1.0)
                spin(3.0, lambda: 'daq_bridge: timing' in diag)
                d0 = dict(diag.get('daq_bridge: timing', {}))
                l0 = dict(diag.get('daq_bridge: link', {}))
                t0 = time.monotonic()
                spin(args.seconds)
                t1 = time.monotonic()
                spin(1.2)   # the next timing status covers the window
                d1 = diag.get('daq_bridge: timing', {})
                l1 = diag.get('daq_bridge: link', {})
                faults = {k[6:]: int(v) - int(l0.get(k, 0)) for k, v in l1.items()
                          if k.startswith('count_') and int(v) != int(l0.get(k, 0))}
                faults['reconnects'] = int(l1.get('reconnects', 0)) - int(l0.get('reconnects', 0))
                n = int(d1.get('exchanges', 0)) - int(d0.get('exchanges', 0))
                missed = int(d1.get('missed_periods', 0)) - int(d0.get('missed_periods', 0))
                span = args.seconds + 1.2 + (time.monotonic() - t1 - 1.2)
                err = [abs(f - 40.0) for t, f in force if t0 <= t <= t1]
                mae = sum(err) / len(err) if err else math.nan
                print(f'{mode:>10} {rate:8.0f} {lat * 1e3:10.1f} {n / span:11.0f} {missed:7d} '
                      f'{float(d1.get("exchange_mean_us", "nan")):11.0f} {mae:10.3f}  '
                      + ' '.join(f'{k} {v}' for k, v in faults.items()),
                      flush=True)
        finally:
            for p in reversed(procs):
                rh.stop(p)
    ex.shutdown()
    node.destroy_node()
    ctx.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
