"""What the ROS 2 command line does to the suite, done the same way without ros2cli.

The real ``ros2`` tools are not among the PyPI wheels here, so each test below does what the
documented command does (README, "Using the ROS 2 command line"):

* ``ros2 topic pub`` publishes with its own default QoS (reliable, volatile) unless told otherwise;
* ``ros2 param set`` / ``ros2 param load`` call the node's ``set_parameters`` service with
  ``rcl_interfaces/ParameterValue`` messages (lists arrive at the node as ``array.array``);
* ``ros2 service call`` calls the service by its resolved name.
"""
from __future__ import annotations

import pytest
import ros_helpers

pytestmark = pytest.mark.ros


def _value(v):
    """Build the ``rcl_interfaces/ParameterValue`` ``ros2 param set`` builds from its argument."""
    return ros_helpers.parameter_value(v)


class Cli:
    """A node standing in for the ros2 command line: parameter and service calls."""

    def __init__(self, context, executor):
        from rclpy.node import Node
        self.node = Node('ros2cli_standin', context=context)
        self.executor = executor
        executor.add_node(self.node)

    def call(self, srv_type, name, request, timeout=20.0):
        client = self.node.create_client(srv_type, name)
        assert ros_helpers.spin_until(self.executor, client.service_is_ready, timeout), \
            f'service {name} not available'
        future = client.call_async(request)
        assert ros_helpers.spin_until(self.executor, future.done, timeout), f'{name}: no answer'
        self.node.destroy_client(client)
        return future.result()

    def param_set(self, node_name, **values):
        """``ros2 param set NODE NAME VALUE``.

        One call with every pair, like ``ros2 param load``.
        """
        from rcl_interfaces.msg import Parameter
        from rcl_interfaces.srv import SetParameters
        req = SetParameters.Request(parameters=[
            Parameter(name=k.replace('__', '.'), value=_value(v)) for k, v in values.items()])
        return [r for r in self.call(SetParameters, f'{node_name}/set_parameters', req).results]

    def param_get(self, node_name, name):
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python
        res = self.call(GetParameters, f'{node_name}/get_parameters',
                        GetParameters.Request(names=[name]))
        return parameter_value_to_python(res.values[0])


@pytest.fixture
def rig(ros_context):
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor(context=ros_context)
    nodes = []
    yield ros_context, executor, nodes
    for n in nodes:
        close = getattr(n, 'close', None)
        if close is not None:
            close()
        n.destroy_node()
    executor.shutdown()


def test_topic_pub_setpoint_needs_the_documented_qos(rig):
    """``ros2 topic pub /force_setpoint ...`` reaches the controller only with the documented QoS.

    That is ``--qos-reliability reliable --qos-durability transient_local`` (README); with the
    tool's default (volatile) the QoS is incompatible and nothing arrives.
    """
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

    from flap_force_control.nodes.controller_node import ControllerNode
    from flap_force_msgs.msg import ForceSetpoint

    context, executor, nodes = rig
    ctrl = ControllerNode(context=context)
    nodes.append(ctrl)
    executor.add_node(ctrl)
    cli = Cli(context, executor)
    nodes.append(cli.node)

    default = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.VOLATILE)
    pub = cli.node.create_publisher(ForceSetpoint, 'force_setpoint', default)
    msg = ForceSetpoint(force=40.0, curvature_radius=float('inf'))
    ros_helpers.spin_until(executor, lambda: False, 1.0)
    for _ in range(5):
        pub.publish(msg)
        ros_helpers.spin_until(executor, lambda: False, 0.1)
    assert ctrl._setpoint is None or ctrl._setpoint[0] != 40.0
    cli.node.destroy_publisher(pub)

    documented = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                            durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
    pub = cli.node.create_publisher(ForceSetpoint, 'force_setpoint', documented)
    pub.publish(ForceSetpoint(force=41.0, curvature_radius=float('inf')))   # --once
    assert ros_helpers.spin_until(
        executor, lambda: ctrl._setpoint is not None and ctrl._setpoint[0] == 41.0, 10.0)


def test_param_set_law_gain_and_list_as_ros2_param_does(rig):
    from flap_force_control.nodes.controller_node import ControllerNode

    context, executor, nodes = rig
    ctrl = ControllerNode(context=context)
    nodes.append(ctrl)
    executor.add_node(ctrl)
    cli = Cli(context, executor)
    nodes.append(cli.node)

    (r,) = cli.param_set('/controller', controller_type='pid')
    assert r.successful, r.reason
    assert cli.param_get('/controller', 'controller_type') == 'pid'
    (r,) = cli.param_set('/controller', afsmc__r1=20000.0)
    assert r.successful, r.reason
    assert cli.param_get('/controller', 'afsmc.r1') == 20000.0
    centres = [0.0, 40.0, 80.0, 120.0, 160.0]
    (r,) = cli.param_set('/controller', afsmc__centres_1=centres)
    assert r.successful, r.reason
    assert list(cli.param_get('/controller', 'afsmc.centres_1')) == centres
    (r,) = cli.param_set('/controller', afsmc__centres_1=[0.0, float('nan'), 80.0])
    assert not r.successful and 'centres_1' in r.reason
    assert list(cli.param_get('/controller', 'afsmc.centres_1')) == centres
    (r,) = cli.param_set('/controller', contact_threshold=50.0)
    assert not r.successful and 'approach_force' in r.reason, r.reason
    assert cli.param_get('/controller', 'contact_threshold') == 2.0


def test_service_calls_by_their_documented_names(rig):
    """Both documented ``ros2 service call`` commands answer under their names.

    ``ros2 service call /controller/tare std_srvs/srv/Trigger`` and
    ``ros2 service call /plant_sim/reset std_srvs/srv/Trigger`` answer under those names.
    """
    from std_srvs.srv import Trigger

    from flap_force_control.nodes.controller_node import ControllerNode
    from flap_force_sim.plant_sim_node import PlantSimNode

    context, executor, nodes = rig
    plant = PlantSimNode(context=context)
    ctrl = ControllerNode(context=context)
    nodes.extend([plant, ctrl])
    executor.add_node(plant)
    executor.add_node(ctrl)
    cli = Cli(context, executor)
    nodes.append(cli.node)
    res = cli.call(Trigger, '/plant_sim/reset', Trigger.Request())
    assert res.success, res.message
    res = cli.call(Trigger, '/controller/tare', Trigger.Request())
    assert res.message       # success off the part, or the reason it refuses


def test_feed_override_of_the_setpoint_generator(rig):
    from flap_force_control.nodes.setpoint_node import SetpointGenerator

    context, executor, nodes = rig
    gen = SetpointGenerator(context=context, parameter_overrides=[])
    nodes.append(gen)
    executor.add_node(gen)
    cli = Cli(context, executor)
    nodes.append(cli.node)
    (r,) = cli.param_set('/setpoint_generator', feed_override=2.0)
    assert r.successful, r.reason
    assert cli.param_get('/setpoint_generator', 'feed_override') == 2.0
    (r,) = cli.param_set('/setpoint_generator', feed_override=0.0)
    assert not r.successful
    assert cli.param_get('/setpoint_generator', 'feed_override') == 2.0
