"""``cell_demo``: the main job. The simulated cell polishes a sample blade path, with a report.

Starts, as separate processes and without launch (there is none on the PyPI wheels), the installed
executables ``plant_sim`` (flap_force_sim), ``controller`` (AFSMC by default),
``setpoint_generator`` (path
mode, the sample blade section shipped in the package) and ``metrics``, plus the ``recorder``, all
on one
private ROS domain with loopback-only discovery. It follows the run on ``/diagnostics`` until the
setpoint generator reports the path complete, stops every process with SIGINT (recorder last, so the
bag holds everything), analyses the bag with ``analyze_bag`` (the same metrics code as the metrics
node), and
prints a summary: mean |e|, RMS, max, chattering, safe-state events, with a plot of reference and
force.

Output (``--out``, default ``out/cell_demo``): ``bag/`` (rosbag2, mcap), ``summary.json``,
``report.html``, ``*.png`` and one ``<process>.log`` per process.

``--params-file NODE:FILE`` (repeatable) loads a ROS 2 parameter file into one node
(``--ros-args --params-file FILE`` for that process), e.g. ``controller:gains.yaml`` from
``tune_gains``. Per node the arguments come in this order, a later one winning: the demo's own
settings, the parameter files, ``--param`` values, and ``--controller`` when given (without it a
controller file's ``controller_type`` decides, else AFSMC).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

#: Start order; stop order is the reverse of STOP_ORDER below.
PROCESSES = [
    ('recorder', 'flap_force_control', 'recorder'),
    ('plant_sim', 'flap_force_sim', 'plant_sim'),
    ('metrics', 'flap_force_control', 'metrics'),
    ('controller', 'flap_force_control', 'controller'),
    ('setpoint_generator', 'flap_force_control', 'setpoint_generator'),
]
STOP_ORDER = ['setpoint_generator', 'controller', 'plant_sim', 'metrics', 'recorder']
#: ``--io virtual``: the cell's I/O over Modbus TCP, daq_bridge against virtual_io (the plant behind
#: a virtual analog I/O module on loopback) instead of plant_sim.
VIRTUAL_PROCESSES = [
    ('recorder', 'flap_force_control', 'recorder'),
    ('virtual_io', 'flap_force_sim', 'virtual_io'),
    ('daq_bridge', 'flap_force_sim', 'daq_bridge'),
    ('metrics', 'flap_force_control', 'metrics'),
    ('controller', 'flap_force_control', 'controller'),
    ('setpoint_generator', 'flap_force_control', 'setpoint_generator'),
]
VIRTUAL_STOP_ORDER = ['setpoint_generator', 'controller', 'daq_bridge', 'virtual_io', 'metrics',
                      'recorder']
#: Nodes ``--params-file NODE:FILE`` may name.
PARAMS_FILE_NODES = ('plant_sim', 'controller', 'setpoint_generator', 'metrics', 'recorder',
                     'daq_bridge', 'virtual_io')


def log(msg: str) -> None:
    print(f'[cell_demo] {msg}', file=sys.stderr, flush=True)


def find_executable(package: str, name: str) -> Path:
    """Find the installed console script ``lib/<package>/<name>`` (as ``ros2 run`` does)."""
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix(package)) / 'lib' / package / name
    if not path.exists():
        raise FileNotFoundError(f'{path} not found: is the workspace built (ros2_ws/bootstrap)?')
    return path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='cell_demo', description='Run the simulated polishing cell along a sample blade path '
        'and report the force tracking.')
    p.add_argument('--out', default='out/cell_demo', help='output folder (default %(default)s)')
    p.add_argument('--controller', default=None,
                   choices=('afsmc', 'pid', 'smc_sgn', 'smc_sat', 'adrc'),
                   help="control law (default: a controller --params-file's controller_type, "
                        'else afsmc)')
    p.add_argument('--path', default='', help='CNC path CSV (default: the sample blade section)')
    p.add_argument('--feed-override', type=float, default=1.0,
                   help='factor on the path feed (default %(default)s)')
    p.add_argument('--start-delay', type=float, default=2.0,
                   help="hold the path's first force this long before the path moves [s] "
                        '(default %(default)s)')
    p.add_argument('--rate', type=float, default=None,
                   help="sensor and control rate [Hz] (default: the nodes' defaults)")
    p.add_argument('--timeout', type=float, default=120.0,
                   help='give up after this many seconds (default %(default)s)')
    p.add_argument('--domain-id', type=int, default=None,
                   help='ROS domain id (default: one derived from the process id)')
    p.add_argument('--contact-patch', default='hertz', choices=('hertz', 'point'),
                   help="the simulated contact along the path (plant_sim's, or virtual_io's "
                   "with --io virtual): hertz = the path's curvature averaged over the wheel's "
                   "Hertz contact patch (the node gets the path file); point = the curvature at "
                   'the contact point (default %(default)s)')
    p.add_argument('--rt-priority', type=int, default=0, metavar='N',
                   help='SCHED_FIFO priority (1-98) of the loop: controller, plant_sim or '
                        "daq_bridge (both of its processes) and virtual_io's module (their "
                        'rt_priority parameter); setpoint_generator, metrics and recorder stay '
                        'time-shared. 0: all time-shared. Refused without the right '
                        '(CAP_SYS_NICE or an rtprio limit), each node says so and runs on '
                        '(default %(default)s)')
    p.add_argument('--io', default='sim', choices=('sim', 'virtual'),
                   help='plant side: sim = plant_sim; virtual = daq_bridge over Modbus TCP to '
                        'virtual_io on loopback (default %(default)s)')
    p.add_argument('--param', action='append', default=[], metavar='NODE:NAME:=VALUE',
                   help='extra parameter for one node, e.g. controller:afsmc.r1:=1e5 (repeatable)')
    p.add_argument('--params-file', action='append', default=[], metavar='NODE:FILE',
                   dest='params_files',
                   help='load a ROS 2 parameter file into one node, e.g. controller:gains.yaml '
                        '(tune_gains --out); NODE one of ' + ', '.join(PARAMS_FILE_NODES)
                        + ' (repeatable; later files win)')
    return p


def parse_params_files(items: list[str], io: str = 'sim') -> dict[str, list[Path]]:
    """Check ``--params-file NODE:FILE`` items: ``{node: [file, ...]}`` in the order given.

    Raises
    ------
    ValueError
        One line: an item without ``NODE:``, an unknown node, a node this run does not start
        (``daq_bridge``/``virtual_io`` need ``--io virtual``, ``plant_sim`` is not started with it),
        a missing file, or a file that is not a ROS 2 parameter file (no ``ros__parameters``).
    """
    import yaml

    started = {n for n, _, _ in (VIRTUAL_PROCESSES if io == 'virtual' else PROCESSES)}
    out: dict[str, list[Path]] = {}
    for item in items:
        node, sep, file = item.partition(':')
        if not sep or not node or not file:
            raise ValueError(f'--params-file {item!r}: expected NODE:FILE, e.g. '
                             'controller:gains.yaml')
        if node not in PARAMS_FILE_NODES:
            raise ValueError(f'--params-file {item!r}: unknown node {node!r}; one of '
                             + ', '.join(PARAMS_FILE_NODES))
        if node not in started:
            raise ValueError(f'--params-file {item!r}: {node} is not started with --io {io}')
        path = Path(file).expanduser().resolve()
        if not path.is_file():
            raise ValueError(f'--params-file {item!r}: {file}: no such file')
        try:
            data = yaml.safe_load(path.read_text(encoding='utf-8'))
        except (yaml.YAMLError, UnicodeDecodeError, OSError) as exc:
            raise ValueError(f'--params-file {item!r}: {file}: not readable YAML: '
                             + ' '.join(str(exc).split())) from None
        if not isinstance(data, dict) or not data or not all(
                isinstance(v, dict) and 'ros__parameters' in v for v in data.values()):
            hint = (' (a plant model file goes in as --param plant_sim:params_file:=FILE)'
                    if node == 'plant_sim' else '')
            raise ValueError(f'--params-file {item!r}: {file}: not a ROS 2 parameter file '
                             f'(expected /**: ros__parameters: ...){hint}')
        out.setdefault(node, []).append(path)
    return out


def _file_controller(files: list[Path]) -> str | None:
    """``controller_type`` set by the last of the controller's parameter files, if any."""
    import yaml

    law = None
    for f in files:
        for section in yaml.safe_load(f.read_text(encoding='utf-8')).values():
            law = section['ros__parameters'].get('controller_type', law)
    return law


