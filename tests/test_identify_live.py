"""Commissioning end to end through the real nodes: record a cell, identify it, check the fit.

plant_sim runs a cell whose hidden parameters the test draws (``params_file``; valve area and
lag, dead band, leakage, friction, supply, contact stiffness and sensor bias all off the
defaults), the controller (AFSMC, default gains) closes the loop, the setpoint_generator runs
the commissioning excitation (``mode excitation``) and two recorders write a training bag and,
overlapping its end, a validation bag of the same run (later excitation levels). The installed
``identify_plant`` fits the training bag and checks the validation bag: the fitted model must
predict its force within 0.5 N RMS and within a third of the default model's error.

The bags carry ``valve_applied`` (the recorder's default topics), and the fit replays it exactly:
each period is one of plant_sim's own ticks, as irregular as they ran, holding the voltage that
tick integrated with, and the model is compared with the force read at the tick's end
(``fit.replay`` ``exact``). Measured (2026-12-15 14:30, machine otherwise idle): validation
0.122 N fitted against 13.6 N for the default model; the true hidden model replayed the same
bag at 0.120 N (0.140 N on the best control-period grid), the sensor noise being 0.1 N RMS.

History, for the bound. Before the exact replay (the command put on a grid of the control
period) the true model itself replayed live validation bags at 0.20-0.57 N, and a fresh clone
gave the fit 0.555 N: the grid's rounding of the ticks' jitter, plant_sim's samples held on its
sensor clock (up to a period old at the tick) and window restarts in mid-transient set that
floor; the test then allowed 1.5x the true model's own error. Before ``valve_applied`` the
fit's input was the controller's stamps, 0.25-0.84 N. A first version without the wait for the
force stream recorded a training bag without force samples once (the loop had not come up in
16 s).
"""
from __future__ import annotations

import json
import subprocess
import time

import numpy as np
import pytest
import ros_helpers
import yaml

pytestmark = pytest.mark.ros

TRAIN_S = 16.0
VAL_S = 12.0


def test_identify_plant_on_bags_recorded_through_the_nodes(tmp_path, domain_id, ros_context):
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from test_identify import hidden_params

    from flap_force_common import ros as rc

    hp = hidden_params(5)
    hidden = tmp_path / 'hidden.yaml'
    hidden.write_text(yaml.safe_dump(hp.to_dict()))
    train, val = tmp_path / 'train', tmp_path / 'val'
    t0 = time.monotonic()
    rec_a = ros_helpers.start('flap_force_control', 'recorder', domain_id,
                              ['--ros-args', '-p', f'output:={train}'])
    plant = ros_helpers.start('flap_force_sim', 'plant_sim', domain_id,
                              ['--ros-args', '-p', f'params_file:={hidden}'])
    ctrl = ros_helpers.start('flap_force_control', 'controller', domain_id)
    gen = ros_helpers.start('flap_force_control', 'setpoint_generator', domain_id, [
        '--ros-args', '-p', 'mode:=excitation', '-p', 'excitation.duration:=60.0',
        '-p', 'excitation.seed:=4', '-p', 'wait_for_subscribers:=1'])
    procs = [rec_a, plant, ctrl, gen]
    rec_b = None
    node = Node('identify_live_test', context=ros_context)
    got = []
    node.create_subscription(WrenchStamped, 'force', got.append, rc.SENSOR_QOS)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    try:
        # the loop runs (force flows) before the training span is timed
        assert ros_helpers.spin_until(ex, lambda: len(got) > 500, 40), [p.poll() for p in procs]
        ex.remove_node(node)
        node.destroy_node()
        time.sleep(TRAIN_S)
        rec_b = ros_helpers.start('flap_force_control', 'recorder', domain_id,
                                  ['--ros-args', '-p', f'output:={val}'])
        procs.append(rec_b)
        time.sleep(2.0)
        out_a = ros_helpers.stop(rec_a, timeout=30)
        time.sleep(VAL_S)
    finally:
        outs = {p.args[0]: ros_helpers.stop(p, timeout=30) for p in procs if p is not rec_a}
        ex.shutdown()
    t_rec = time.monotonic() - t0
    for name, out in list(outs.items()) + [('recorder A', out_a)]:
        assert 'Traceback' not in out and '[FATAL]' not in out, (name, out[-2000:])
    exe = ros_helpers.executable('flap_force_control', 'identify_plant')
    rep = tmp_path / 'report.json'
    proc = subprocess.run([str(exe), str(train), '--validate', str(val), '--out',
                           str(tmp_path / 'plant.yaml'), '--json', str(rep), '-q'],
                          capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, (proc.stderr[-3000:], out_a[-1500:],
                                  {k: o[-1500:] for k, o in outs.items()})
    r = json.loads(rep.read_text())
    info = (f'recording {t_rec:.0f} s, fit {r["fit"]["wall_time_s"]:.0f} s; train '
            f'{r["train"]}; validation {r["validation"]}')
    print(info)
    v = r['validation']
    # The fit replays valve_applied (plant_sim's record of what it integrated and from when)
    # over plant_sim's own ticks: neither the transport jitter of the controller's stamps nor
    # a grid's rounding of the ticks enters the replay.
    from flap_force_control import identify as ident
    assert r['fit']['command_source'] == 'valve_applied', r['fit']
    assert r['fit']['replay'] == 'exact', r['fit']
    win = r['fit']['window_s']
    dv = ident.prepare(ident.load_bag(str(val)), lead=r['fit']['lead_periods'])
    floor = ident.rms_error(hp, dv, win)
    # the same bag on the best control-period grid instead, for the record
    floor_grid = min(ident.rms_error(hp, ident.prepare(dv.rec, lead=lead, exact=False), win)
                     for lead in ident.APPLIED_LEADS)
    print(f'validation: fitted {v["rms_error"]:.3f} N, true hidden model {floor:.3f} N '
          f'(on a grid: {floor_grid:.3f} N)')
    assert v['rms_error'] < 0.5, (floor, floor_grid, info)   # the bound
    assert v['rms_error'] < v['nominal_rms_error'] / 3.0, info
    # the supply and the dead band's upper edge are recovered (bag with chamber_pressure)
    np.testing.assert_allclose(r['parameters']['p_supply']['value'], hp.p_supply, rtol=0.05,
                               err_msg=info)
    np.testing.assert_allclose(r['parameters']['u_deadband_high']['value'],
                               hp.u_deadband_high, atol=0.05, err_msg=info)
    # the params file is plant_sim's
    from flap_force_sim.plant_sim_core import params_from_file
    params_from_file(str(tmp_path / 'plant.yaml'))
