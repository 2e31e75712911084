"""ROS-free part of plant_sim.

Parameter specs and their one mapping onto PlantParams, the node's cross-field rules, the
valve-command rules and the wall-clock catch-up bookkeeping.
"""
from __future__ import annotations

import math

import pytest

from flap_force_sim.params import PlantParams
from flap_force_sim.plant_sim_core import (
    PHYSICAL,
    REBUILD_PARAMS,
    SETTER_PARAMS,
    SPECS,
    SPECS_BY_NAME,
    applied_fault,
    catch_up,
    check_node_values,
    new_stats,
    params_from_file,
    plant_params_from_values,
    specs_for,
    valve_command,
)

#: parameter -> (PlantParams field, factor from the parameter's unit to SI)
EXPECTED = {
    'sensor_rate': ('sensor_rate', 1.0),
    'tilt_angle': ('tilt_angle', math.pi / 180.0),
    'supply_pressure': ('p_supply', 1.0),
    'waviness_amplitude': ('waviness_amplitude', 1.0),
    'waviness_wavelength': ('waviness_wavelength', 1.0),
    'feed_speed': ('feed_speed', 1.0),
    'wear_rate': ('wear_rate', 1.0),
    'sensor_noise': ('sensor_noise_rms', 1.0),
    'sensor_bias': ('sensor_bias', 1.0),
    'pressure_noise': ('pressure_noise_rms', 1.0),
    'curvature_radius': ('curvature_radius', 1e-3),
}


def test_physical_parameters_map_onto_their_fields_with_their_unit_factor():
    assert PHYSICAL == EXPECTED.keys()
    assert SETTER_PARAMS | REBUILD_PARAMS | {'sensor_rate'} == PHYSICAL
    for name, (field, scale) in EXPECTED.items():
        spec = SPECS_BY_NAME[name]
        assert (spec.field_name, spec.scale) == (field, scale), name


def test_physical_defaults_are_the_cores_in_node_units():
    d = PlantParams()
    for name, (field, scale) in EXPECTED.items():
        assert SPECS_BY_NAME[name].default == getattr(d, field) / scale, name
        assert isinstance(SPECS_BY_NAME[name].default, float), name
    assert SPECS_BY_NAME['tilt_angle'].default == 90.0
    assert SPECS_BY_NAME['curvature_radius'].default == math.inf


def test_values_convert_to_si_and_node_only_names_are_ignored():
    base = PlantParams(mass=4.0)
    p = plant_params_from_values(base, {'tilt_angle': 45.0, 'curvature_radius': -80.0,
                                        'supply_pressure': 6e5, 'seed': 3, 'dt_sim': 1e-4,
                                        'initial_gap': 0.01, 'sensor_noise': 0.2})
    assert p.tilt_angle == 45.0 * math.pi / 180.0 and p.curvature_radius == -80.0 * 1e-3
    assert p.p_supply == 6e5 and p.sensor_noise_rms == 0.2 and p.mass == 4.0
    assert plant_params_from_values(base, {}) == base
    with pytest.raises(ValueError, match='p_supply'):
        plant_params_from_values(base, {'supply_pressure': 9.0e4})


def test_specs_for_a_base_take_its_values_and_keep_everything_else():
    base = PlantParams(tilt_angle=math.pi / 3, curvature_radius=0.05, sensor_bias=-1.0)
    specs = {s.name: s for s in specs_for(base)}
    assert specs['tilt_angle'].default == pytest.approx(60.0, rel=1e-15)
    assert specs['curvature_radius'].default == pytest.approx(50.0, rel=1e-15)
    assert specs['sensor_bias'].default == -1.0
    for s in SPECS:
        if s.name not in PHYSICAL:
            assert specs[s.name] is s
    values = {s.name: s.default for s in specs.values()}
    assert plant_params_from_values(PlantParams(), values).tilt_angle == pytest.approx(math.pi / 3)


def test_node_cross_field_rules():
    values = {s.name: s.default for s in SPECS}
    p = PlantParams()
    assert check_node_values(values, p) is None
    assert 'max_catchup' in check_node_values({**values, 'max_catchup': 0.0005}, p)
    assert 'command_timeout' in check_node_values({**values, 'command_timeout': 0.0005}, p)
    behind = {**values, 'initial_gap': p.surface_position + 1e-3}
    assert 'initial_gap' in check_node_values(behind, p)


def test_catch_up_counts_late_ticks_and_drops_the_excess_of_an_overrun():
    st = new_stats()
    assert catch_up(1e-3, 1e-3, 0.05, st) == 1e-3
    assert catch_up(3e-3, 1e-3, 0.05, st) == 3e-3            # late, not an overrun
    assert catch_up(0.08, 1e-3, 0.05, st) == 0.05            # overrun: 30 ms dropped
    assert (st['ticks'], st['late_ticks'], st['overruns']) == (3, 2, 1)
    assert st['dropped_time'] == pytest.approx(0.03)


def test_valve_command_rules():
    assert valve_command(6.5, False, '', 0.0) == (6.5, 'active', '')
    assert valve_command(6.5, True, 'estop', 0.0) == (0.0, 'commanded_safe', 'estop')
    u, state, fault = valve_command(math.nan, False, '', 0.0)
    assert (u, state) == (0.0, 'bad_command') and 'non-finite' in fault


def test_params_file(tmp_path):
    assert params_from_file('') == PlantParams()
    path = tmp_path / 'plant.yaml'
    path.write_text('plant:\n  mass: 4.0\n')
    assert params_from_file(str(path)).mass == 4.0
    with pytest.raises(ValueError, match='params_file: cannot read'):
        params_from_file(str(tmp_path / 'missing.yaml'))
    path.write_text('mass: -1.0\n')
    with pytest.raises(ValueError, match='params_file: .*mass'):
        params_from_file(str(path))


@pytest.mark.parametrize('state, command_fault, expected', [
    ('active', '', ''), ('active', 'ignored', ''), ('waiting', '', 'waiting'),
    ('commanded_safe', 'stale_force', 'stale_force'), ('commanded_safe', '', 'commanded_safe'),
    ('timeout', '', 'command_timeout'), ('bad_command', 'non-finite voltage nan', 'bad_command'),
])
def test_applied_fault_names_why_the_valve_is_safe(state, command_fault, expected):
    assert applied_fault(state, command_fault) == expected


@pytest.mark.parametrize('gap, stamp_age, stale', [
    (0.001, 5.0, False),        # a normal tick: the arrival-time watchdog rules
    (0.099, 5.0, False),        # late, but within command_timeout
    (1.0, 0.002, False),        # held up, and the controller went on sending meanwhile
    (1.0, 0.1, False),          # the newest command exactly command_timeout old: still valid
    (1.0, 0.5, True),           # held up, and the newest command is from before the pause
    (1.0, math.nan, True),      # no usable stamp: unknown is stale
    (3.0, 3.0, True),
])
def test_stale_after_pause(gap, stamp_age, stale):
    from flap_force_sim.plant_sim_core import stale_after_pause
    assert stale_after_pause(gap, stamp_age, 0.1) is stale
