# Defaults of the virtual_io node (flap_force_sim/virtual_io), generated from its parameter specs
# (python -m flap_force_control.tools.param_yaml --update; a test fails when this file drifts):
# unit and range on each line. Keyed /** : applies under any namespace and node name, e.g.
# ros2 run flap_force_sim virtual_io --ros-args --params-file virtual_io.yaml -r __ns:=/cell1
/**:
  ros__parameters:
    profile: "wago_750_352"                   # (read only)
    host: "127.0.0.1"                         # (read only)
    port: 5020                                # [-] range 0..65535 (read only)
    latency: 0.001                            # [s] range 0.0..1.0
    jitter: 0.0002                            # [s] range 0.0..1.0
    sample_rate: 5000.0                       # [Hz] range 100.0..20000.0 (read only)
    step_period: 0.002                        # [s] range 0.0005..0.1 (read only)
    max_catchup: 0.05                         # [s] range 0.001..1.0 (read only)
    seed: 0                                   # [-] range 0..2147483647 (read only)
    sensor_noise: 0.1                         # [N] range 0.0..100.0 (read only)
    fault: "none"                             # one of none|drop|freeze|exception|wire_break
    fault_channel: "pressure"                 # one of force|pressure|position
    exception_code: 4                         # [-] range 1..11
    diagnostics_period: 1.0                   # [s] range 0.05..60.0 (read only)
    io_process: true                          # (read only)
    path_file: ""                             # (read only)
    contact_patch: "hertz"                    # one of point|hertz (read only)
    rt_priority: 0                            # [-] range 0..98 (read only)
