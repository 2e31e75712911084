# Defaults of the plant_sim node (flap_force_sim/plant_sim), generated from its parameter specs
# (python -m flap_force_control.tools.param_yaml --update; a test fails when this file drifts):
# unit and range on each line. Keyed /** : applies under any namespace and node name, e.g.
# ros2 run flap_force_sim plant_sim --ros-args --params-file plant_sim.yaml -r __ns:=/cell1
# Physical parameters given here override the values of params_file: to let a params_file decide a
# value, leave its line out. Angles in deg, curvature radius in mm, everything else SI. See docs/plant_sim.md.
/**:
  ros__parameters:
    params_file: ""                           # (read only)
    seed: 0                                   # [-] range 0..2147483647 (read only)
    sensor_rate: 1000.0                       # [Hz] range 100.0..5000.0 (read only)
    dt_sim: 0.0001                            # [s] range 1e-06..0.001 (read only)
    frame_id: "tool_contact"                  # (read only)
    command_timeout: 0.1                      # [s] range 0.001..60.0
    max_catchup: 0.05                         # [s] range 0.001..1.0
    diagnostics_period: 1.0                   # [s] range 0.05..60.0
    tilt_angle: 90.0                          # [deg] range -180.0..180.0
    supply_pressure: 700000.0                 # [Pa] range 0.0..2000000.0
    waviness_amplitude: 0.0                   # [m] range 0.0..0.005
    waviness_wavelength: 0.005                # [m] range 1e-05..1.0
    feed_speed: 0.01                          # [m/s] range 0.0..1.0
    wear_rate: 0.0                            # [m/s] range 0.0..0.001
    sensor_noise: 0.1                         # [N] range 0.0..100.0
    sensor_bias: 0.0                          # [N] range -1000.0..1000.0
    pressure_noise: 0.0                       # [Pa] range 0.0..100000.0
    curvature_radius: .inf                    # [mm]
    initial_gap: 0.0                          # [m] range 0.0..0.05
    follow_setpoint_curvature: true
    path_file: ""                             # (read only)
    contact_patch: "hertz"                    # one of point|hertz
    tilt_from_joint_states: false
    tilt_joint: "A"
    tilt_joint_offset: 90.0                   # [deg] range -360.0..360.0
    fault_valve_stuck: false
    fault_leak_factor: 1.0                    # [-] range 1.0..100.0
    fault_sensor_offset_rate: 0.0             # [N/s] range -1000.0..1000.0
    rt_priority: 0                            # [-] range 0..98 (read only)