class Monitor:
    """In-process observer: progress and completion from /diagnostics."""

    def __init__(self, context):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node

        from flap_force_common import ros as rc

        self.node = Node('cell_demo_monitor', context=context)
        self.progress = 0.0
        self.path_complete = False
        self.controller = {}
        self.metrics = {}
        self.errors = []
        self.setpoint = None   # the setpoint generator's force, from its /diagnostics [N]
        self.generator = {}    # the setpoint generator's latest /diagnostics values
        self.controller_message = ''
        self.scheduling = {}   # node (and 'daq_bridge io') -> its scheduling, from /diagnostics
        self.recorder = {}     # the recorder's latest /diagnostics values
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag,
                                      rc.DIAGNOSTICS_QOS)

    def waiting_for_setpoint(self) -> bool:
        """Tell whether the controller has force samples and waits for the first setpoint."""
        return self.controller.get('mode') == 'wait' and 'setpoint' in self.controller_message

    def recorded(self, topic: str) -> int:
        """Messages of ``topic`` the recorder says it has received (0 before its first report)."""
        try:
            return int(self.recorder.get(f'received /{topic}', 0))
        except ValueError:
            return 0

    def _on_diag(self, msg):
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            name = st.name
            node = name.partition(':')[0]
            if 'scheduling' in values:
                self.scheduling[node] = values['scheduling']
            if 'io_scheduling' in values:
                self.scheduling[node + ' io'] = values['io_scheduling']
            if 'path_complete' in values:
                self.generator = values
                self.path_complete = values['path_complete'] == 'true'
                try:
                    self.setpoint = float(values.get('force', 'nan'))
                except ValueError:
                    pass
                try:
                    self.progress = float(values.get('progress', self.progress))
                except ValueError:
                    pass
            if name.startswith('controller'):
                self.controller = values
                self.controller_message = st.message
                if st.level == b'\x02':
                    self.errors.append(st.message)
            if name.startswith('metrics'):
                self.metrics = values
            if name.endswith(': recorder'):
                self.recorder = values


