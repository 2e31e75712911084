# Defaults of the recorder node (flap_force_control/recorder), generated from its parameter specs
# (python -m flap_force_control.tools.param_yaml --update; a test fails when this file drifts):
# unit and range on each line. Keyed /** : applies under any namespace and node name, e.g.
# ros2 run flap_force_control recorder --ros-args --params-file recorder.yaml -r __ns:=/cell1
# All parameters are read-only (they fix the bag at start-up); relative topic names resolve in the
# node's namespace.
/**:
  ros__parameters:
    topics: ["force", "chamber_pressure", "cylinder_state", "valve_command", "valve_applied", "force_setpoint", "controller_state", "metrics", "/diagnostics", "joint_states"]  # (read only)
    latched_topics: ["force_setpoint"]        # (read only)
    output: ""                                # (read only)
    storage: "mcap"                           # one of mcap|sqlite3 (read only)
    max_bag_size: 0                           # [B] range 0..4611686018427387904 (read only)
    max_bag_duration: 0.0                     # [s] range 0.0..1000000000.0 (read only)
    flush_period: 1.0                         # [s] range 0.0..3600.0 (read only)
    max_queue: 200000                         # [-] range 1..100000000 (read only)
    qos_depth: 1000                           # [-] range 1..1000000 (read only)
    diagnostics_period: 1.0                   # [s] range 0.01..3600.0 (read only)
