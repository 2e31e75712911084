"""Bad parameter values sent to every node of the suite, as ``ros2 param set`` sends them.

Each node runs in-process (its Node class, a private context). Its parameters are found through
its own ``list_parameters`` and ``describe_parameters`` services, not a hand-kept list; each gets,
through ``set_parameters``, every bad value that applies to its type (NaN, +-inf, 1e300, -1, 0, a
wrong type; for arrays a list with NaN and an empty list). Whether zero, -1, 1e300 or inf is bad
is read from the descriptor (``floating_point_range``, ``integer_range``, ``additional_constraints``
with its stated range and ``inf allowed``), so no refusal is expected for a value in range; a
read-only parameter must refuse everything, its own current value included.

Checked per try: refused with a non-empty reason, ``get_parameters`` shows the previous value. Per
node: it still answers its services and still publishes afterwards. The wrong-frame test at the
end documents what the controller does with a force sample in another frame.
"""
from __future__ import annotations

import importlib
import math
import re
import sys
import time

import pytest
import ros_helpers

pytestmark = pytest.mark.ros

#: Parameters rclpy declares itself (not the node's spec).
RCLPY_OWN = ('use_sim_time', 'start_type_description_service')

#: (node name, module, class, extra parameter overrides). ``port`` of virtual_io 0: any free port;
#: the bridge is pointed at it in the test.
NODES = [
    ('controller', 'flap_force_control.nodes.controller_node', 'ControllerNode'),
    ('plant_sim', 'flap_force_sim.plant_sim_node', 'PlantSimNode'),
    ('setpoint_generator', 'flap_force_control.nodes.setpoint_node', 'SetpointGenerator'),
    ('metrics', 'flap_force_control.nodes.metrics_node', 'MetricsNode'),
    ('recorder', 'flap_force_control.nodes.recorder_node', 'Recorder'),
    ('virtual_io', 'flap_force_sim.virtual_io_node', 'VirtualIoNode'),
    ('daq_bridge', 'flap_force_sim.daq_bridge_node', 'DaqBridgeNode'),
]

#: Tries and refusals per node, filled by the per-node tests, printed after the module.
TOTALS: dict[str, list[int]] = {}


@pytest.fixture(scope='module', autouse=True)
def _summary_line():
    """Print the one-line summary of the tries (each per-node test asserts its own refusals)."""
    yield
    if TOTALS:
        tried = sum(t for t, _ in TOTALS.values())
        refused = sum(r for _, r in TOTALS.values())
        per_node = ', '.join(f'{k} {r}/{t}' for k, (t, r) in TOTALS.items())
        print(f'\nbad inputs refused: {refused} of {tried} tried ({per_node})', file=sys.stderr)


def _pv(kind: str, v):
    """Build the ``rcl_interfaces/ParameterValue`` ``ros2 param set`` builds for ``v``."""
    return ros_helpers.parameter_value(v, kind)


def _stated_range(desc) -> tuple[float, float]:
    """Return the inclusive range the descriptor states (number, or length of a list)."""
    lo, hi = -math.inf, math.inf
    if desc.floating_point_range:
        r = desc.floating_point_range[0]
        lo, hi = r.from_value, r.to_value
    elif desc.integer_range:
        r = desc.integer_range[0]
        lo, hi = r.from_value, r.to_value
    m = re.search(r'range \[([^,\]]+), ([^\]]+)\]', desc.additional_constraints or '')
    if m:
        a, b = (s.strip() for s in m.groups())
        if a != 'None':
            lo = max(lo, float(a))
        if b != 'None':
            hi = min(hi, float(b))
    return lo, hi


def _choices(desc) -> list[str] | None:
    m = re.search(r'One of: (.*)\.$', desc.description or '')
    return [c.strip() for c in m.group(1).split(',')] if m else None


