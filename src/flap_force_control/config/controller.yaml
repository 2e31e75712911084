# Defaults of the controller node (flap_force_control/controller), generated from its parameter specs
# (python -m flap_force_control.tools.param_yaml --update; a test fails when this file drifts):
# unit and range on each line. Keyed /** : applies under any namespace and node name, e.g.
# ros2 run flap_force_control controller --ros-args --params-file controller.yaml -r __ns:=/cell1
/**:
  ros__parameters:
    controller_type: "afsmc"                  # one of pid|smc_sgn|smc_sat|afsmc|adrc
    trigger: "sample"                         # one of sample|timer
    rate: 1000.0                              # [Hz] range 10.0..5000.0 (read only)
    safe_voltage: 0.0                         # [V] range 0.0..10.0
    tilt_source: "parameter"                  # one of parameter|joint_states
    tilt_angle: 90.0                          # [deg] range -180.0..180.0
    a_axis_joint: "A"
    tool_mass: 0.0                            # [kg] range 0.0..50.0
    tare_samples: 200                         # [-] range 1..100000
    frame_id: "tool_contact"                  # (read only)
    setpoint_hold_max: 0.02                   # [s] range 0.0..1.0
    rt_priority: 0                            # [-] range 0..98 (read only)
    watchdog_timeout: 0.05                    # [s] range 0.001..10.0
    force_limit: 200.0                        # [N] range 1.0..5000.0
    force_min: -20.0                          # [N] range -5000.0..0.0
    future_stamp_tolerance: 0.002             # [s] range 0.0..1.0
    stroke_limit: 0.049                       # [m] range 0.0..10.0
    soft_touch: true
    approach_force: 5.0                       # [N] range 0.1..500.0
    contact_threshold: 2.0                    # [N] range 0.01..500.0
    ramp_rate: 200.0                          # [N/s] range 0.1..100000.0
    resume_hold: 0.1                          # [s] range 0.0..60.0
    contact_loss_time: 0.004                  # [s] range 0.0..10.0
    pid:
      kp: 0.164                               # [V/N] range 0.0..10.0
      ki: 6.41                                # [V/(N s)] range 0.0..1000.0
      kd: 0.0                                 # [V s/N] range 0.0..1.0
      derivative_tau: 0.005                   # [s] range 1e-05..1.0
      anti_windup: "back_calculation"         # one of back_calculation|conditional|none
      tracking_gain: 20.0                     # [1/s] range 0.0..10000.0
      effort_min: -.inf                       # [V] range -inf..10.0
      effort_max: .inf                        # [V] range -10.0..inf
    smc:
      c1: 80.0                                # [1/s] range 0.01..10000.0
      k: 10000.0                              # [N/s^2] range 0.0..100000000.0
      tau: 200.0                              # [1/s] range 0.0..100000.0
      phi: 0.02                               # [-] range 1e-06..10.0
      sat_scale: 0.0                          # [N/s] range 0.0..10000000.0
      force_scale: 200.0                      # [N] range 0.1..10000.0
      transfer_time: 0.05                     # [s] range 0.0001..10.0
    afsmc:
      c1: 80.0                                # [1/s] range 0.01..10000.0
      k: 6000.0                               # [N/s^2] range 0.0..100000000.0
      tau: 200.0                              # [1/s] range 0.0..100000.0
      switching: "sat"                        # one of sat|sgn
      phi: 0.02                               # [-] range 1e-06..10.0
      sat_scale: 0.0                          # [N/s] range 0.0..10000000.0
      force_scale: 200.0                      # [N] range 0.1..10000.0
      r1: 18000.0                             # [1/s^2] range 0.0..10000000000.0
      r2: 43000.0                             # [1/(s^2 V^2)] range 0.0..10000000000.0
      g_min: 10000.0                          # [N/(s^2 V)] range 1e-09..1000000000.0
      dead_zone: 7.7                          # [N/s] range 0.0..10000000.0
      adapt_limit: 300.0                      # [N/s] range 0.0..inf
      sigma: 1.0                              # [1/s] range 0.0..10000.0
      theta_f_bound: .inf                     # [N/s^2] range 0.0..inf
      inputs: "state"                         # one of state|error
      centres_1: [0.0, 35.0, 70.0, 105.0, 140.0]  # [N] at least 1 value(s)
      widths_1: [17.5]                        # [N] at least 1 value(s)
      centres_2: [-6000.0, -3000.0, 0.0, 3000.0, 6000.0]  # [N/s] at least 1 value(s)
      widths_2: [1500.0]                      # [N/s] at least 1 value(s)
      operating_point: 60.0                   # [N] range 0.0..10000.0
      separate_g: true
      freeze_when_limited: true
      transfer_time: 0.05                     # [s] range 0.0001..10.0
      observer_bandwidth: 50.0                # [rad/s] range 0.0..100000.0
      observer_restart: 1.0                   # [-] range 1.0..inf
      composite_gain: 0.003                   # [s] range 0.0..1.0
      adapt_effort_max: 1.0                   # [V] range 0.0..inf
      composite_effort_max: 0.72              # [V] range 0.0..inf
      command_filter: 1000.0                  # [rad/s] range 0.0..100000.0
      delay_reference: 0.004                  # [s] range 0.0..inf
    adrc:
      wc: 534.0                               # [rad/s] range 0.1..100000.0
      wo: 444.0                               # [rad/s] range 0.1..1000000.0
      b0: 0.0                                 # [N/(s^2 V)] range 0.0..1000000000000.0
      b0_scale: 5.48                          # [-] range 0.001..1000.0
      discretisation: "zoh"                   # one of zoh|euler
      transfer_time: 0.0                      # [s] range 0.0..10.0
      command_filter: 0.0                     # [rad/s] range 0.0..100000.0
    valve:
      neutral_voltage: 5.0                    # [V] range 0.0..10.0
      band: 0.2                               # [V] range 0.0..5.0
      smoothing: 0.05                         # [V] range 0.0001..5.0
      command_min: 0.0                        # [V] range 0.0..10.0
      command_max: 10.0                       # [V] range 0.0..10.0
    rate_filter:
      kind: "second_order"                    # one of second_order|dirty
      cutoff_hz: 40.0                         # [Hz] range 0.1..2000.0
      damping: 0.8                            # [-] range 0.05..5.0
    nominal:
      a1: 120.14761989600252                  # [1/s^2] range -1000000000000.0..1000000000000.0
      a2: 333.69377619302134                  # [1/s] range -1000000000.0..1000000000.0
      d: 0.0                                  # [N/s^2] range -1000000000000.0..1000000000000.0
      g_intake: 262452.3134866468             # [N/(s^2 V)] range 1e-09..1000000000000.0
      g_exhaust: 109596.68612114106           # [N/(s^2 V)] range 1e-09..1000000000000.0