def _interrupt(signum, frame):
    """SIGTERM handler: stop the run as SIGINT does (KeyboardInterrupt in the main thread)."""
    raise KeyboardInterrupt(signal.Signals(signum).name)


def _param_args(node: str, extra: list[str]) -> list[str]:
    out = []
    for item in extra:
        target, _, assignment = item.partition(':')
        if not assignment or ':=' not in assignment:
            raise SystemExit(f'cell_demo: --param {item!r}: expected NODE:NAME:=VALUE')
        if target == node:
            out += ['-p', assignment]
    return out


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        params_files = parse_params_files(args.params_files, args.io)
    except ValueError as exc:
        print(f'cell_demo: {exc}', file=sys.stderr)
        return 2
    from flap_force_common.realtime import check_priority
    reason = check_priority(args.rt_priority)
    if reason:
        print(f'cell_demo: --rt-priority: {reason}', file=sys.stderr)
        return 2
    law = args.controller or _file_controller(params_files.get('controller', [])) or 'afsmc'
    out = Path(args.out).resolve()
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    domain = args.domain_id if args.domain_id is not None else 1 + os.getpid() % 100
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')

    from ament_index_python.packages import get_package_share_directory
    share = Path(get_package_share_directory('flap_force_control'))
    path_file = Path(args.path).resolve() if args.path else share / 'paths' / 'blade_section.csv'
    node_args = {
        'recorder': ['-p', f'output:={out / "bag"}'],
        # the contact feels the path's curvature over its patch (plant_sim_core: path_file,
        # contact_patch), or the setpoint's radius at a point
        'plant_sim': (['-p', f'path_file:={path_file}', '-p', 'contact_patch:=hertz']
                      if args.contact_patch == 'hertz' else []),
        'metrics': [],
        'controller': [] if args.controller else ['-p', 'controller_type:=afsmc'],
        # start_delay: the path's first force is held for a while before the path moves, so the
        # soft-touch approach and ramp (and DDS discovery of the new publisher) are over by then.
        'setpoint_generator': ['-p', 'mode:=path', '-p', f'path_file:={path_file}',
                               '-p', f'feed_override:={args.feed_override}',
                               '-p', f'start_delay:={args.start_delay}',
                               # controller, plant_sim or virtual_io (curvature) and recorder:
                               # the path clock starts when all three receive the setpoints
                               '-p', 'wait_for_subscribers:=3'],
    }
    if args.rt_priority:
        for n in ('plant_sim', 'controller'):
            node_args[n] += ['-p', f'rt_priority:={args.rt_priority}']

    if args.rate:
        node_args['plant_sim'] += ['-p', f'sensor_rate:={args.rate}']
        node_args['controller'] += ['-p', f'rate:={args.rate}']
    processes, stop_order = PROCESSES, STOP_ORDER
    if args.io == 'virtual':
        from flap_force_sim.modbus_io import free_port

        processes, stop_order = VIRTUAL_PROCESSES, VIRTUAL_STOP_ORDER
        port = free_port()
        # the module's contact feels the path's curvature as plant_sim's does (path_file,
        # contact_patch; 'point' there is the path's curvature at the contact point)
        node_args['virtual_io'] = ['-p', f'port:={port}', '-p', f'path_file:={path_file}',
                                   '-p', f'contact_patch:={args.contact_patch}']
        node_args['daq_bridge'] = ['-p', f'port:={port}']
        if args.rt_priority:
            for n in ('virtual_io', 'daq_bridge'):
                node_args[n] += ['-p', f'rt_priority:={args.rt_priority}']
        if args.rate:
            node_args['daq_bridge'] += ['-p', f'rate:={args.rate}']
        # virtual_io takes plant_sim's place among the setpoints' three subscribers

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    procs: dict[str, subprocess.Popen] = {}
    logs = {}
    # SIGTERM (a supervisor, systemd, a CI timeout) stops the run as Ctrl-C does: the nodes are
    # stopped in order and the bag recorded so far is analysed; without this the default action
    # ended this process at once and left its nodes running. Installed before rclpy.init, whose
    # own handler chains to it.
    signal.signal(signal.SIGTERM, _interrupt)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    monitor = Monitor(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(monitor.node)
    status = 0
    t_start = time.monotonic()
    try:
        log(f'domain {domain}; output {out}; path {path_file.name}; controller {law}'
            + ''.join(f'; {n} --params-file {f}' for n, fs in params_files.items() for f in fs)
            + ('; I/O: daq_bridge <-> virtual_io (Modbus TCP)' if args.io == 'virtual' else ''))
        for name, pkg, exe in processes:
            if name == 'setpoint_generator':
                # The path starts when the setpoint does: wait until the loop is ready for it
                # (the controller has force samples and waits for a setpoint), so the start-up
                # of the processes is not part of the run.
                deadline = time.monotonic() + 60.0
                while time.monotonic() < deadline and not monitor.waiting_for_setpoint():
                    executor.spin_once(timeout_sec=0.1)
                    if any(p.poll() is not None for p in procs.values()):
                        break
                log(f'loop ready after {time.monotonic() - t_start:.1f} s; starting the path')
            logs[name] = open(out / f'{name}.log', 'w')
            cmd = [str(find_executable(pkg, exe)), '--ros-args', *node_args[name]]
            for f in params_files.get(name, []):
                cmd += ['--params-file', str(f)]
            cmd += _param_args(name, args.param)
            if name == 'controller' and args.controller:
                cmd += ['-p', f'controller_type:={args.controller}']
            procs[name] = subprocess.Popen(cmd, env=env, stdout=logs[name],
                                           stderr=subprocess.STDOUT)
            if name == 'recorder':
                time.sleep(1.0)  # let it subscribe before the data starts
        # The loop holds the path's first force (start_delay) while it approaches and ramps.
        # A reliable subscriber that joins a running publisher can get its first samples only
        # after the writer's next heartbeat (up to ~3 s with Fast DDS defaults), so rather than
        # guess a delay: once the controller tracks the first setpoint and the recorder has
        # setpoints in the bag, restart the path (setting `mode` restarts the profile; the
        # generator's filter keeps its state). The recorder's own discovery of the generator can
        # lag far behind the generator's count of matched subscribers on a starved machine (a
        # loaded CI run: the first setpoint in the bag 15 s after the profile started, half way
        # along the path, so the record had no path at all).
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not (monitor.controller.get('mode') == 'track'
                                                   and monitor.recorded('force_setpoint') > 0):
            executor.spin_once(timeout_sec=0.1)
            if any(p.poll() is not None for p in procs.values()):
                break
        if monitor.recorded('force_setpoint') == 0:
            log('warning: the recorder reports no force_setpoint message yet; the record may '
                'miss the start of the path')
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient
        client = AsyncParameterClient(monitor.node, 'setpoint_generator')
        if client.wait_for_services(timeout_sec=10.0):
            fut = client.set_parameters([Parameter('mode', value='path')])
            t_end = time.monotonic() + 10.0
            while not fut.done() and time.monotonic() < t_end:
                executor.spin_once(timeout_sec=0.05)
        monitor.path_complete = False
        log(f'loop tracking after {time.monotonic() - t_start:.1f} s; path (re)started')
        last_report = 0.0
        while True:
            executor.spin_once(timeout_sec=0.1)
            now = time.monotonic() - t_start
            dead = [n for n, p in procs.items() if p.poll() is not None]
            if dead:
                log(f'process(es) {", ".join(dead)} exited early; see their logs in {out}')
                status = 1
                break
            if monitor.path_complete:
                log(f'path complete after {now:.1f} s; lifting off')
                # let the end-of-path lift-off finish, so the stop does not count as an error
                t_end = time.monotonic() + 6.0
                while time.monotonic() < t_end and not (
                        monitor.setpoint is not None and monitor.setpoint <= 0.5):
                    executor.spin_once(timeout_sec=0.05)
                t_end = time.monotonic() + 0.3
                while time.monotonic() < t_end:
                    executor.spin_once(timeout_sec=0.05)
                break
            if now > args.timeout:
                log(f'timeout after {args.timeout:.0f} s at {100 * monitor.progress:.0f} % '
                    'of the path')
                status = 1
                break
            if now - last_report >= 2.0:
                last_report = now
                mae = monitor.metrics.get('mean_abs_error', 'n/a')
                log(f'{now:5.1f} s  path {100 * monitor.progress:5.1f} %  mode '
                    f'{monitor.controller.get("mode", "?")}  window mean |e| {mae} N')
    except (KeyboardInterrupt, ExternalShutdownException) as exc:
        sigterm = exc.args == ('SIGTERM',)
        log('interrupted' + (' (SIGTERM)' if sigterm else ''))
        status = 143 if sigterm else 130   # 128 + the signal, as a shell reports it
    finally:
        for name in stop_order:
            p = procs.get(name)
            if p is None:
                continue
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    log(f'{name} did not stop on SIGINT; killing it')
                    p.kill()
                    p.wait()
                    status = status or 1
            if p.returncode not in (0, -signal.SIGINT, 130) and status == 0:
                log(f'{name} exited with {p.returncode}; see {out / (name + ".log")}')
                status = 1
        for f in logs.values():
            f.close()
        executor.shutdown()
        monitor.node.destroy_node()
        context.try_shutdown()

    bag = out / 'bag'
    if not bag.exists():
        log('no bag was written')
        return status or 1
    from flap_force_control.bagio import BagError

    from .analyze_bag import AnalysisOptions, analyze_bag, format_table, make_figures, make_report

    # the recorded setpoints are carried forward with their derivatives as the controller did
    hold_max = _controller_hold_max(args, params_files.get('controller', []))
    try:
        result = analyze_bag(bag, AnalysisOptions(setpoint_hold_max=hold_max))
    except BagError as exc:
        log(f'cannot analyse the run: {exc}; process logs are in {out}')
        return status or 1
    images = make_figures([result])
    for name, png in images.items():
        (out / (name if name.endswith('.png') else f'{name}.png')).write_bytes(png)
    (out / 'report.html').write_text(make_report([result], images))
    whole = result.metrics
    # The polishing itself: the path segment(s) of the run (the start segment holds the path's
    # first force while the loop approaches and ramps), analysed by the same code over that span.
    path_segs = [sg for sg in result.to_dict()['segments'] if sg['kind'] == 'path']
    m = whole
    if path_segs:
        t_a, t_b = path_segs[0]['t_start'], path_segs[-1]['t_end']
        m = analyze_bag(bag, AnalysisOptions(start=t_a, end=t_b,
                                             setpoint_hold_max=hold_max)).metrics
    faults = None
    try:
        faults = int(float(monitor.controller.get('fault_count', '')))
    except ValueError:
        pass

    def clean(d):
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in d.items()}
    path_quality = _path_quality(bag, path_file, args, params_files.get('setpoint_generator', []),
                                 t_a if path_segs else None, t_b if path_segs else None,
                                 hold_max)
    summary = {
        'controller': law,
        'params_files': {n: [str(f) for f in fs] for n, fs in params_files.items()},
        'path': str(path_file),
        'contact_patch': args.contact_patch,
        'duration_s': m.duration_s,
        'samples': m.samples,
        'mean_abs_error': m.mean_abs_error,
        'rms_error': m.rms_error,
        'max_abs_error': m.max_abs_error,
        'chattering_tv': m.chattering_tv,
        'chattering_hf_rms': m.chattering_hf_rms,
        'saturation_fraction': m.saturation_fraction,
        # the tracking errors are against the setpoint carried forward with its rate and
        # acceleration for at most this long [s], as the controller did (its setpoint_hold_max)
        'setpoint_hold_max': hold_max,
        # the force against the unshaped process target (strategy force in [f_min, f_max] at
        # each arc length, before the reference filter, its limits and the preview shaping)
        'process_error': clean(path_quality['process_error']),
        # the tracking error (against the published setpoint) over the same samples: the path
        # proper without the lift-off, as the offline harness (harness.simulate_path) reports it
        'tracking_error_on_path': clean(path_quality['tracking_error_on_path']),
        # the controller's own error (its controller_state: reference and measurement of each
        # step) over the same span, which gaps in the record cannot bias
        'controller_error_on_path': clean(path_quality['controller_error_on_path']),
        'shaping': path_quality['shaping'],
        'path_feasible': path_quality['path_feasible'],
        'feed_override': path_quality['feed_override'],
        'feed_override_needed': path_quality['feed_override_needed'],
        # what the generator itself said on /diagnostics at the end (same core function)
        'generator_feed_override_needed': _num(monitor.generator.get('feed_override_needed')),
        'whole_run': clean(whole.to_dict()),
        'safe_state_events': faults,
        # lift-offs the supervisor re-approached (no fault: sequenced like one, see supervisor)
        'contact_losses': _int(monitor.controller.get('contact_losses')),
        # the --rt-priority asked for and what each process of the loop reported it got
        'rt_priority': args.rt_priority,
        'scheduling': dict(sorted(monitor.scheduling.items())),
        'fault_messages': sorted(set(monitor.errors)) if faults else [],
        'completed': status == 0,
        'bag': str(bag),
    }
    (out / 'summary.json').write_text(json.dumps(clean(summary), indent=2) + '\n')
    print(format_table([result]))
    print()
    print(f'controller            {law}')
    print(f'path                  {path_file.name} ({m.duration_s:.1f} s along the path, '
          f'{m.samples} force samples)')
    print(f'mean |e|              {m.mean_abs_error:.3f} N   (whole run incl. approach: '
          f'{whole.mean_abs_error:.3f} N)')
    print(f'RMS error             {m.rms_error:.3f} N')
    print(f'max |e|               {m.max_abs_error:.3f} N')
    pe, te = path_quality['process_error'], path_quality['tracking_error_on_path']
    print(f'on the path proper    RMS {te["rms"]:.3f} N, max {te["max"]:.3f} N against the '
          'setpoint (without the lift-off)')
    ce = summary['controller_error_on_path']
    if ce['samples']:
        print(f'controller\'s own      RMS {ce["rms"]:.3f} N, max {ce["max"]:.3f} N, mean |e| '
              f'{ce["mean_abs"]:.3f} N over {ce["samples"]} of its states on the path')
    print(f'process error         RMS {pe["rms"]:.3f} N, max {pe["max"]:.3f} N, mean |e| '
          f'{pe["mean_abs"]:.3f} N (against the unshaped process target; shaping '
          f'{path_quality["shaping"]})')
    if path_quality['path_feasible'] is False:
        print(f'path feasible         no: the actuator follows it at feed override '
              f'{path_quality["feed_override_needed"]:.3g} or less')
    print(f'chattering            {m.chattering_tv:.1f} V/s total variation, '
          f'{m.chattering_hf_rms:.4f} V RMS above 10 Hz')
    print(f'safe-state events     {faults if faults is not None else "unknown"}'
          + (f" ({'; '.join(summary['fault_messages'])})" if summary['fault_messages'] else ''))
    losses = summary['contact_losses']
    print(f'contact losses        {losses if losses is not None else "unknown"} (lift-offs, '
          're-approached softly)')
    if args.rt_priority or any('refused' in v for v in summary['scheduling'].values()):
        print('scheduling            ' + '; '.join(f'{k} {v}' for k, v in
                                                   summary['scheduling'].items()))
    print(f'plots and report      {out}')
    return status


