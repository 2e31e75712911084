r"""The loop through a slow module: controller -> daq_bridge -> Modbus TCP -> virtual_io, at 40 N.

The three processes run at ``SCHED_FIFO`` 50 (``rt_priority``; time-shared where refused), the
bridge's Modbus loop in its child process, both the bridge and the controller at ``--rate`` (500 Hz
by default). For each controller setting (``default`` plus every ``--set``) a fresh chain holds a
40 N setpoint while the virtual module's response ``latency`` is stepped through ``--latencies``
(its ``jitter`` is ``min(latency, --jitter)``); per latency it prints the mean/max |e| [N] of
``--windows`` windows of ``--seconds``, the force samples per second the test's process received,
and what the controller reports on ``/diagnostics``: its sample-to-command latency p50, its
loop-delay estimate ``D`` (``loop_delay_ms``), the schedule's scale (``delay_scale``) and the
faults in the windows.

Usage (after ``source ros2_ws/env.sh``)::

    python benchmarks/bench_delay_chain.py --set "off=afsmc.delay_reference:=1.0"
    python benchmarks/bench_delay_chain.py --latencies 0.002 0.0045 0.006 --jitter 0.0015 \
        --set "off=afsmc.delay_reference:=1.0"

``--set name=p1:=v1,p2:=v2`` adds a setting (controller parameters). Loopback only, a ROS domain
of its own (``--domain``, default from the process id).
"""
import argparse
import math
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests'))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
import ros_helpers as rh  # noqa: E402


def _settings(specs):
    """``[(name, ['-p', 'k:=v', ...])]``: the default and each ``name=k:=v,k2:=v2``."""
    out = [('default', [])]
    for spec in specs:
        name, _, kv = spec.partition('=')
        out.append((name, [a for p in kv.split(',') if p for a in ('-p', p)]))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--latencies', type=float, nargs='+', default=[0.0005, 0.0015, 0.002, 0.003],
                    help='module response latencies [s] (default %(default)s)')
    ap.add_argument('--jitter', type=float, default=0.0002,
                    help='half-width of the uniform jitter [s], at most the latency')
    ap.add_argument('--windows', type=int, default=3)
    ap.add_argument('--seconds', type=float, default=2.0)
    ap.add_argument('--rate', type=float, default=500.0, help='bridge and controller rate [Hz]')
    ap.add_argument('--set', action='append', default=[], metavar='NAME=P:=V,...',
                    help='a controller setting to compare with the default')
    ap.add_argument('--domain', type=int, default=1 + (os.getpid() * 7) % 100)
    args = ap.parse_args(argv)

    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.qos import QoSProfile, QoSReliabilityPolicy

    from flap_force_common import ros as rc
    from flap_force_msgs.msg import ForceSetpoint
    from flap_force_sim.modbus_io import free_port

    ctx = rh.make_context(args.domain)
    node = Node('bench_delay_chain', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    force, diag = [], {}
    node.create_subscription(WrenchStamped, 'force', lambda m: force.append(
        (time.monotonic(), m.wrench.force.z)),
        QoSProfile(depth=2000, reliability=QoSReliabilityPolicy.BEST_EFFORT))

    def on_diag(msg):
        for st in msg.status:
            diag[st.name] = {k.key: k.value for k in st.values}
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, rc.DIAGNOSTICS_QOS)
    pub = node.create_publisher(ForceSetpoint, 'force_setpoint', rc.SETPOINT_QOS)

    def spin(seconds, until=lambda: False):   # until a predicate, or the whole time
        return rh.spin_until(ex, until, seconds)

    def loop(key, default='nan'):
        return float(diag.get('controller: force loop', {}).get(key, default))

    rt = rh.rt_args(rh.loop_rt_priority())
    quiet = {'stdout': subprocess.DEVNULL}
    for name, extra in _settings(args.set):
        diag.clear()
        force.clear()
        port = free_port()
        procs = [rh.start('flap_force_sim', 'virtual_io', args.domain,
                          ['--ros-args', '-p', f'port:={port}', '-p', 'latency:=0.0005', *rt],
                          **quiet),
                 rh.start('flap_force_sim', 'daq_bridge', args.domain,
                          ['--ros-args', '-p', f'port:={port}', '-p', f'rate:={args.rate}',
                           '-p', 'io_process:=true', *rt], **quiet),
                 rh.start('flap_force_control', 'controller', args.domain,
                          ['--ros-args', '-p', f'rate:={args.rate}', *rt, *extra], **quiet)]
        try:
            client = AsyncParameterClient(node, 'virtual_io')
            client.wait_for_services(timeout_sec=20.0)
            spin(20.0, lambda: len(force) > 20)
            pub.publish(rh.flat_setpoint(node, 40.0))
            spin(20.0, lambda: diag.get('controller: force loop', {}).get('mode') == 'track')
            spin(2.0)
            for lat in args.latencies:
                fut = client.set_parameters([Parameter('latency', value=float(lat)),
                                             Parameter('jitter', value=min(float(lat),
                                                                           args.jitter))])
                spin(5.0, fut.done)
                spin(1.0)
                f0 = loop('fault_count', 0)
                res = []
                for _ in range(args.windows):
                    t0 = time.monotonic()
                    spin(args.seconds)
                    err = [abs(f - 40.0) for t, f in force if t >= t0]
                    res.append((sum(err) / max(1, len(err)), max(err, default=math.nan),
                                len(err)))
                print(f'{name:14s} latency {lat * 1e3:4.1f} ms: mean/max |e| '
                      + ' '.join(f'{m:.2f}/{mx:.0f}' for m, mx, _ in res)
                      + f' N; samples/s {res[-1][2] / args.seconds:.0f}, latency p50 '
                      f"{loop('latency_p50_ms'):.2f} ms, D {loop('loop_delay_ms'):.2f} ms, scale "
                      f"{loop('delay_scale'):.2f}, faults {loop('fault_count', 0) - f0:.0f}",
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
