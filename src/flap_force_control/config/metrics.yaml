# Defaults of the metrics node (flap_force_control/metrics). Units in brackets.
metrics:
  ros__parameters:
    source: controller_state     # controller_state | force (force + force_setpoint + valve_command); read only
    window: 2.0                  # sliding window [s], 0.05..600
    publish_period: 0.5          # output period of metrics and /diagnostics [s], 0.01..60
    hf_cutoff: 10.0              # high-pass corner for chattering_hf_rms [Hz], 0.1..1000
    mean_abs_error_warn: 2.0     # WARN above this mean |e| [N], 0..1000
    mean_abs_error_error: 10.0   # ERROR above this mean |e| [N], >= mean_abs_error_warn
    chattering_tv_warn: 500.0    # WARN above this command total variation [V/s], 0..1e6
    saturation_warn: 0.2         # WARN above this share of limited commands [-], 0..1
    min_samples: 10              # fewest samples for a published figure [-], 2..1e7
