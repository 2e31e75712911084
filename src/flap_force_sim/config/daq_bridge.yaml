# Defaults of the daq_bridge node (flap_force_sim/daq_bridge), generated from its parameter specs
# (python -m flap_force_control.tools.param_yaml --update; a test fails when this file drifts):
# unit and range on each line. Keyed /** : applies under any namespace and node name, e.g.
# ros2 run flap_force_sim daq_bridge --ros-args --params-file daq_bridge.yaml -r __ns:=/cell1
/**:
  ros__parameters:
    profile: "wago_750_352"                   # (read only)
    host: "127.0.0.1"                         # (read only)
    port: 5020                                # [-] range 1..65535 (read only)
    rate: 1000.0                              # [Hz] range 10.0..2000.0 (read only)
    io_timeout: 0.05                          # [s] range 0.001..5.0 (read only)
    command_timeout: 0.1                      # [s] range 0.001..60.0
    reconnect_initial: 0.05                   # [s] range 0.001..10.0 (read only)
    reconnect_max: 2.0                        # [s] range 0.01..60.0 (read only)
    stale_after: 0.25                         # [s] range 0.0..10.0 (read only)
    frame_id: "tool_contact"                  # (read only)
    diagnostics_period: 1.0                   # [s] range 0.05..60.0 (read only)
    io_process: true                          # (read only)
    rt_priority: 0                            # [-] range 0..98 (read only)
