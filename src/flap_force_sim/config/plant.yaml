# Pneumatic polishing-force plant defaults (flap_force_sim.params.PlantParams).
# SI units throughout (Pa, m, s, kg, N, V). Unknown keys are refused; this file mirrors the
# dataclass defaults (a test checks it). The contact law's parameters default to
# config/contact.yaml's values; override them here under a nested 'contact:' mapping.
# See docs/physics.md for the model and the reasoning behind each value.
# gas and supply
p_supply: 700000.0                 # supply pressure, absolute [Pa]; notes s.5 (6 bar gauge shop air)
p_supply_ripple: 0.0               # amplitude of a sinusoidal supply variation [Pa]; off by default
p_supply_ripple_freq: 1.0          # frequency of that variation [Hz]; compressor cycling is slow
p_atm: 101325.0                    # atmosphere P1, absolute [Pa]; standard atmosphere
temperature: 293.0                 # gas temperature T (isothermal) [K]; paper/notes s.5
gas_constant: 287.0                # specific gas constant of air R [J/(kg K)]; paper
heat_ratio: 1.4                    # ratio of specific heats k [-]; paper (gives xi1, xi2)
polytropic_index: 1.0              # chamber index n: 1 isothermal (paper), about 1.2 polytropic [-]
# proportional valve (Festo MPYE-M5 class, notes s.5)
flow_coefficient: 1.0              # delta_f of Eq 13 [-]; 1 because valve_area_max is already effective
valve_area_max: 2.0e-06            # effective orifice at full opening, each way [m^2]; notes s.5
valve_tau: 0.003                   # spool time constant 1/k1 [s]; notes s.5 (MPYE about 3 ms)
u_min: 0.0                         # lowest command, full exhaust (safe state) [V]; MPYE 0-10 V
u_max: 10.0                        # highest command, full supply -> chamber [V]
u_neutral: 5.0                     # neutral (both ports closed) [V]; MPYE
u_deadband_low: 4.8                # lower dead-band edge U_d [V]; notes s.5 (+-0.2 V)
u_deadband_high: 5.2               # upper dead-band edge U_h [V]; asymmetric bands allowed
# cylinder
bore: 0.02                         # piston diameter [m]; notes s.5 (S_q = 3.14e-4 m^2)
stroke: 0.05                       # stroke L_T [m]; notes s.5
dead_volume: 1.5e-05               # dead volume V_w incl. tube [m^3]; notes s.5
leak_coefficient: 9.904828465209193e-11 # rho1 [kg/(s Pa)]; 1 NL/min (ANR) at 0.2 MPa gauge, notes s.5
# slide mechanics
mass: 3.0                          # moving mass, spindle + slide + wheel [kg]; notes s.5
gravity: 9.80665                   # gravitational acceleration [m/s^2]; standard
tilt_angle: 1.5707963267948966     # A-axis angle A of the extension axis from down-vertical [rad]; horizontal
friction_coulomb: 2.0              # Coulomb (sliding) friction F_c [N], > 0; notes s.5 (low-friction cylinder)
friction_static: 3.0               # breakaway (static) friction F_s [N], >= F_c; notes s.5
stribeck_velocity: 0.01            # Stribeck velocity v_s [m/s]; typical 5-20 mm/s for cylinder seals
viscous: 30.0                      # viscous friction sigma2 [N s/m]; notes s.5
bristle_stiffness: 30000.0         # LuGre sigma0 [N/m]; about 0.1 mm pre-sliding at breakaway (seal compliance)
bristle_damping: 600.0             # LuGre sigma1 at rest [N s/m]; 2 sqrt(sigma0 m): critically damped sticking
return_spring_rate: 0.0            # optional return spring, pulls toward l_x = 0 [N/m]; none in the paper
return_spring_preload: 0.0         # its force at l_x = 0 [N], >= 0
stop_stiffness: 10000000.0         # end-stop contact stiffness [N/m]; 19 um at full force
stop_damping: 5000.0               # end-stop damping [N s/m]; roughly critical for the moving mass
# blade contact
surface_position: 0.025            # slide position where the wheel touches the (unworn, flat) surface [m]; mid-stroke
curvature_radius: .inf             # signed workpiece radius R_jq [m]: >0 convex, <0 concave, inf flat
# disturbances
waviness_amplitude: 0.0            # surface waviness amplitude along the axis [m]; off by default
waviness_wavelength: 0.005         # waviness wavelength along the path [m]
feed_speed: 0.01                   # feed speed of the wheel along the path [m/s]
wear_rate: 0.0                     # flap radius loss rate [m/s]; off by default
# force sensor
sensor_rate: 1000.0                # sample rate [Hz]; the control rate, notes s.5
sensor_cutoff: 250.0               # first-order anti-alias filter corner [Hz]; half of Nyquist at 1 kHz
sensor_noise_rms: 0.1              # white noise on the samples, RMS [N]; notes s.5
sensor_bias: 0.0                   # constant offset [N]
sensor_tool_mass: 0.0              # mass outboard of the sensor (wheel side) [kg]; adds m (a - g cos A)
pressure_noise_rms: 0.0            # white noise on the chamber pressure reading, RMS [Pa]