def _int(text):
    """Parse a diagnostics value as an int (None when absent or not a number)."""
    v = _num(text)
    return None if v is None else int(v)


def _num(text):
    """Parse a diagnostics value as a float (None when absent or not a number)."""
    try:
        v = float(text)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _generator_values(path_file: Path, args, files) -> dict:
    """Return the setpoint generator's parameter values of this run.

    Its defaults, then what the demo sets, its ``--params-file`` files and ``--param``
    overrides, in the order the node's command line applies them.
    """
    from flap_force_control.setpoint_runner import SPECS

    values = {s.name: s.default for s in SPECS}

    def put(name, value):
        if name in values:
            values[name] = (float(value) if isinstance(values[name], float)
                            and isinstance(value, int) and not isinstance(value, bool)
                            else value)
    for k, v in (('mode', 'path'), ('path_file', str(path_file)),
                 ('feed_override', args.feed_override), ('start_delay', args.start_delay)):
        put(k, v)
    _apply_overrides('setpoint_generator', files, args.param, put)
    return values


def _apply_overrides(node: str, files, params, put) -> None:
    """Call ``put(name, value)`` for what ``node``'s parameter files, then ``--param``, set."""
    import yaml

    for f in files:
        doc = yaml.safe_load(Path(f).read_text()) or {}
        for key, section in doc.items() if isinstance(doc, dict) else ():
            if key in ('/**', node, '/' + node) and isinstance(section, dict):
                for name, value in (section.get('ros__parameters') or {}).items():
                    put(name, value)
    for item in params:
        target, _, assignment = item.partition(':')
        name, _, text = assignment.partition(':=')
        if target == node:
            put(name, yaml.safe_load(text))


