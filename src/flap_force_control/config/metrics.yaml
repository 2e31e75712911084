# Defaults of the metrics node (flap_force_control/metrics), generated from its parameter specs
# (python -m flap_force_control.tools.param_yaml --update; a test fails when this file drifts):
# unit and range on each line. Keyed /** : applies under any namespace and node name, e.g.
# ros2 run flap_force_control metrics --ros-args --params-file metrics.yaml -r __ns:=/cell1
/**:
  ros__parameters:
    source: "controller_state"                # one of controller_state|force (read only)
    window: 2.0                               # [s] range 0.05..600.0
    publish_period: 0.5                       # [s] range 0.01..60.0
    hf_cutoff: 10.0                           # [Hz] range 0.1..1000.0
    mean_abs_error_warn: 2.0                  # [N] range 0.0..1000.0
    mean_abs_error_error: 10.0                # [N] range 0.0..1000.0
    chattering_tv_warn: 500.0                 # [V/s] range 0.0..1000000.0
    saturation_warn: 0.2                      # [-] range 0.0..1.0
    min_samples: 10                           # [-] range 2..10000000
    setpoint_hold_max: 0.02                   # [s] range 0.0..1.0