def bad_values(desc, current) -> list[tuple[str, str, object]]:
    """Return ``(label, kind, value)`` of every bad value that applies to ``desc``'s type.

    ``current`` is the parameter's value now (a read-only parameter must refuse even that).
    """
    from rcl_interfaces.msg import ParameterType as T

    lo, hi = _stated_range(desc)
    inf_ok = 'inf allowed' in (desc.additional_constraints or '')

    def out(x):
        return x < lo or x > hi

    t = desc.type
    tries: list[tuple[str, str, object]] = []
    if t == T.PARAMETER_DOUBLE:
        tries.append(('NaN', 'double', math.nan))
        for label, x in (('+inf', math.inf), ('-inf', -math.inf)):
            if not inf_ok or out(x) or desc.read_only:
                tries.append((label, 'double', x))
        for label, x in (('huge', 1e300), ('negative', -1.0), ('zero', 0.0)):
            if out(x) or desc.read_only:
                tries.append((label, 'double', x))
        tries.append(('wrong type (string)', 'str', 'abc'))
    elif t == T.PARAMETER_INTEGER:
        for label, x in (('huge', 2 ** 63 - 1), ('negative', -1), ('zero', 0)):
            if out(x) or desc.read_only:
                tries.append((label, 'int', x))
        tries.append(('NaN (a double)', 'double', math.nan))
        tries.append(('wrong type (string)', 'str', 'abc'))
    elif t == T.PARAMETER_STRING:
        tries.append(('wrong type (number)', 'int', 1))
        choices = _choices(desc)
        if choices:
            tries.append(('not a choice', 'str', 'no_such_choice'))
    elif t == T.PARAMETER_BOOL:
        tries.append(('wrong type (number)', 'int', 1))
        tries.append(('wrong type (string)', 'str', 'maybe'))
    elif t in (T.PARAMETER_DOUBLE_ARRAY, T.PARAMETER_INTEGER_ARRAY):
        n = max(len(current or []), 1)
        tries.append(('list with NaN', 'double[]', [math.nan] + [1.0] * (n - 1)))
        if lo > 0 or desc.read_only:
            tries.append(('empty list', 'double[]' if t == T.PARAMETER_DOUBLE_ARRAY else 'int[]',
                          []))
        tries.append(('wrong type (string)', 'str', 'abc'))
    elif t in (T.PARAMETER_STRING_ARRAY, T.PARAMETER_BOOL_ARRAY):
        if lo > 0 or desc.read_only:
            tries.append(('empty list', 'str[]' if t == T.PARAMETER_STRING_ARRAY else 'bool[]',
                          []))
        tries.append(('wrong type (number)', 'int', 1))
    if desc.read_only:
        tries.append(('its own value (read-only)', None, current))
    return tries


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if hasattr(a, '__len__') and not isinstance(a, str):
        return hasattr(b, '__len__') and list(a) == list(b)
    return a == b


class Probe:
    """A node standing in for ``ros2 param`` (list, describe, get, set) and ``ros2 topic echo``."""

    def __init__(self, context, executor, target: str):
        from rcl_interfaces.srv import (
            DescribeParameters,
            GetParameters,
            ListParameters,
            SetParameters,
        )
        from rclpy.node import Node
        self.node = Node('bad_input_probe', context=context)
        self.executor = executor
        executor.add_node(self.node)
        self.target = target
        self.clients = {
            'list': self.node.create_client(ListParameters, f'/{target}/list_parameters'),
            'describe': self.node.create_client(DescribeParameters,
                                                f'/{target}/describe_parameters'),
            'get': self.node.create_client(GetParameters, f'/{target}/get_parameters'),
            'set': self.node.create_client(SetParameters, f'/{target}/set_parameters'),
        }
        self.received = 0

    def call(self, which, request, timeout=20.0):
        client = self.clients[which]
        assert ros_helpers.spin_until(self.executor, client.service_is_ready, timeout), \
            f'/{self.target}: {which}_parameters service not available'
        future = client.call_async(request)
        assert ros_helpers.spin_until(self.executor, future.done, timeout), \
            f'/{self.target}: {which}_parameters gave no answer'
        return future.result()

    def parameters(self):
        """Return ``{name: descriptor}`` of the node's own parameters (its services' answer)."""
        from rcl_interfaces.srv import DescribeParameters, ListParameters
        names = [n for n in self.call('list', ListParameters.Request()).result.names
                 if n not in RCLPY_OWN and not n.startswith('qos_overrides.')]
        descs = self.call('describe', DescribeParameters.Request(names=names)).descriptors
        return dict(zip(names, descs, strict=True))

    def get(self, names):
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python
        res = self.call('get', GetParameters.Request(names=list(names)))
        return {n: parameter_value_to_python(v) for n, v in zip(names, res.values, strict=True)}

    def set(self, name, value_msg):
        from rcl_interfaces.msg import Parameter
        from rcl_interfaces.srv import SetParameters
        res = self.call('set', SetParameters.Request(
            parameters=[Parameter(name=name, value=value_msg)]))
        return res.results[0]

    def echo_everything(self):
        """Subscribe to every topic the target publishes (best effort, volatile: matches all)."""
        from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
        qos = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.BEST_EFFORT,
                         durability=QoSDurabilityPolicy.VOLATILE)
        topics = []

        def found():
            topics[:] = [(n, t) for n, t in self.node.get_publisher_names_and_types_by_node(
                self.target, '/') if n not in ('/rosout', '/parameter_events')]
            return bool(topics)

        assert ros_helpers.spin_until(self.executor, found, 10.0), \
            f'/{self.target} publishes no topic of its own'
        for name, types in topics:
            pkg, _, typ = types[0].split('/')
            msg_cls = getattr(importlib.import_module(f'{pkg}.msg'), typ)
            self.node.create_subscription(msg_cls, name, self._count, qos)
        return [n for n, _ in topics]

    def _count(self, _msg):
        self.received += 1

    def publishes(self, timeout=8.0) -> bool:
        start = self.received
        return ros_helpers.spin_until(self.executor, lambda: self.received > start, timeout)


@pytest.fixture
def rig(ros_context, tmp_path):
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor(context=ros_context)
    nodes = []
    yield ros_context, executor, nodes, tmp_path
    for n in reversed(nodes):
        close = getattr(n, 'close', None)
        if close is not None:
            close()
        n.destroy_node()
    executor.shutdown()