def _controller_hold_max(args, files) -> float:
    """Return the controller's ``setpoint_hold_max`` of this run [s].

    Its default, then its ``--params-file`` files and ``--param`` overrides: the analysis carries
    the recorded setpoints forward as long as the controller did (a value the controller would
    refuse falls back to the default).
    """
    from flap_force_control.supervisor import LoopConfig

    got = {'v': LoopConfig.setpoint_hold_max}

    def put(name, value):
        if name == 'setpoint_hold_max':
            got['v'] = value
    _apply_overrides('controller', files, args.param, put)
    try:
        v = float(got['v'])
    except (TypeError, ValueError):
        return LoopConfig.setpoint_hold_max
    return v if math.isfinite(v) and 0.0 <= v <= 1.0 else LoopConfig.setpoint_hold_max


def _path_quality(bag: Path, path_file: Path, args, files, t_a, t_b,
                  hold_max: float) -> dict:
    """Process error along the path span and the path's feasibility, from the recorded bag.

    The process target at each force sample is the unshaped target
    (:meth:`~flap_force_control.setpoint.PathSetpoint.target_force`) at the arc length of the
    latest setpoint (zero-order: a position), computed by
    :func:`~flap_force_control.metrics.process_error_from_arc_length` (the metrics core) with the
    generator's own parameters (:func:`_generator_values`). The tracking error over the same
    samples is against the setpoint carried forward with its derivatives for at most
    ``hold_max`` [s] (:func:`~flap_force_control.metrics.hold_setpoint`), as the controller and
    the offline harness carry it.
    """
    import numpy as np

    from flap_force_control.bagio import find_topic, open_reader
    from flap_force_control.metrics import (
        ProcessErrorResult,
        hold_setpoint,
        process_error,
        process_error_from_arc_length,
    )
    from flap_force_control.setpoint_runner import build

    from .analyze_bag import _Stream

    nan = float('nan')
    values = _generator_values(path_file, args, files)
    b = build(values)
    ps = b.path_setpoint
    feas = ps.feasibility(float(values['feed_override']))
    out = {'shaping': b.config.shaping, 'feed_override': float(values['feed_override']),
           'path_feasible': feas['path_feasible'],
           'feed_override_needed': feas['feed_override_needed'],
           'process_error': ProcessErrorResult(nan, nan, nan, 0).to_dict(),
           'tracking_error_on_path': ProcessErrorResult(nan, nan, nan, 0).to_dict(),
           'controller_error_on_path': ProcessErrorResult(nan, nan, nan, 0).to_dict()}
    if t_a is None:
        return out
    probe = open_reader(bag)
    try:
        names = {k: find_topic(probe, k) for k in ('force', 'force_setpoint', 'controller_state')}
    finally:
        probe.close()
    fs = _Stream(bag, None, 'header', names['force'], lambda m: (float(m.wrench.force.z),))
    ss = _Stream(bag, None, 'header', names['force_setpoint'],
                 lambda m: (float(m.arc_length), float(m.force), float(m.force_rate),
                            float(m.force_accel)))
    try:
        f = np.array([r for c in fs.chunks() for r in c], dtype=float).reshape(-1, 2)
        sp = np.array([r for c in ss.chunks() for r in c], dtype=float).reshape(-1, 5)
    finally:
        fs.close()
        ss.close()
    if f.size == 0 or sp.size == 0:
        return out
    t0 = f[0, 0]
    tf = (f[:, 0] - t0) * 1e-9
    ts = (sp[:, 0] - t0) * 1e-9
    # the path proper: from the path segment's start while the contact point is short of the
    # path end (the lift-off after it has no process target)
    j = np.searchsorted(ts, tf, side='right') - 1
    s_mm = np.where(j >= 0, sp[np.maximum(j, 0), 1], np.inf)
    keep = (tf >= t_a) & (tf <= t_b) & (s_mm < ps.path.length / 1e-3 - 1e-6)
    out['process_error'] = process_error_from_arc_length(
        ts, sp[:, 1], tf[keep], f[keep, 1], ps.target_force).to_dict()
    # the tracking error over the same samples against the setpoint as the controller carries it
    # (with its derivatives), to compare with the offline harness; a setpoint with a non-finite
    # field (refused by the controller) gives no reference
    _, r_on, y_on = hold_setpoint(ts, sp[:, 2], sp[:, 3], sp[:, 4], tf[keep], f[keep, 1],
                                  hold_max=hold_max, non_finite='refuse')
    ok = np.isfinite(r_on)
    out['tracking_error_on_path'] = process_error(r_on[ok], y_on[ok]).to_dict()
    # the controller's own error over the same span: each controller_state holds the reference
    # and the measurement of one step, so gaps in the record (a recorder starved of CPU keeps
    # every few best-effort messages) drop samples but cannot bias it, while the figures above
    # hold the latest recorded setpoint across a gap
    if names['controller_state'] is not None:
        cs = _Stream(bag, None, 'header', names['controller_state'],
                     lambda m: (float(m.reference), float(m.measured), float(m.safe_state)))
        try:
            c = np.array([r for k in cs.chunks() for r in k], dtype=float).reshape(-1, 4)
        finally:
            cs.close()
        tc = (c[:, 0] - t0) * 1e-9
        t_end = tf[keep].max() if keep.any() else -np.inf
        on = ((tc >= t_a) & (tc <= t_end) & (c[:, 3] == 0.0) & np.isfinite(c[:, 1])
              & np.isfinite(c[:, 2]))
        out['controller_error_on_path'] = process_error(c[on, 1], c[on, 2]).to_dict()
    return out


if __name__ == '__main__':
    sys.exit(main())
