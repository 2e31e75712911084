# Defaults of the setpoint_generator node (flap_force_control/setpoint_generator), generated from its parameter specs
# (python -m flap_force_control.tools.param_yaml --update; a test fails when this file drifts):
# unit and range on each line. Keyed /** : applies under any namespace and node name, e.g.
# ros2 run flap_force_control setpoint_generator --ros-args --params-file setpoint_generator.yaml -r __ns:=/cell1
# SI units (feed in m/s: 2.5e-3 m/s = 150 mm/min). path_file "" = the sample blade section.
/**:
  ros__parameters:
    rate: 200.0                               # [Hz] range 1.0..5000.0 (read only)
    frame_id: "tool_contact"                  # (read only)
    diagnostics_period: 1.0                   # [s] range 0.05..60.0 (read only)
    mode: "step"                              # one of step|sine|ramp|path|excitation
    wait_for_subscribers: 0                   # [-] range 0..1000 (read only)
    start_delay: 0.0                          # [s] range 0.0..3600.0
    filter_profiles: false
    step:
      amplitude: 60.0                         # [N] range 0.0..1000.0
      initial: 0.0                            # [N] range 0.0..1000.0
      rise_time: 0.0                          # [s] range 0.0..60.0
    sine:
      preload: 70.0                           # [N] range 0.0..1000.0
      amplitude: 60.0                         # [N] range 0.0..1000.0
      frequency: 0.5                          # [Hz] range 0.001..100.0
      phase: 0.0                              # [rad] range -10.0..10.0
      allow_negative: false
    ramp:
      initial: 0.0                            # [N] range 0.0..1000.0
      final: 60.0                             # [N] range 0.0..1000.0
      rate: 30.0                              # [N/s] range 0.001..1000000.0
    excitation:
      kind: "prbs"                            # one of prbs|chirp
      preload: 60.0                           # [N] range 0.0..1000.0
      amplitude: 30.0                         # [N] range 0.0..1000.0
      f_lo: 0.2                               # [Hz] range 0.001..50.0
      f_hi: 5.0                               # [Hz] range 0.001..50.0
      duration: 30.0                          # [s] range 0.1..36000.0
      seed: 0                                 # [-] range 0..2147483647
    path_file: ""
    progress_source: "time"                   # one of time|joint_states
    joint_x: "X"
    joint_y: "Y"
    joint_z: "Z"
    joint_origin: [0.0, 0.0, 0.0]             # [m] at least 3 value(s)
    tracked_offset: 0.0                       # [m] range -1.0..1.0
    search_window: 0.005                      # [m] range 1e-05..1.0
    max_path_distance: 0.002                  # [m] range 1e-06..1.0
    default_feed: 0.0025                      # [m/s] range 1e-06..1.0
    feed_override: 1.0                        # [-] range 0.01..1000.0
    lead_time: 0.1                            # [s] range 0.0..10.0
    at_end: "end_force"                       # one of end_force|hold|loop
    end_force: 0.0                            # [N] range 0.0..1000.0
    strategy: "constant_pressure"             # one of constant_force|constant_pressure|constant_infeed
    force_ref: 60.0                           # [N] range 0.001..1000.0
    pressure: 0.0                             # [Pa] range 0.0..1000000000.0
    infeed: 0.0                               # [m] range 0.0..0.1
    wheel_radius: 0.008                       # [m] range 0.0001..1.0
    contact_file: ""
    smooth_length: 0.0                        # [m] range 0.0..0.1
    shaping: "preview"                        # one of filter|preview
    shaping_margin: 0.1                       # [-] range 0.01..1.0
    shaping_tolerance: 2.0                    # [N] range 0.001..1000.0
    shaping_horizon: 0.0                      # [s] range 0.0..600.0
    min_concave_ratio: 1.25                   # [-] range 1.001..100.0
    f_min: 10.0                               # [N] range 0.0..1000.0
    f_max: 150.0                              # [N] range 0.0..1000.0
    rate_max: 200.0                           # [N/s] range 0.001..10000000.0
    accel_max: 2000.0                         # [N/s^2] range 0.001..1000000000.0
    bandwidth: 20.0                           # [rad/s] range 0.001..10000.0
