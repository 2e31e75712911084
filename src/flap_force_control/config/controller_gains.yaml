# Gain sets of the offline tools (reproduce_paper, harness), one section per law. The controller
# NODE reads its ROS parameters from controller.yaml (ros__parameters form) instead.
# Generated from flap_force_control.tools.reproduce_paper (GAINS, DEADBAND, RATE_FILTER):
# python -m flap_force_control.tools.param_yaml --update (a test fails when this file drifts).
# SI units: force N, force rate N/s, voltage V. Choices and results: docs/controllers.md.

deadband:
  neutral_voltage: 5.0
  band: 0.2
  smoothing: 0.05
  command_min: 0.0
  command_max: 10.0
rate_filter:
  kind: second_order
  cutoff_hz: 40.0
  damping: 0.8
pid:  # the paper's PID: DELIBERATE DEVIATION kp 0.02, ki 0.1 (conservative PI)
  kp: 0.02
  ki: 0.1
  kd: 0.0
  derivative_tau: 0.005
  anti_windup: back_calculation
  tracking_gain: 20.0
  effort_min: -.inf
  effort_max: .inf
pid_tuned:  # PI(D) tuned by reproduce_paper --tune-pid: the PIDConfig defaults
  kp: 0.164
  ki: 6.41
  kd: 0.0
  derivative_tau: 0.005
  anti_windup: back_calculation
  tracking_gain: 20.0
  effort_min: -.inf
  effort_max: .inf
smc_sgn:  # SMC, Eq 29, relay switching
  c1: 80.0
  k: 10000.0
  tau: 200.0
  switching: sgn
  phi: 0.02
  sat_scale: 0.0
  force_scale: 200.0
  transfer_time: 0.05
smc_sat:  # SMC with sat(s/(phi S)), S = c1 * force_scale
  c1: 80.0
  k: 10000.0
  tau: 200.0
  switching: sat
  phi: 0.02
  sat_scale: 0.0
  force_scale: 200.0
  transfer_time: 0.05
afsmc:  # adaptive fuzzy SMC, corrected laws (Eq 38 with + signs), command filter 1000 rad/s, disturbance observer 50 rad/s, gated composite adaptation: the AFSMCConfig defaults
  c1: 80.0
  k: 6000.0
  tau: 200.0
  switching: sat
  phi: 0.02
  sat_scale: 0.0
  force_scale: 200.0
  r1: 18000.0
  r2: 43000.0
  g_min: 10000.0
  dead_zone: 7.7
  adapt_limit: 300.0
  sigma: 1.0
  theta_f_bound: .inf
  inputs: state
  centres_1: [0.0, 35.0, 70.0, 105.0, 140.0]
  widths_1: [17.5]
  centres_2: [-6000.0, -3000.0, 0.0, 3000.0, 6000.0]
  widths_2: [1500.0]
  operating_point: 60.0
  separate_g: true
  freeze_when_limited: true
  law: corrected
  transfer_time: 0.05
  observer_bandwidth: 50.0
  observer_restart: 1.0
  composite_gain: 0.003
  composite_effort_max: 0.72
  adapt_effort_max: 1.0
  command_filter: 1000.0
  delay_reference: 0.004
adrc:  # linear ADRC (beyond the paper), tuned by reproduce_paper --tune-adrc: the ADRCConfig defaults
  wc: 534.0
  wo: 444.0
  b0: 0.0
  b0_scale: 5.48
  discretisation: zoh
  transfer_time: 0.0
  command_filter: 0.0
adrc_tv:  # the same ADRC with a command filter, tuned with its chattering held to SMC sat's (reproduce_paper --tune-adrc-tv): DELIBERATE DEVIATION wc, wo, b0_scale, command_filter
  wc: 196.0
  wo: 245.0
  b0: 0.0
  b0_scale: 1.27
  discretisation: zoh
  transfer_time: 0.0
  command_filter: 55.0
