# Flap-wheel / blade contact model defaults (flap_force_sim.contact.ContactParams).
# SI units throughout: Pa, m, dimensionless ratios. Unknown keys are refused.
# E_bundle is calibrated so that 0.4 mm infeed on a flat gives 60 N (about 2.25e5 N/m);
# see docs/contact_model.md.
E_grain: 410.0e+9        # SiC grain Young's modulus [Pa]
nu_grain: 0.14           # grain Poisson's ratio [-]
E_work: 114.0e+9         # TC4 workpiece Young's modulus [Pa]
nu_work: 0.34            # workpiece Poisson's ratio [-]
H_work: 3.3e+9           # workpiece Brinell hardness [Pa]
R_grain: 13.0e-6         # P600 grain radius [m]
E_backing: 3.0e+9        # cloth/resin backing material modulus (grain/backing pair) [Pa]
nu_backing: 0.3          # backing Poisson's ratio [-]
E_bundle: 28.62e+6       # effective modulus of the flap bundle (wheel/workpiece pair) [Pa]
nu_bundle: 0.3           # effective Poisson's ratio of the bundle [-]
R_wheel: 8.0e-3          # flap wheel radius R_b [m]
tau_t: 0.5               # load share of the bundle contact (Eq 10) [-]
lambda_mg: 0.3333333333333333  # mean-pressure coefficient at yield onset (Eq 5) [-]
plastic_ratio: 110.0     # d_h / d0 [-]
damping_ratio: 0.1       # contact damping relative to critical [-]
