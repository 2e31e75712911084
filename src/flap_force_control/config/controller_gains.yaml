# Gain sets of the offline tools (reproduce_paper, harness), one section per law. The controller
# NODE reads its ROS parameters from controller.yaml (ros__parameters form) instead.
# Force-controller gains (flap_force_control.controllers); SI units: force N, rate N/s, voltage V.
# Provisional values; tuned against the pneumatic plant in docs/controllers.md.
deadband:
  neutral_voltage: 5.0   # valve neutral U0 [V]
  band: 0.2              # assumed dead-band half-width d_hat [V]
  smoothing: 0.05        # tanh smoothing eps [V]
  command_min: 0.0       # [V]
  command_max: 10.0      # [V]
rate_filter:
  kind: second_order     # "second_order" or "dirty"
  cutoff_hz: 40.0        # [Hz]
  damping: 0.8           # [-]
pid:                     # the paper's (conservative) PID
  kp: 0.02               # [V/N]
  ki: 0.1                # [V/(N s)]
  kd: 0.0                # [V s/N]
  derivative_tau: 0.005  # [s]
  anti_windup: back_calculation
  tracking_gain: 20.0    # [1/s]
pid_tuned:               # PID tuned on the nominal plant (reproduce_paper --tune-pid)
  kp: 0.05
  ki: 0.5
  kd: 0.0
  derivative_tau: 0.005
  anti_windup: back_calculation
  tracking_gain: 20.0
smc_sgn:
  c1: 40.0               # [1/s]
  k: 20000.0             # [N/s^2]
  tau: 20.0              # [1/s]
smc_sat:
  c1: 40.0
  k: 20000.0
  tau: 20.0
  phi: 0.02              # boundary layer relative to S = c1 * force_scale [-]
  force_scale: 60.0      # [N]
afsmc:
  c1: 40.0
  k: 2000.0
  tau: 20.0
  switching: sat
  phi: 0.02
  force_scale: 60.0
  r1: 200000.0           # [1/s^2]
  r2: 0.0                # [1/(s^2 V^2)]
  g_min: 1.0             # [N/(s^2 V)]
  dead_zone: 0.0         # [N/s]
  sigma: 0.0             # [1/s]
  inputs: state
  centres_1: [0.0, 35.0, 70.0, 105.0, 140.0]          # force [N]
  widths_1: [17.5]
  centres_2: [-2000.0, -1000.0, 0.0, 1000.0, 2000.0]  # force rate [N/s]
  widths_2: [500.0]
  separate_g: true
  freeze_when_limited: true
