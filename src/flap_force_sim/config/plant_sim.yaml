# Defaults of the plant_sim node (flap_force_sim/plant_sim). Units in brackets, ranges after them.
# Physical parameters given here override the values of params_file (leave params_file empty to use
# the core's PlantParams defaults; remove a line here to let params_file decide that value).
plant_sim:
  ros__parameters:
    params_file: ""               # optional YAML of the core's PlantParams (SI units); read only
    seed: 0                       # sensor-noise seed [-], 0..2^31-1; read only
    sensor_rate: 1000.0           # sample, timer and publish rate [Hz], 100..5000; read only
    dt_sim: 5.0e-5                # largest RK4 sub-step [s], 1e-6..1e-3; read only
    frame_id: tool_contact        # header.frame_id of force, chamber_pressure, cylinder_state; read only
    command_timeout: 0.1          # valve watchdog [s], 0.001..60, >= one sensor period
    max_catchup: 0.05             # longest wall-time gap one tick integrates [s], 0.001..1, >= one period
    diagnostics_period: 1.0       # /diagnostics period [s], 0.05..60
    tilt_angle: 90.0              # A-axis angle from the downward vertical [deg], -180..180 (90 horizontal)
    supply_pressure: 700000.0     # supply pressure, absolute [Pa], 0..2e6, above atmosphere + ripple
    waviness_amplitude: 0.0       # surface waviness amplitude [m], 0..0.005
    waviness_wavelength: 0.005    # surface waviness wavelength along the path [m], 1e-5..1
    feed_speed: 0.01              # feed speed along the path [m/s], 0..1
    wear_rate: 0.0                # flap radius loss rate [m/s], 0..1e-3
    sensor_noise: 0.1             # force-sensor white noise, RMS [N], 0..100
    sensor_bias: 0.0              # force-sensor offset [N], -1000..1000
    pressure_noise: 0.0           # chamber-pressure noise, RMS [Pa], 0..1e5
    curvature_radius: .inf        # signed workpiece radius when not following the setpoint [mm], .inf flat
    initial_gap: 0.0              # wheel-to-surface gap at start and reset [m], 0..0.05
    follow_setpoint_curvature: true   # take curvature_radius from force_setpoint
    tilt_from_joint_states: false     # take the tilt from joint_states instead of tilt_angle
    tilt_joint: A                 # A-axis joint name in joint_states (position [rad])
    tilt_joint_offset: 90.0       # tilt = A + offset [deg], -360..360
