"""The gains file of ``tune_gains`` in the real nodes, and ``cell_demo --params-file``.

* ``tune_gains`` (installed) writes a file that the installed ``controller`` takes with
  ``--ros-args --params-file gains.yaml``: every value in the file reads back through the node's
  ``get_parameters`` service, in the node's units;
* ``cell_demo --params-file controller:gains.yaml --params-file plant_sim:FILE`` loads them into
  those processes (the controller runs the file's law), and refuses unknown nodes, nodes the run
  does not start, missing files and files that are not ROS parameter files, with one line, exit 2,
  before starting anything.
"""
from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
import ros_helpers
import yaml

from flap_force_control import tuning as tn
from flap_force_sim.params import PlantParams

pytestmark = pytest.mark.ros


def _hidden_plant_file(tmp_path):
    plants, _ = tn.draw_plants(PlantParams(), tn.default_uncertainties(0.2), 2, seed=4)
    path = tmp_path / 'plant.yaml'
    path.write_text(yaml.safe_dump(plants[1].to_dict()), encoding='utf-8')
    return path


def _tune(tmp_path, law, *extra):
    out = tmp_path / f'{law}_gains.yaml'
    proc = subprocess.run(
        [str(ros_helpers.executable('flap_force_control', 'tune_gains')), '--plant',
         str(_hidden_plant_file(tmp_path)), '--controller', law, '--out', str(out), '--quick',
         '--samples', '3', *extra], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def _get_parameters(context, executor, node_name, names, timeout=20.0):
    from rcl_interfaces.srv import GetParameters
    from rclpy.node import Node
    from rclpy.parameter import parameter_value_to_python

    node = Node('gains_reader', context=context)
    executor.add_node(node)
    try:
        client = node.create_client(GetParameters, f'{node_name}/get_parameters')
        assert ros_helpers.spin_until(executor, client.service_is_ready, timeout), \
            f'{node_name}/get_parameters not available'
        future = client.call_async(GetParameters.Request(names=list(names)))
        assert ros_helpers.spin_until(executor, future.done, timeout), 'no answer'
        return {n: parameter_value_to_python(v)
                for n, v in zip(names, future.result().values, strict=True)}
    finally:
        executor.remove_node(node)
        node.destroy_node()


def test_gains_file_loads_into_the_installed_controller(tmp_path, domain_id, ros_context):
    from rclpy.executors import SingleThreadedExecutor

    gains = _tune(tmp_path, 'afsmc', '--model', 'plant')
    values = tn.read_gains(gains)['values']
    assert {'controller_type', 'afsmc.r1', 'afsmc.r2', 'afsmc.k', 'afsmc.dead_zone',
            'nominal.g_intake', 'valve.band'} <= set(values)
    proc = ros_helpers.start('flap_force_control', 'controller', domain_id,
                             ['--ros-args', '--params-file', str(gains)])
    executor = SingleThreadedExecutor(context=ros_context)
    try:
        got = _get_parameters(ros_context, executor, '/controller', list(values))
    finally:
        executor.shutdown()
        log = ros_helpers.stop(proc)
    assert got['controller_type'] == 'afsmc'
    for name, v in values.items():
        if isinstance(v, float):
            np.testing.assert_allclose(got[name], v, rtol=1e-12, err_msg=name)
        else:
            assert got[name] == v, name
    assert 'afsmc, trigger' in log and 'Traceback' not in log, log[-2000:]


def test_cell_demo_loads_params_files_into_the_nodes(tmp_path, domain_id):
    gains = _tune(tmp_path, 'pid', '--model', 'default')
    plant_params = tmp_path / 'plant_sim.yaml'
    plant_params.write_text('/**:\n  ros__parameters:\n    params_file: "%s"\n'
                            % _hidden_plant_file(tmp_path), encoding='utf-8')
    out = tmp_path / 'demo'
    proc = ros_helpers.run(
        'flap_force_control', 'cell_demo', domain_id,
        ['--out', out, '--feed-override', '4', '--domain-id', domain_id, '--timeout', '90',
         '--params-file', f'controller:{gains}', '--params-file', f'plant_sim:{plant_params}'],
        timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['controller'] == 'pid'  # the file's law: no --controller given
    assert summary['params_files'] == {'controller': [str(gains.resolve())],
                                       'plant_sim': [str(plant_params.resolve())]}
    assert summary['completed'] is True
    # The file's PID was tuned with --quick (0.5 s step, 1 s sine) on a plant 20 % off the
    # defaults and runs the path at 4x feed: measured 5.0 N mean |e| along the path (one run,
    # load average about 4; the shipped AFSMC on the nominal plant: 1-1.5 N). A loop without
    # control, or with gains that did not load, gives tens of N.
    assert summary['mean_abs_error'] < 12.0, summary
    assert 'pid, trigger' in (out / 'controller.log').read_text()
    for log in out.glob('*.log'):
        text = log.read_text()
        assert 'Traceback' not in text and '[FATAL]' not in text, (log.name, text[-2000:])


@pytest.mark.parametrize('item, match', [
    ('spindle:GAINS', "unknown node 'spindle'"),
    ('controller:MISSING', 'no such file'),
    ('daq_bridge:GAINS', 'daq_bridge is not started with --io sim'),
    ('plant_sim:PLANT', 'not a ROS 2 parameter file'),
    ('GAINS', 'expected NODE:FILE'),
])
def test_cell_demo_refuses_bad_params_files(tmp_path, domain_id, item, match):
    gains = tmp_path / 'gains.yaml'
    tn.write_gains(gains, 'pid', tn.default_gains('pid'))
    plant = tmp_path / 'plant.yaml'
    plant.write_text(yaml.safe_dump(PlantParams().to_dict()), encoding='utf-8')
    item = item.replace('GAINS', str(gains)).replace('MISSING', str(tmp_path / 'no.yaml'))
    item = item.replace('PLANT', str(plant))
    out = tmp_path / 'demo'
    proc = ros_helpers.run('flap_force_control', 'cell_demo', domain_id,
                           ['--out', out, '--domain-id', domain_id, '--params-file', item],
                           timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0], proc.stderr
    assert not out.exists()  # refused before anything started