def _start(rig, name, module, cls):
    from rclpy.parameter import Parameter
    context, executor, nodes, tmp_path = rig
    overrides = []
    if name == 'recorder':
        overrides = [Parameter('output', value=str(tmp_path / 'bag'))]
    if name in ('virtual_io', 'daq_bridge'):
        from flap_force_sim.virtual_io_node import VirtualIoNode
        vio = VirtualIoNode(context=context, parameter_overrides=[Parameter('port', value=0)])
        nodes.append(vio)
        executor.add_node(vio)
        if name == 'virtual_io':
            return vio
        overrides = [Parameter('port', value=int(vio.port))]
    node_cls = getattr(importlib.import_module(module), cls)
    node = node_cls(context=context, parameter_overrides=overrides)
    nodes.append(node)
    executor.add_node(node)
    return node


@pytest.mark.parametrize('name,module,cls', NODES, ids=[n[0] for n in NODES])
def test_every_bad_value_is_refused_and_the_node_goes_on(rig, name, module, cls):
    context, executor, nodes, _ = rig
    t0 = time.monotonic()
    _start(rig, name, module, cls)
    probe = Probe(context, executor, name)
    nodes.append(probe.node)
    topics = probe.echo_everything()
    assert probe.publishes(), f'/{name} published nothing on {topics} before the bad inputs'

    from rclpy.parameter import Parameter
    descs = probe.parameters()
    assert descs, f'/{name} lists no parameters'
    before = probe.get(descs)
    tried = refused = 0
    accepted = []
    for pname, desc in descs.items():
        for label, kind, value in bad_values(desc, before[pname]):
            msg = (Parameter(pname, value=value).to_parameter_msg().value if kind is None
                   else _pv(kind, value))
            r = probe.set(pname, msg)
            tried += 1
            if not r.successful and r.reason.strip():
                refused += 1
            else:
                accepted.append(f'{pname}={value!r} ({label}): successful={r.successful} '
                                f'reason={r.reason!r}')
            now = probe.get([pname])[pname]
            assert _same(now, before[pname]), \
                f'/{name} {pname}: {label} {value!r} changed the value to {now!r}'
    # Control: the same service path accepts a good value (each writable parameter's own value),
    # so the refusals above are the spec's, not a broken request.
    controls = [k for k, d in descs.items() if not d.read_only]
    for pname in controls:
        r = probe.set(pname, Parameter(pname, value=before[pname]).to_parameter_msg().value)
        assert r.successful, f'/{name} {pname}: its own value {before[pname]!r} refused: {r.reason}'
    TOTALS[name] = [tried, refused]
    print(f'\n/{name}: {len(descs)} parameters ({len(controls)} writable, own value accepted), '
          f'bad inputs refused: {refused} of {tried} tried ({time.monotonic() - t0:.1f} s)',
          file=sys.stderr)
    assert probe.get(descs) == before or all(_same(probe.get([k])[k], v)
                                             for k, v in before.items())
    assert probe.publishes(), f'/{name} stopped publishing after the bad inputs'
    assert not accepted, f'/{name} accepted {len(accepted)} bad value(s):\n' + '\n'.join(accepted)
    assert refused == tried


# --------------------------------------------------------------------------- wrong frame_id
def _controller_and_force_pub(rig):
    from geometry_msgs.msg import WrenchStamped

    from flap_force_common import ros as rc
    from flap_force_control.nodes.controller_node import ControllerNode

    context, executor, nodes, _ = rig
    ctrl = ControllerNode(context=context)
    nodes.append(ctrl)
    executor.add_node(ctrl)
    from rclpy.node import Node
    src = Node('force_source', context=context)
    nodes.append(src)
    executor.add_node(src)
    pub = src.create_publisher(WrenchStamped, 'force', rc.SENSOR_QOS)
    assert ros_helpers.spin_until(executor, lambda: pub.get_subscription_count() > 0, 10.0)

    def send(frame, fz):
        msg = WrenchStamped()
        msg.header.stamp = ctrl.get_clock().now().to_msg()
        msg.header.frame_id = frame
        msg.wrench.force.z = fz
        n = ctrl.stats.samples_in
        pub.publish(msg)
        ros_helpers.spin_until(executor, lambda: ctrl.stats.samples_in > n, 5.0)
        return ctrl.stats.samples_in > n

    return ctrl, send


def test_force_in_another_frame_is_not_used(rig):
    ctrl, send = _controller_and_force_pub(rig)
    own = ctrl.get_parameter('frame_id').value
    if not send(own, 12.5) or ctrl._force != 12.5:
        raise RuntimeError(f'precondition: a sample in frame {own!r} was not taken')
    arrived = send('world', 33.0)
    if not arrived:
        raise RuntimeError('the wrong-frame sample did not arrive')
    assert ctrl._force != 33.0, \
        f"a force sample in frame 'world' was used as the measurement (controller frame {own!r})"
